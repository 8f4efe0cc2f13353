"""One-file agent checkpoints: save atomically, load with checks, refuse anything doubtful.

File layout: ``MAGIC`` (8 bytes) + SHA-256 of the payload (32 bytes) + payload, where the payload is a
``torch.save`` of a dict of *plain types and tensors only* (no numpy arrays, no pickled classes). Loading
checks the magic and the digest first (so a truncated or bit-flipped file is refused before unpickling)
and then uses ``torch.load(..., weights_only=True)``: a checkpoint cannot execute code on load. A shipped
policy checkpoint (:mod:`agents.export`, :mod:`agents.ensemble`) is stored compressed: ``MAGIC_ZLIB``, the
SHA-256 of the stored bytes, and the zlib-compressed payload (the same tensors, bit for bit; 9 % smaller).

Payload keys: format_version (:data:`agents.io.FORMAT_VERSION`), plmr_version, algo, policy, env_id,
env_kwargs, obs_space / action_space descriptions, config (``model_dump(mode="json")``) and config_hash,
seed, state (``agent.state_dict()``), extra.
"""
from __future__ import annotations

import hashlib
import io
import zlib
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from pydantic import BaseModel, ValidationError

from agents.base import OffPolicyAgent, Policy
from agents.io import FORMAT_VERSION, atomic_write_bytes, config_hash

MAGIC = b"PLMRCKP1"
MAGIC_ZLIB = b"PLMRCKZ1"
_DIGEST = 32
_MAX_PAYLOAD = 1 << 30  #: bytes a compressed checkpoint may expand to (a guard against a crafted file)
_REQUIRED = ("format_version", "algo", "policy", "env_id", "env_kwargs", "obs_space", "action_space",
             "config", "config_hash", "seed", "state")


class CheckpointError(Exception):
    """A checkpoint that cannot be used; the message names the file and what is wrong."""


def describe_space(space: gym.Space) -> dict[str, Any]:
    """A plain-type description of a Box or Discrete space (what a checkpoint stores and compares)."""
    if isinstance(space, gym.spaces.Box):
        return {"type": "Box", "shape": list(space.shape), "low": np.asarray(space.low, dtype=np.float64).ravel().tolist(),
                "high": np.asarray(space.high, dtype=np.float64).ravel().tolist()}
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    raise TypeError(f"cannot describe space {space!r} (only Box and Discrete)")


def build_space(desc: dict[str, Any]) -> gym.Space:
    """Rebuild a space from :func:`describe_space` output (float32 Box)."""
    if desc["type"] == "Box":
        shape = tuple(desc["shape"])
        low = np.asarray(desc["low"], dtype=np.float32).reshape(shape)
        high = np.asarray(desc["high"], dtype=np.float32).reshape(shape)
        return gym.spaces.Box(low=low, high=high, shape=shape, dtype=np.float32)
    if desc["type"] == "Discrete":
        return gym.spaces.Discrete(int(desc["n"]), start=int(desc["start"]))
    raise ValueError(f"unknown space type {desc['type']!r}")


def _same_space(a: dict[str, Any], b: dict[str, Any]) -> bool:
    if a["type"] != b["type"]:
        return False
    if a["type"] == "Discrete":
        return a["n"] == b["n"] and a["start"] == b["start"]
    return (list(a["shape"]) == list(b["shape"])
            and np.allclose(np.float32(a["low"]), np.float32(b["low"]), rtol=0, atol=0, equal_nan=True)
            and np.allclose(np.float32(a["high"]), np.float32(b["high"]), rtol=0, atol=0, equal_nan=True))


def _plain(obj: Any) -> Any:
    """``obj`` reduced to types ``torch.load(weights_only=True)`` accepts (numpy -> lists, Path etc. -> str)."""
    if obj is None or isinstance(obj, (bool, int, float, str, torch.Tensor)):
        return obj
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.generic, np.ndarray)):
        return obj.tolist()
    if hasattr(obj, "model_dump"):
        return _plain(obj.model_dump(mode="json"))
    return str(obj)


def _plmr_version() -> str:
    try:
        return metadata.version("plmr")
    except metadata.PackageNotFoundError:
        return "unknown"


def save_agent(path: str | Path, agent: OffPolicyAgent, *, policy: str, env_id: str, env_kwargs: dict[str, Any],
               config: BaseModel, extra: dict[str, Any] | None = None) -> Path:
    """Write ``agent`` and its provenance to ONE file at ``path``, atomically.

    ``env_kwargs`` and ``extra`` are reduced to plain types (str, numbers, bools, None, lists, dicts,
    tensors; numpy values become lists, paths and other objects their ``str``), so the file loads with
    ``weights_only=True``.
    """
    cfg = config.model_dump(mode="json")
    payload = {
        "format_version": FORMAT_VERSION,
        "plmr_version": _plmr_version(),
        "algo": agent.algo,
        "policy": str(policy),
        "env_id": str(env_id),
        "env_kwargs": _plain(dict(env_kwargs)),
        "obs_space": describe_space(agent.obs_space),  # type: ignore[attr-defined]
        "action_space": describe_space(agent.action_space),  # type: ignore[attr-defined]
        "config": cfg,
        "config_hash": config_hash(cfg),
        "seed": int(agent.seed),  # type: ignore[attr-defined]
        "state": agent.state_dict(),
        "extra": _plain(dict(extra or {})),
    }
    return write_payload(path, payload)


def write_payload(path: str | Path, payload: dict[str, Any], *, compress: bool = False) -> Path:
    """The checkpoint file format: magic, SHA-256 of the stored payload, the torch-saved payload (zlib-compressed
    when ``compress``, under ``MAGIC_ZLIB``); written atomically."""
    buf = io.BytesIO()
    torch.save(payload, buf)
    data = zlib.compress(buf.getvalue(), 9) if compress else buf.getvalue()
    return atomic_write_bytes(path, (MAGIC_ZLIB if compress else MAGIC) + hashlib.sha256(data).digest() + data)


def _read_payload(path: Path) -> dict[str, Any]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be read: {exc.strerror or exc}") from exc
    magic = raw[: len(MAGIC)]
    if len(raw) < len(MAGIC) + _DIGEST or magic not in (MAGIC, MAGIC_ZLIB):
        raise CheckpointError(f"checkpoint {str(path)!r} is not a plmr agent checkpoint (bad magic or too short)")
    digest, data = raw[len(MAGIC): len(MAGIC) + _DIGEST], raw[len(MAGIC) + _DIGEST:]
    if hashlib.sha256(data).digest() != digest:
        raise CheckpointError(f"checkpoint {str(path)!r} is truncated or corrupt (checksum mismatch)")
    if magic == MAGIC_ZLIB:
        inflate = zlib.decompressobj()
        try:
            data = inflate.decompress(data, _MAX_PAYLOAD)
        except zlib.error as exc:
            raise CheckpointError(f"checkpoint {str(path)!r} cannot be decompressed: {exc}") from exc
        if inflate.unconsumed_tail or not inflate.eof:
            raise CheckpointError(f"checkpoint {str(path)!r} expands beyond {_MAX_PAYLOAD} bytes or is cut short")
    try:
        payload = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means the same thing here
        raise CheckpointError(f"checkpoint {str(path)!r} cannot be unpickled: {type(exc).__name__}") from exc
    if not isinstance(payload, dict):
        raise CheckpointError(f"checkpoint {str(path)!r} holds {type(payload).__name__}, not a checkpoint dict")
    missing = [k for k in _REQUIRED if k not in payload]
    if missing:
        raise CheckpointError(f"checkpoint {str(path)!r} lacks keys {missing}")
    if payload["format_version"] != FORMAT_VERSION:
        raise CheckpointError(f"checkpoint {str(path)!r} has format_version {payload['format_version']}, "
                              f"this plmr reads {FORMAT_VERSION}")
    return payload


def first_non_finite(state: Any, prefix: str = "") -> str | None:
    """The dotted name of the first floating tensor (or float) in ``state`` holding NaN or inf, else None."""
    if isinstance(state, torch.Tensor):
        if state.is_floating_point() or state.is_complex():
            return None if bool(torch.isfinite(state).all()) else (prefix or "(tensor)")
        return None
    if isinstance(state, float):
        return None if np.isfinite(state) else (prefix or "(value)")
    if isinstance(state, dict):
        items = state.items()
    elif isinstance(state, (list, tuple)):
        items = enumerate(state)
    else:
        return None
    for key, value in items:
        found = first_non_finite(value, f"{prefix}.{key}" if prefix else str(key))
        if found is not None:
            return found
    return None


def load_meta(path: str | Path) -> dict[str, Any]:
    """The checked checkpoint payload without its ``state`` (cheap provenance look-up for caches)."""
    payload = _read_payload(Path(path))
    return {k: v for k, v in payload.items() if k != "state"}


def load_agent(path: str | Path, *, expect_policy: str | None = None, expect_env_id: str | None = None,
               env: Any = None) -> tuple[OffPolicyAgent | Any, dict[str, Any]]:
    """Rebuild the agent saved at ``path``; returns ``(agent, meta)`` (meta = payload without ``state``).

    Raises :class:`CheckpointError` when the file is missing, unreadable, truncated or corrupt, of another
    format version, of another policy or env than expected, or when ``env`` (anything with
    ``observation_space`` and ``action_space``) has spaces other than the checkpoint's.
    """
    from agents.config import DDPGConfig, DQNConfig
    from agents.ddpg import DDPG
    from agents.dqn import DQN

    path = Path(path)
    payload = _read_payload(path)
    meta = {k: v for k, v in payload.items() if k != "state"}
    where = f"checkpoint {str(path)!r}"
    if expect_policy is not None and payload["policy"] != expect_policy:
        raise CheckpointError(f"{where} holds policy {payload['policy']!r}, expected {expect_policy!r}")
    if expect_env_id is not None and payload["env_id"] != expect_env_id:
        raise CheckpointError(f"{where} was trained on env {payload['env_id']!r}, expected {expect_env_id!r}")
    if env is not None:
        for key, space in (("obs_space", env.observation_space), ("action_space", env.action_space)):
            try:
                given = describe_space(space)
            except TypeError as exc:
                raise CheckpointError(f"{where}: env {key} {space!r} is not Box/Discrete") from exc
            if not _same_space(payload[key], given):
                raise CheckpointError(f"{where} has {key} {payload[key]}, the env has {given}")
    bad = first_non_finite(payload["state"])
    if bad is not None:
        raise CheckpointError(f"{where} has non-finite weights (NaN or inf in {bad!r}): allowed only finite values "
                              "(the run diverged; use an earlier checkpoint, e.g. best.pt, or retrain)")
    if config_hash(payload["config"]) != payload["config_hash"]:
        raise CheckpointError(f"{where}: config does not match its config_hash (edited?)")
    try:
        obs_space, action_space = build_space(payload["obs_space"]), build_space(payload["action_space"])
        algo = payload["algo"]
        if algo == "ddpg":
            agent: OffPolicyAgent = DDPG(obs_space, action_space, DDPGConfig(**payload["config"]), payload["seed"])
        elif algo in ("dqn", "ddqn"):
            agent = DQN(obs_space, action_space, DQNConfig(**payload["config"]), payload["seed"])
            if agent.algo != algo:
                raise CheckpointError(f"{where}: algo {algo!r} disagrees with config.double={agent.config.double}")
        elif algo == "ensemble":  # K DDPG actors acting by their mean (agents.ensemble, A35)
            from agents.ensemble import EnsemblePolicy

            return EnsemblePolicy.from_state(obs_space, action_space, DDPGConfig(**payload["config"]),
                                             payload["state"], payload["seed"],
                                             list(payload["extra"]["member_seeds"])), meta
        else:
            raise CheckpointError(f"{where} holds unknown algo {algo!r}")
        agent.load_state_dict(payload["state"])
    except CheckpointError:
        raise
    except (ValidationError, KeyError, ValueError, TypeError, RuntimeError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
        raise CheckpointError(f"{where} cannot be restored: {type(exc).__name__}: {first}") from exc
    return agent, meta


def trainer_env_factory(meta: dict[str, Any]) -> dict[str, Any] | None:
    """The env factory (``agents.trainer.EnvFactory.as_dict()``) that a trainer's checkpoint stores as its
    ``env_kwargs``, or None for a checkpoint written otherwise (whose ``env_kwargs`` are the env's own)."""
    kwargs = meta.get("env_kwargs") or {}
    return dict(kwargs) if {"policy", "env_id", "env_kwargs"} <= set(kwargs) else None


def load_policy(path: str | Path, *, expect_policy: str | None = None, expect_env_id: str | None = None,
                env: Any = None) -> Policy:
    """The agent at ``path`` as a :class:`~agents.base.Policy` (``predict(obs, deterministic=True)``).

    Its ``trained_env_kwargs`` are the keyword arguments of the env it was trained on (a trainer's
    checkpoint stores its env factory; these are that factory's ``env_kwargs``), so that an env that runs it
    as a sub-policy knows its interface (``sim2d.envs.sub_policy_frame``)."""
    agent, meta = load_agent(path, expect_policy=expect_policy, expect_env_id=expect_env_id, env=env)
    factory = trainer_env_factory(meta)
    agent.trained_env_kwargs = dict((factory["env_kwargs"] or {}) if factory else meta["env_kwargs"])
    return agent
