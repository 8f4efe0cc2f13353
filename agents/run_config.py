"""The typed config of one training run (:class:`TrainConfig`), its TOML reader and writer.

``make_config(file, overrides)`` merges defaults <- a TOML file <- command-line overrides and validates
the result with pydantic; any problem is a :class:`ConfigError` of ONE line naming the source (the
file, or "command line"), the key, the value and what is allowed. :func:`config_to_toml` writes the
config actually used (all defaults filled in) so that ``--config`` reads it back to an equal config.
The hyperparameters of Sect. 4 live in :mod:`agents.config` (:class:`DDPGConfig`, :class:`DQNConfig`).
"""
from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agents.config import DDPGConfig, DQNConfig
from agents.imitation_config import ImitationConfig
from sim2d.tasks import SUBTASKS as SUB_POLICY_NAMES  # the sub-policies of eq. 9

POLICY_NAMES = ("global", "approach", "tighten", "single", "master")  #: mirrors sim2d.POLICIES


class ConfigError(ValueError):
    """A bad run config: one line naming the file, the key, the value and what is allowed."""


class TrainConfig(BaseModel):
    """One training run. Budgets count environment steps delivered to the learner."""

    model_config = ConfigDict(extra="forbid")

    policy: Literal["global", "approach", "tighten", "single", "master"] = Field(
        "global", description="Which policy to train (sim2d env of that policy).")
    damper: Literal["FD-5", "FDZ-5F"] = Field("FD-5", description="Damper model of the target (Table 2).")
    difficulty: Literal["low", "high"] = Field("low", description="Task difficulty level (Sect. 4.3).")
    algo: Literal["ddpg", "dqn", "ddqn"] | None = Field(
        None, description="Learning algorithm; default ddqn for the master, ddpg otherwise.")
    env_id: str | None = Field(
        None, description="Train on this registered Gymnasium id instead of the sim2d env (tests, benchmarks).")
    interface: Literal["bolt", "paper"] = Field(
        "bolt", description="Operation-policy interface (sim2d.interface): 'bolt' (bolt-frame errors, tool twist, the socket's own spin: "
                            "learnable, departures A22, A26) or 'paper' (world-frame errors, joint torques, tightening by axial feed). "
                            "env_kwargs override it; ignored with env_id.")
    env_kwargs: dict[str, Any] = Field(default_factory=dict, description="Extra keyword arguments of the env.")
    train_env_kwargs: dict[str, Any] = Field(
        default_factory=dict, description="Extra env keyword arguments of the training envs only (evaluation uses env_kwargs alone), e.g. the approach env's start_distance (departure A20).")
    steps: int | None = Field(None, ge=1, le=10**10, description="Budget in env steps (default 100000 if no episodes).")
    episodes: int | None = Field(None, ge=1, le=10**8, description="Budget in finished training episodes.")
    workers: int = Field(1, ge=1, le=64, description="Parallel workers (APCE); 1 runs in-process, deterministically.")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="Run seed: networks, noise, replay, worker and eval seeds.")
    eval_every: int = Field(10_000, ge=0, description="Evaluate at step 0 and every this many env steps (0: only at the end).")
    eval_episodes: int = Field(10, ge=0, le=100_000, description="Episodes per evaluation (0: no evaluation).")
    checkpoint_every: int = Field(50_000, ge=0, description="Write resume.pt/agent.pt every this many env steps (0: only at the end).")
    broadcast_every: int = Field(
        10, ge=1, description="Send actor parameters to workers every this many env steps (10 = the paper's 1 s sampling period at 10 Hz).")
    chunk_size: int = Field(64, ge=1, le=65_536, description="Transitions per worker message (workers > 1).")
    save_buffer: bool = Field(True, description="Include the replay buffer in resume.pt (exact resume; can be large).")
    init: Literal["none", "imitation", "scripted"] = Field(
        "none", description="Actor initialisation: imitation of the random-forest expert (global policy only, Sect. 2.2.3), "
                            "or behaviour cloning + DAgger of the scripted controller (any operation or single policy, departure A19).")
    init_from: str | None = Field(
        None, description="DDPG operation or single policy: start from the actor of this checkpoint of the same policy "
                          "and spaces (a trainer's agent.pt or a shipped policy), e.g. one trained on another damper "
                          "(departure A31); {damper}, {difficulty} and {seed} are filled in from the run.")
    sub_policies: dict[Literal["global", "approach", "tighten"], str] = Field(
        default_factory=dict, description="Master only: checkpoint path of each frozen operation policy.")
    ddpg: DDPGConfig = Field(default_factory=DDPGConfig, description="DDPG hyperparameters (operation policies).")
    dqn: DQNConfig = Field(default_factory=DQNConfig, description="DQN/DDQN hyperparameters (master policy).")
    demos: Literal["none", "scripted"] = Field(
        "none", description="Start with the scripted controller's demonstrations in the replay buffer (and as the bc_alpha target): none (paper) or scripted (departure A18).")
    demo_episodes: int = Field(100, ge=1, le=100_000, description="Scripted demonstration episodes (demos = 'scripted').")
    ensemble: int = Field(
        1, ge=1, le=16, description="DDPG operation policy: train this many members of this config, member j at seed "
                                    "seed + j * ensemble_seed_stride, and act by their actors' mean action "
                                    "(agents.ensemble, departure A35); 1: one policy, the paper's.")
    ensemble_seed_stride: int = Field(
        1000, ge=1, le=2**30, description="Seed distance between ensemble members (ensemble > 1); a stride of at "
                                          "least the number of runs' seeds keeps every run's members disjoint.")
    imitation: ImitationConfig = Field(default_factory=ImitationConfig,
                                       description="Expert data, random forest, cloning and DAgger of init = 'imitation' (Sect. 2.2.3).")

    @model_validator(mode="after")
    def _check(self) -> TrainConfig:
        if self.steps is not None and self.episodes is not None:
            raise ValueError("set either steps or episodes, not both")
        if self.steps is None and self.episodes is None:
            self.steps = 100_000
        if self.algo is None:
            self.algo = "ddqn" if self.policy == "master" else "ddpg"
        if self.env_id is None:
            if self.policy == "master" and self.algo == "ddpg":
                raise ValueError("the master policy is discrete: algo must be dqn or ddqn")
            if self.policy != "master" and self.algo != "ddpg":
                raise ValueError(f"policy {self.policy!r} has continuous torques: algo must be ddpg")
            if self.policy == "master":
                missing = [k for k in SUB_POLICY_NAMES if k not in self.sub_policies]
                if missing:
                    raise ValueError(f"the master needs sub-policy checkpoints for {', '.join(missing)} "
                                     "(--sub-policy NAME=PATH or [sub_policies])")
        if self.ddpg.obs_norm == "indicators" and self.env_id is not None:
            raise ValueError("ddpg.obs_norm 'indicators' needs a sim2d policy env (the Table 1 layout), not env_id")
        if self.demos != "none" and (self.env_id is not None or self.policy == "master" or self.init == "imitation"):
            raise ValueError("demos 'scripted' is for a sim2d operation or single policy without init 'imitation'")
        if (self.init == "scripted" or self.demos == "scripted") and self.interface == "bolt" \
                and self.policy in ("approach", "tighten") and self.env_kwargs.get("frame", "bolt") == "bolt":
            raise ValueError(f"init/demos 'scripted' on {self.policy!r}: the scripted controller acts in joint torques, "
                             "set interface = 'paper' (or env_kwargs frame = 'joint')")
        if self.init == "imitation" and self.policy != "global":
            raise ValueError(f"init 'imitation' is for the global policy only, not {self.policy!r}")
        if self.init == "scripted":
            if self.env_id is not None or self.policy == "master":
                raise ValueError("init 'scripted' is for a sim2d operation or single policy (the scripted controller drives those)")
            if self.demos != "none":
                raise ValueError("init 'scripted' already starts from the scripted demonstrations: leave demos = 'none'")
        if self.init_from is not None and (self.policy == "master" or self.env_id is not None or self.init != "none"
                                           or self.demos != "none"):
            raise ValueError(f"init_from {self.init_from!r}: allowed only for a sim2d operation or single policy with "
                             "init = 'none' and demos = 'none' (it replaces their initial actor)")
        if self.ensemble > 1:
            if self.algo != "ddpg" or self.policy not in SUB_POLICY_NAMES or self.env_id is not None:
                raise ValueError(f"ensemble {self.ensemble}: allowed only for a sim2d DDPG operation policy "
                                 "(global, approach, tighten)")
            if self.seed + (self.ensemble - 1) * self.ensemble_seed_stride > 2**31 - 1:
                raise ValueError(f"ensemble {self.ensemble} with ensemble_seed_stride {self.ensemble_seed_stride} "
                                 f"from seed {self.seed}: allowed member seeds up to 2147483647")
        check_sane_hyperparameters(self)
        if self.sub_policies and self.policy != "master":
            raise ValueError(f"sub_policies {sorted(self.sub_policies)} given for policy {self.policy!r}: allowed only "
                             "for the master policy")
        if self.algo in ("dqn", "ddqn"):
            double = self.algo == "ddqn"
            if "double" in self.dqn.model_fields_set and self.dqn.double != double:
                raise ValueError(f"algo {self.algo!r} contradicts dqn.double = {str(self.dqn.double).lower()}")
            if self.dqn.double != double:
                self.dqn = self.dqn.model_copy(update={"double": double})
        return self

    @property
    def agent_config(self) -> DDPGConfig | DQNConfig:
        return self.ddpg if self.algo == "ddpg" else self.dqn


#: sane ranges checked before any work starts (beyond the per-field bounds): finite numbers everywhere, and
#: sizes that can be allocated and make sense together
MAX_BUFFER_SIZE = 10**8  #: transitions (already ~20 GB for a 20-dimensional observation)
MAX_BATCH_SIZE = 65_536
MAX_HIDDEN = 8192  #: network width
MAX_UPDATES_PER_STEP = 1000
MAX_FLOAT32 = 3.4e38  #: the networks compute in float32: a larger number becomes inf there
MAX_SCALE = 1e6  #: reward_scale, bc_alpha
MAX_NOISE_STD = 10.0  #: OU std in normalised action units ([-1, 1]): beyond this the actions only saturate
_LEARNING_RATES = (("ddpg", "critic_lr"), ("ddpg", "actor_lr"), ("dqn", "lr"), ("imitation", "lr"))


def _non_finite(model: BaseModel, prefix: str) -> tuple[str, Any] | None:
    """The first float field (recursively, sub-models and tuples too) of ``model`` that is NaN or inf."""
    for name in type(model).model_fields:
        value = getattr(model, name)
        key = f"{prefix}{name}"
        if isinstance(value, BaseModel):
            found = _non_finite(value, key + ".")
            if found:
                return found
        for v in (value if isinstance(value, (tuple, list)) else (value,)):
            if isinstance(v, float) and not (math.isfinite(v) and abs(v) <= MAX_FLOAT32):
                return key, v
    return None


def check_sane_hyperparameters(config: TrainConfig) -> None:
    """Refuse (``ValueError``, one line naming the key, the value and what is allowed) hyperparameters that
    would train to NaN, make no updates or cannot be allocated: learning rates outside (0, 1], numbers that
    are not finite in float32, L2 outside [0, 1], replay buffers above :data:`MAX_BUFFER_SIZE`, batches above
    the buffer or :data:`MAX_BATCH_SIZE`, networks wider than :data:`MAX_HIDDEN`, more than
    :data:`MAX_UPDATES_PER_STEP` updates per step, reward scales above :data:`MAX_SCALE`, OU noise above
    :data:`MAX_NOISE_STD` or unstable (mean attraction times sample time above 1)."""
    def bad(key: str, value: Any, allowed: str) -> ValueError:
        return ValueError(f"invalid value {value!r} for {key!r}: allowed {allowed}")

    for section, name in _LEARNING_RATES:
        value = getattr(getattr(config, section), name)
        if not 0.0 < value <= 1.0:
            raise bad(f"{section}.{name}", value, "a learning rate in (0, 1]")
    for section in ("ddpg", "dqn", "imitation"):
        found = _non_finite(getattr(config, section), section + ".")
        if found:
            raise bad(found[0], found[1], f"a finite number (float32: at most {MAX_FLOAT32:g} in size)")
    for section in ("ddpg", "dqn"):
        cfg = getattr(config, section)
        if not 0.0 <= cfg.l2 <= 1.0:
            raise bad(f"{section}.l2", cfg.l2, "an L2 factor in [0, 1]")
        if cfg.buffer_size > MAX_BUFFER_SIZE:
            raise bad(f"{section}.buffer_size", cfg.buffer_size, f"1..{MAX_BUFFER_SIZE} transitions")
        if cfg.batch_size > min(cfg.buffer_size, MAX_BATCH_SIZE):
            raise bad(f"{section}.batch_size", cfg.batch_size,
                      f"1..{MAX_BATCH_SIZE} and at most {section}.buffer_size ({cfg.buffer_size})")
        if max(cfg.hidden) > MAX_HIDDEN:
            raise bad(f"{section}.hidden", list(cfg.hidden), f"widths 1..{MAX_HIDDEN}")
        if section == "ddpg" and cfg.action_hidden > MAX_HIDDEN:
            raise bad("ddpg.action_hidden", cfg.action_hidden, f"1..{MAX_HIDDEN}")
        if cfg.updates_per_step > MAX_UPDATES_PER_STEP:
            raise bad(f"{section}.updates_per_step", cfg.updates_per_step, f"1..{MAX_UPDATES_PER_STEP}")
    d = config.ddpg
    for name in ("reward_scale", "bc_alpha"):
        if getattr(d, name) > MAX_SCALE:
            raise bad(f"ddpg.{name}", getattr(d, name), f"at most {MAX_SCALE:g}")
    for name in ("ou_std", "ou_std_min"):
        if getattr(d, name) > MAX_NOISE_STD:
            raise bad(f"ddpg.{name}", getattr(d, name), f"0..{MAX_NOISE_STD:g} (normalised action units)")
    if d.sample_time > 10.0:
        raise bad("ddpg.sample_time", d.sample_time, "(0, 10] seconds")
    if d.ou_mean_attraction * d.sample_time > 1.0:  # x += theta*(mu - x)*Ts diverges for theta*Ts > 2
        raise bad("ddpg.ou_mean_attraction", d.ou_mean_attraction,
                  f"at most 1/sample_time = {1.0 / d.sample_time:g} (a stable OU process)")
    if not 0.0 <= config.imitation.weight_decay <= 1.0:
        raise bad("imitation.weight_decay", config.imitation.weight_decay, "[0, 1]")
    if config.imitation.batch_size > MAX_BATCH_SIZE:
        raise bad("imitation.batch_size", config.imitation.batch_size, f"1..{MAX_BATCH_SIZE}")


def _fmt_loc(loc: tuple[Any, ...]) -> str:
    return ".".join(str(p) for p in loc if p not in ("[key]",)) or "(config)"


def _allowed_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """The field names of the (nested) model that ``loc[:-1]`` points into."""
    current: Any = model
    for part in loc[:-1]:
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            return []
        current = fields[part].annotation
    return sorted(getattr(current, "model_fields", {}))


def format_validation_error(exc: ValidationError, source: str, model: type[BaseModel] = TrainConfig) -> str:
    """The first problem of a pydantic error as ONE line: source, key, value, what is allowed."""
    errors = exc.errors(include_url=False)
    err = errors[0]
    loc = tuple(err.get("loc", ()))
    key = _fmt_loc(loc)
    more = f" (and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''})" if len(errors) > 1 else ""
    if err["type"] == "extra_forbidden":
        allowed = _allowed_keys(model, loc)
        return f"{source}: unknown key {key!r} (allowed: {', '.join(allowed)}){more}"
    msg = str(err.get("msg", "invalid")).replace("Value error, ", "")
    if not loc:
        return f"{source}: {msg}{more}"
    value = err.get("input")
    return f"{source}: invalid value {value!r} for {key!r}: {msg}{more}"


def _deep_merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _deep_merge(dict(out[key]), value)
        else:
            out[key] = value
    return out


def read_toml(path: str | Path) -> dict[str, Any]:
    """The TOML file as a dict, or :class:`ConfigError` naming the file and the problem."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read config: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{path}: not a text file (byte {exc.start} is not UTF-8): allowed a UTF-8 TOML config") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc


MAX_EXTENDS = 4  #: how deep a chain of ``extends`` may go


def read_config_file(path: str | Path, _depth: int = 0) -> dict[str, Any]:
    """A run-config TOML file as a dict, with ``extends = "other.toml"`` resolved: the named file (relative to
    this one's folder) is read first and this file's tables are merged over it, so a recipe that differs from
    another in a few settings says only those (e.g. ``reproductions/recipes/tighten_transfer.toml``)."""
    path = Path(path)
    data = read_toml(path)
    parent = data.pop("extends", None)
    if parent is None:
        return data
    if not isinstance(parent, str) or not parent.endswith(".toml"):
        raise ConfigError(f"{path}: extends {parent!r}: allowed the name of another .toml config")
    if _depth >= MAX_EXTENDS:
        raise ConfigError(f"{path}: extends {parent!r}: allowed at most {MAX_EXTENDS} levels of extends")
    return _deep_merge(read_config_file(path.parent / parent, _depth + 1), data)


def make_config(
    file: str | Path | None = None,
    overrides: Mapping[str, Any] | None = None,
    *,
    base: Mapping[str, Any] | None = None,
) -> TrainConfig:
    """Build a :class:`TrainConfig` from ``base`` <- TOML ``file`` <- command-line ``overrides``.

    Any problem raises :class:`ConfigError` with one line naming where it came from (the file, or
    "command line"), the key, the value and what is allowed.
    """
    data: dict[str, Any] = dict(base or {})
    source = "config"
    if file is not None:
        data = _deep_merge(data, read_config_file(file))
        source = str(file)
        try:
            TrainConfig.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(format_validation_error(exc, source)) from None
    if overrides:
        given = {k: v for k, v in overrides.items() if v is not None}
        if "steps" in given or "episodes" in given:  # a budget given here replaces the file's budget
            data.pop("steps", None)
            data.pop("episodes", None)
        data = _deep_merge(data, given)
        source = f"{file} + command line" if file is not None else "command line"
    try:
        return TrainConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(exc, source)) from None


def load_train_config(path: str | Path) -> TrainConfig:
    """A :class:`TrainConfig` from a TOML file (see :func:`make_config`)."""
    return make_config(path)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value) if not (isinstance(value, float) and math.isinf(value)) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in value.items() if v is not None) + "}"
    raise TypeError(f"cannot write {value!r} to TOML")


def config_to_toml(config: TrainConfig) -> str:
    """The config as TOML that :func:`load_train_config` reads back to an equal config (None omitted)."""
    data = config.model_dump(mode="json")
    lines = ["# plmr train config (all values, defaults filled in)"]
    tables = {}
    for key, value in data.items():
        if value is None:
            continue
        if isinstance(value, dict) and key in ("ddpg", "dqn", "imitation", "sub_policies", "env_kwargs"):
            tables[key] = value
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for name, table in tables.items():
        lines.append("")
        lines.append(f"[{name}]")
        for key, value in table.items():
            if value is not None:
                lines.append(f"{json.dumps(key) if not key.isidentifier() else key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"
