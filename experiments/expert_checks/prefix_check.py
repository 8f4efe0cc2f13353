"""The first N episodes of D (FD-5 low, DART 0.2, seed 0) with the parallel builder, against the cached D."""
import sys, time, os
import numpy as np
from agents.expert.dataset import DatasetConfig, rollout
from agents.imitation_config import ImitationConfig
if __name__ == "__main__":
    n, w = int(sys.argv[1]), int(sys.argv[2])
    im = ImitationConfig()
    cfg = DatasetConfig(damper="FD-5", difficulty="low", episodes=n, seed=0, planner=im.planner, action_noise=im.action_noise)
    t0 = time.perf_counter(); c0 = os.times()
    ds = rollout(cfg, workers=w)
    T = time.perf_counter() - t0; c = os.times()
    z = np.load("/tmp/h3/d/dataset-c204c224015c.npz")
    sel = z["episode"] < n
    same = {k: bool(np.array_equal(getattr(ds, k), z[k][sel])) for k in ("obs", "actions", "executed", "rewards", "terminated", "episode", "step")}
    same |= {f"ep_{k}": bool(np.array_equal(ds.episodes[k], z["ep_" + k][:n])) for k in ds.episodes}
    print(f"first {n} episodes of D, workers {w}: {len(ds)} samples (cached D: {int(sel.sum())}), identical: {all(same.values())} {same}; "
          f"wall {T:.0f} s, cpu parent {c.user + c.system - c0.user - c0.system:.0f} s + workers {c.children_user + c.children_system - c0.children_user - c0.children_system:.0f} s; load {os.getloadavg()[0]:.1f}", flush=True)
