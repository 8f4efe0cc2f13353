"""An ensemble of independently trained DDPG actors that acts by their mean action (departure A35).

The global obstacle-avoidance policy is a clone of the RRT-forest expert fine-tuned by DDPG (Sect. 2.2.3,
eq. 5, 13). Clones trained from different seeds on the same expert data set D make different errors: each
one's tracking error sends it into an obstacle on other tasks. The mean of K such actors' actions,
mu(S) = (1/K) sum_k mu_k(S), is a standard way to cut that variance (bagging); it stays inside the action
bounds, since each member's action does. Every member is the unchanged recipe (imitation, then DDPG
fine-tuning) at its own training seed, so the ensemble is K runs of the paper's method, averaged when acting.

File format: one :mod:`agents.checkpoint` file with ``algo = "ensemble"`` whose ``state`` is
``{"members": [policy state, ...]}``: each member's acting network as :mod:`agents.export` keeps it, with
the members' common config, spaces and env keyword arguments (they must agree), and the members' seeds and
source files in ``extra``. :func:`agents.checkpoint.load_agent` rebuilds it as an :class:`EnsemblePolicy`.
"""
from __future__ import annotations

import copy
import hashlib
from pathlib import Path
from typing import Any

import numpy as np

from agents.base import predict_action

#: provenance keys that every member must share (what the actor was trained on and with; each member is DDPG)
SHARED_KEYS = ("policy", "env_id", "env_kwargs", "obs_space", "action_space", "config_hash")


class EnsemblePolicy:
    """K DDPG actors acting by their mean action; ``predict`` takes one observation or a batch."""

    algo = "ensemble"

    def __init__(self, members: list[Any], seed: int, member_seeds: list[int]) -> None:
        if len(members) < 2:
            raise ValueError(f"an ensemble needs at least 2 members, got {len(members)}")
        self.members = list(members)
        self.seed = int(seed)
        self.member_seeds = [int(s) for s in member_seeds]
        self.obs_space = members[0].obs_space
        self.action_space = members[0].action_space

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """The members' mean deterministic action (float32, within bounds because each member's is)."""
        actions = [predict_action(m, obs, True) for m in self.members]
        return np.mean(actions, axis=0, dtype=np.float64).astype(actions[0].dtype)

    @classmethod
    def from_state(cls, obs_space: Any, action_space: Any, config: Any, state: dict[str, Any], seed: int,
                   member_seeds: list[int]) -> EnsemblePolicy:
        """Rebuild the members from an ensemble checkpoint's ``state`` (see the module doc)."""
        from agents.ddpg import DDPG

        states = state["members"]
        if len(states) != len(member_seeds):
            raise ValueError(f"{len(states)} member states but {len(member_seeds)} member seeds")
        members = []
        for member_state, member_seed in zip(states, member_seeds):
            agent = DDPG(obs_space, action_space, config, member_seed)
            agent.load_state_dict(member_state)
            members.append(agent)
        return cls(members, seed, member_seeds)


def export_ensemble(member_paths: list[str | Path], dst: str | Path, *, seed: int, actor: str = "online") -> Path:
    """Write the ensemble of the DDPG checkpoints ``member_paths`` to ``dst``; ``seed`` names the ensemble (e.g.
    its training seed). A policy checkpoint (:mod:`agents.export`) brings the actor it holds, a trainer's
    ``agent.pt`` its ``actor`` (online or target), and an ensemble checkpoint every one of its members (so a
    shipped ensemble grows by new runs without its members' runs)."""
    from agents.checkpoint import CheckpointError, _read_payload, write_payload

    paths = [Path(p) for p in member_paths]
    if len({p.resolve() for p in paths}) != len(paths):
        raise CheckpointError("ensemble members must be distinct files, got a repeated path")
    payloads = [_read_payload(p) for p in paths]
    members = [m for path, payload in zip(paths, payloads) for m in _members_of(path, payload, actor)]
    if len(members) < 2:
        raise CheckpointError(f"an ensemble needs at least 2 member checkpoints, got {len(members)}")
    first = payloads[0]
    for path, payload in zip(paths, payloads):
        for key in SHARED_KEYS:
            if payload[key] != first[key]:
                raise CheckpointError(f"checkpoint {str(path)!r} differs from {str(paths[0])!r} in {key}: "
                                      "allowed only members of one recipe, policy and env")
    seeds = [m["seed"] for m in members]
    if len(set(seeds)) != len(seeds):
        raise CheckpointError(f"ensemble members must have distinct training seeds, got {seeds}")
    out = {k: copy.deepcopy(v) for k, v in first.items() if k not in ("state", "extra")}
    out["algo"] = "ensemble"
    out["seed"] = int(seed)
    out["state"] = {"members": [m["state"] for m in members]}
    out["extra"] = {"member_seeds": seeds, "combine": "mean", "member_sha256": [m["sha256"] for m in members],
                    "member_extra": [m["extra"] for m in members]}
    return write_payload(dst, out, compress=True)


def _members_of(path: Path, payload: dict[str, Any], actor: str) -> list[dict[str, Any]]:
    """The members that checkpoint ``payload`` (read from ``path``) brings: its own actor, or an ensemble's."""
    from agents.checkpoint import CheckpointError
    from agents.export import acting_state

    if payload["algo"] == "ensemble":
        extra = payload["extra"]
        return [{"state": state, "seed": int(s), "sha256": digest, "extra": dict(more)}
                for state, s, digest, more in zip(payload["state"]["members"], extra["member_seeds"],
                                                   extra["member_sha256"], extra["member_extra"])]
    if payload["algo"] != "ddpg":
        raise CheckpointError(f"checkpoint {str(path)!r} is {payload['algo']}: allowed only DDPG members "
                              "or an ensemble of them")
    return [{"state": acting_state(payload, actor if "critic" in payload["state"] else "online", path),
             "seed": int(payload["seed"]), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
             "extra": dict(payload.get("extra") or {})}]
