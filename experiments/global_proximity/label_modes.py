"""How multi-modal the planner expert's labels are: for samples of D, the nearest neighbour (standardised
observations) from another episode, and the cosine between the two labels u* (normalised torques). A negative
cosine means the two neighbouring states are labelled to move opposite ways (evidence for departure A32).

    python experiments/global_proximity/label_modes.py cache/expert/dataset-c204c224015c.npz
"""
from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("dataset")
    p.add_argument("--samples", type=int, default=3000)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    from sklearn.neighbors import NearestNeighbors

    from agents.expert.dataset import Dataset

    ds = Dataset.load(a.dataset)
    x = (ds.obs - ds.obs.mean(0)) / np.maximum(ds.obs.std(0), 0.01)
    y = ds.actions / np.abs(ds.actions).max(0)
    idx = np.random.default_rng(a.seed).choice(len(x), min(a.samples, len(x)), replace=False)
    dists, nbrs = NearestNeighbors(n_neighbors=30).fit(x).kneighbors(x[idx])
    cos, near = [], []
    for i, row, drow in zip(idx, nbrs, dists):
        other = [(j, d) for j, d in zip(row, drow) if ds.episode[j] != ds.episode[i]]
        if other:
            j, d = other[0]
            cos.append(y[i] @ y[j] / (np.linalg.norm(y[i]) * np.linalg.norm(y[j]) + 1e-9))
            near.append(d)
    cos, near = np.array(cos), np.array(near)
    close = near < np.median(near)
    print(f"{a.dataset}: {len(cos)} samples with a neighbour from another episode")
    print(f"opposite labels (cosine < 0): {np.mean(cos < 0):.3f}; in the closer half: {np.mean(cos[close] < 0):.3f}")
    print("cosine quantiles 5/25/50 %:", np.round(np.quantile(cos, [0.05, 0.25, 0.5]), 2).tolist())
    return 0


if __name__ == "__main__":
    sys.exit(main())
