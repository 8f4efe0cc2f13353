"""Episode i of D (FD-5 low, 800 episodes, DART 0.2) rolled out by the code on PYTHONPATH with the
noise stream advanced past the episodes before it in the reference D; compared byte for byte."""
import json, sys, time
import numpy as np
from concurrent.futures import ProcessPoolExecutor

REF = "/tmp/h3/d/dataset-c204c224015c.npz"
_W = {}

def init():
    import sim2d
    from agents.expert.planner import PlannerExpert
    from agents.imitation import ImitationConfig
    cfg = ImitationConfig()
    z = np.load(REF)
    _W.update(z={k: z[k] for k in z.files}, cfg=cfg,
              env=sim2d.make_env("global", damper="FD-5", difficulty="low", wind=None))
    _W["expert"] = PlannerExpert(_W["env"], cfg.planner, seed=0)
    L = _W["z"]["ep_length"]
    _W["offsets"] = np.concatenate([[0], np.cumsum(L)[:-1]])

def run(i):
    z, cfg, env, expert = _W["z"], _W["cfg"], _W["env"], _W["expert"]
    expert._episodes = i; expert._world_id = None
    mix = np.random.default_rng([0, 0, 17])
    off = int(_W["offsets"][i])
    if off:
        mix.standard_normal(4 * off)
    low, high = env.action_space.low, env.action_space.high
    cols = {k: [] for k in ("obs", "actions", "executed", "rewards", "terminated", "step")}
    t0 = time.perf_counter()
    obs, info = env.reset(seed=i)
    done, k = False, 0
    while not done:
        u_star = np.clip(expert.predict(obs), low, high).astype(np.float32)
        act = np.clip(u_star + cfg.action_noise * high * mix.standard_normal(4), low, high).astype(np.float32)
        nxt, r, term, trunc, info = env.step(act)
        cols["obs"].append(obs); cols["actions"].append(u_star); cols["executed"].append(act)
        cols["rewards"].append(r); cols["terminated"].append(term); cols["step"].append(k)
        obs, k, done = nxt, k + 1, term or trunc
    got = {"obs": np.asarray(cols["obs"], np.float32).reshape(-1, 25), "actions": np.asarray(cols["actions"], np.float32).reshape(-1, 4),
           "executed": np.asarray(cols["executed"], np.float32).reshape(-1, 4), "rewards": np.asarray(cols["rewards"], np.float32),
           "terminated": np.asarray(cols["terminated"], bool), "step": np.asarray(cols["step"], np.int32)}
    sel = z["episode"] == i
    same = {name: bool(got[name].shape == z[name][sel].shape and np.array_equal(got[name], z[name][sel])) for name in got}
    return {"episode": i, "length": k, "ref_length": int(z["ep_length"][i]), "success": bool(info.get("success")),
            "ref_success": bool(z["ep_success"][i]), "collision": bool(info.get("collision")),
            "ref_collision": bool(z["ep_collision"][i]), "identical": all(same.values()),
            "differs": [n for n, v in same.items() if not v], "wall_s": round(time.perf_counter() - t0, 2)}

if __name__ == "__main__":
    import agents
    out, workers = sys.argv[1], int(sys.argv[2])
    episodes = [int(x) for x in sys.argv[3].split(",")] if len(sys.argv) > 3 else None
    z = np.load(REF)
    if episodes is None:  # the 670 not checked before (episodes 0-24 and failed or >= 150-step ones were)
        L, S = z["ep_length"], z["ep_success"]
        checked = {i for i in range(800) if i < 25 or not S[i] or L[i] >= 150}
        episodes = [i for i in range(800) if i not in checked]
        np.random.default_rng(62).shuffle(episodes)  # a random order: any prefix is a random subset
    print(f"code {agents.__file__}; {len(episodes)} episodes", flush=True)
    with ProcessPoolExecutor(workers, initializer=init) as pool, open(out, "a") as f:
        n = bad = 0
        for res in pool.map(run, episodes):
            f.write(json.dumps(res) + "\n"); f.flush()
            n += 1; bad += not res["identical"]
            if n % 20 == 0 or not res["identical"]:
                print(f"{time.strftime('%H:%M:%S')} {n}/{len(episodes)} checked, {bad} differ" + ("" if res["identical"] else f": {res}"), flush=True)
    print(f"done: {n} checked, {bad} differ", flush=True)
