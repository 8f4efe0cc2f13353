import sys, time, os
from agents.expert.dataset import DatasetConfig, rollout
from agents.imitation_config import ImitationConfig
if __name__ == "__main__":
    im = ImitationConfig()
    seed, n, w = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    cfg = DatasetConfig(damper="FD-5", difficulty="low", episodes=n, seed=seed, planner=im.planner, action_noise=im.action_noise)
    t0 = time.perf_counter(); c0 = time.process_time(); ch0 = os.times()
    ds = rollout(cfg, workers=w)
    T = time.perf_counter() - t0; C = time.process_time() - c0; ch = os.times()
    print(f"workers {w}: wall {T:.1f} s, master cpu {C:.1f} s, children cpu {ch.children_user + ch.children_system - ch0.children_user - ch0.children_system:.1f} s, samples {len(ds)}; load {os.getloadavg()[0]:.1f}", flush=True)
