import time, sys
from concurrent.futures import ProcessPoolExecutor
def spin(n):
    t = time.perf_counter(); x = 0
    for i in range(n): x += i * i
    return time.perf_counter() - t
if __name__ == "__main__":
    n = 20_000_000
    t = time.perf_counter(); spin(n); print(f"1 process: {time.perf_counter() - t:.2f} s")
    with ProcessPoolExecutor(2) as p:
        t = time.perf_counter(); r = list(p.map(spin, [n, n])); print(f"2 processes in parallel: {time.perf_counter() - t:.2f} s (each {r[0]:.2f}, {r[1]:.2f})")
