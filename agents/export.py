"""Policy checkpoints: a trained agent's acting network alone, small enough to ship (results/policies/).

A trainer's ``agent.pt`` carries the actor, the critic, both target networks and both optimisers' states
(about 1.2 MB for a DDPG operation policy). :func:`export_policy` keeps what acting needs: the DDPG actor
(online, or the Polyak-averaged target actor, A25) or the DQN/DDQN Q-network, and the same provenance
(config, spaces, env keyword arguments, seed), so :func:`agents.checkpoint.load_policy` and
``plmr evaluate`` run it like the original. A master's env factory names its sub-policies by path: pass
``sub_policies`` to point them at the shipped copies (e.g. paths relative to the repository root).
"""
from __future__ import annotations

import copy
import hashlib
from pathlib import Path
from typing import Any

import torch

from agents.checkpoint import CheckpointError, _read_payload, write_payload

ACTORS = ("online", "target")


def export_policy(src: str | Path, dst: str | Path, *, actor: str = "online",
                  sub_policies: dict[str, str] | None = None) -> Path:
    """Write the policy checkpoint of trainer checkpoint ``src`` to ``dst`` (see the module doc); ``actor`` is
    checked by :func:`acting_state`, before anything is written."""
    src = Path(src)
    payload = _read_payload(src)
    out = {k: copy.deepcopy(v) for k, v in payload.items() if k != "state"}
    out["state"] = acting_state(payload, actor, src)
    if sub_policies is not None:
        factory = dict(out.get("env_kwargs") or {})
        if "sub_policies" not in factory:
            raise CheckpointError(f"checkpoint {str(src)!r} names no sub-policies (not a master's trainer checkpoint)")
        factory["sub_policies"] = {k: str(v) for k, v in sub_policies.items()}
        out["env_kwargs"] = factory
    out["extra"] = {**dict(out.get("extra") or {}), "exported_from": str(src), "exported_actor": actor,
                    "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest()}
    return write_payload(dst, out, compress=True)


def acting_state(payload: dict[str, Any], actor: str, src: Path) -> dict[str, Any]:
    """What acting needs of checkpoint ``payload`` (read from ``src``): a DDPG actor (``online``, or the
    ``target`` actor of a trainer checkpoint) or a DQN/DDQN Q-network, with the update count."""
    if actor not in ACTORS:
        raise ValueError(f"actor {actor!r}: allowed {', '.join(ACTORS)}")
    state = payload["state"]
    if payload["algo"] == "ddpg":
        if "critic" not in state and actor == "target":
            raise CheckpointError(f"checkpoint {str(src)!r} is a policy checkpoint already: it has no target actor")
        small = {"actor": state["actor_target" if actor == "target" else "actor"]}
    elif payload["algo"] in ("dqn", "ddqn"):
        if actor == "target":
            raise ValueError(f"actor 'target': allowed only for a DDPG checkpoint, {str(src)!r} is {payload['algo']}")
        small = {"qnet": state["qnet"]}
    else:
        raise CheckpointError(f"checkpoint {str(src)!r} holds {payload['algo']!r}: allowed a DDPG or DQN/DDQN agent")
    small["n_updates"] = int(state.get("n_updates", 0))
    return {k: (v.clone() if torch.is_tensor(v) else v) for k, v in small.items()}
