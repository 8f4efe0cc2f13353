"""Proximity features for the global policy: does knowing its clearance to the obstacles let the clone fit the
planner expert? (An A/B on the same expert data D, no DAgger, no DDPG.)

The global policy's Table 1 state (P_m, P_j, C, D, M_wp, M_tp_g) carries the obstacles only implicitly: the
net must learn where the conductors, clamps, weights and bolts are from the joint angles and the mesh
offsets. 9 of 20 collisions of the shipped FD-5 low seed-0 policy happen within 0.8 s of the start (60
held-out episodes), from a start at least 1 cm clear of everything: the first moves go the wrong way.

The features are sim2d.proximity's (departure A32): the clearance of each of the 5 arm capsules to the
nearest obstacle or non-adjacent link and the gradient of the smallest with respect to the 4 joint angles.

The features come from a D collected with ``proximity = true`` (its last 9 columns; the first 25 are
bit-identical to the D without), or D's episodes are replayed (reset with their seed, the executed actions
stepped; the world is deterministic, checked against D's stored observations) to compute them.

    python experiments/global_proximity/proximity.py --dataset cache/expert/dataset-a0b16a52bf54.npz \
        --damper FD-5 --difficulty low --seeds 0 1 2 --arms none prox --reweight 3 --out ab.csv
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from sim2d.proximity import PROXIMITY_SIZE, proximity_features as features


def replay_features(ds, damper: str, difficulty: str) -> np.ndarray:
    import sim2d

    env = sim2d.make_env("global", damper=damper, difficulty=difficulty)
    ep = env.unwrapped.episode
    out = np.zeros((len(ds), PROXIMITY_SIZE), np.float32)
    worst = 0.0
    for e in np.unique(ds.episode):
        rows = np.flatnonzero(ds.episode == e)
        obs, _ = env.reset(seed=int(ds.episodes["seed"][e]))
        for j in rows:
            worst = max(worst, float(np.abs(obs - ds.obs[j]).max()))
            out[j] = features(ep)
            obs, *_ = env.step(ds.executed[j])
    if worst > 1e-5:
        raise RuntimeError(f"replay diverged from D (max |obs - D| = {worst:.3g})")
    return out


class ProximityPolicy:
    """A cloned actor on (obs, features) or on obs alone."""

    def __init__(self, actor, episode, use_features: bool) -> None:
        self.actor, self.episode, self.use = actor, episode, use_features

    def predict(self, obs, deterministic=True):
        import torch

        f = features(self.episode)
        x = np.concatenate([obs, {"none": f[:0], "prox": f, "clear": f[:5]}[self.use]])
        with torch.no_grad():
            return self.actor(torch.as_tensor(x[None], dtype=torch.float32))[0].numpy()


def clone(x, y, low, high, seed: int, reweight: int = 0, sigma: float = 0.2):
    """Eq. 5 as the imitation expert clones (40 epochs, normalised inputs), then ``reweight`` mode-seeking
    refits (:func:`agents.imitation.mode_seeking_refits`)."""
    import torch

    from agents.imitation import behaviour_clone, mode_seeking_refits
    from agents.imitation_config import ImitationConfig
    from agents.networks import Actor

    torch.manual_seed(seed)
    actor = Actor(x.shape[1], 4, low, high)
    behaviour_clone(actor, x, y, epochs=40, batch_size=256, lr=1e-3, seed=seed, normalise_inputs=True)
    mode_seeking_refits(actor, x, y, ImitationConfig(mode_refits=reweight, mode_sigma=sigma), seed)
    return actor


def evaluate(actor, damper, difficulty, use_features, episodes, seed0):
    import sim2d

    env = sim2d.make_env("global", damper=damper, difficulty=difficulty)
    pol = ProximityPolicy(actor, env.unwrapped.episode, use_features)
    succ = coll = 0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed0 + i)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(pol.predict(obs))
            done = term or trunc
        succ += bool(info.get("success"))
        coll += bool(info.get("collision"))
    return succ / episodes, coll / episodes


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--dataset", type=Path, required=True)
    p.add_argument("--damper", default="FD-5")
    p.add_argument("--difficulty", default="low")
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--eval-seed", type=int, default=1_000_000)
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--arms", nargs="+", default=["none", "prox"], help="none | prox | clear (5 clearances only)")
    p.add_argument("--reweight", type=int, default=0)
    p.add_argument("--sigma", type=float, default=0.2)
    a = p.parse_args(argv)
    import torch

    from agents.expert.dataset import Dataset

    torch.set_num_threads(1)
    ds = Dataset.load(a.dataset)
    t0 = time.time()
    if ds.obs.shape[1] == 25 + PROXIMITY_SIZE:  # a D collected with proximity = true: its last columns
        ds.obs, feats = ds.obs[:, :25], ds.obs[:, 25:]
    else:
        cache = a.dataset.with_suffix(".a32.npy")
        feats = np.load(cache) if cache.is_file() else replay_features(ds, a.damper, a.difficulty)
        np.save(cache, feats)
    print(f"features of {len(ds)} samples in {time.time() - t0:.0f} s; share with clearance < 2 cm: "
          f"{float(np.mean(feats[:, :5].min(1) < 0.2)):.2f}", flush=True)
    import sim2d

    space = sim2d.make_env("global", damper=a.damper, difficulty=a.difficulty).action_space
    train, _ = ds.split(0.2, 0)
    rows = []
    for seed in a.seeds:
        for arm in a.arms:
            cols = {"none": feats[:, :0], "prox": feats, "clear": feats[:, :5]}[arm]
            x = np.concatenate([ds.obs, cols], 1)
            actor = clone(x[train], ds.actions[train], space.low, space.high, seed, a.reweight, a.sigma)
            s, c = evaluate(actor, a.damper, a.difficulty, arm, a.episodes, a.eval_seed)
            rows.append({"seed": seed, "features": arm, "reweight": a.reweight, "sigma": a.sigma,
                         "success": s, "collision": c})
            print(json.dumps(rows[-1]), flush=True)
    if a.out:
        import pandas as pd

        a.out.parent.mkdir(parents=True, exist_ok=True)
        pd.DataFrame(rows).assign(dataset=str(a.dataset), episodes=a.episodes, eval_seed=a.eval_seed).to_csv(
            a.out, mode="a", header=not a.out.is_file(), index=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
