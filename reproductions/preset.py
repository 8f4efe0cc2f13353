"""Reproduction presets: budgets, seeds and worker counts as data (``presets/<name>.toml``).

A preset is validated by :class:`Preset` (pydantic, ``extra="forbid"`` everywhere, so a misspelt key
is refused naming the key). The three shipped presets:

* ``smoke``  — proves the pipeline and the artefact formats in well under 5 minutes (CI);
* ``quick``  — a meaningful result on a 2-core laptop in at most 30 minutes;
* ``paper``  — the paper's settings as far as they are known (Sect. 4), at least 5 seeds, trained with the
  recipes of the shipped policies (``train.recipes``, ``train.stages``, ``train.transfer``).

Budgets are environment steps (10 Hz control steps) per training run; the master's budget is in
decisions (one per second), and each decision counts as :data:`MASTER_STEP_WEIGHT` env steps when
the hierarchy's total is matched by the single-policy baseline (see :mod:`reproductions.hierarchy`).
"""
from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

PRESET_NAMES = ("smoke", "quick", "paper", "assisted", "paper-interface")
MASTER_STEP_WEIGHT = 10  #: env steps one master decision stands for (1 s at 10 Hz, Sect. 4)


class PresetError(ValueError):
    """A bad preset file or value: one line naming the file, the key and what is allowed."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True, frozen=True)


class Budgets(_Strict):
    """Training budget of each policy of the hierarchy (the single policy gets their sum)."""

    global_: int = Field(alias="global", ge=1, description="Global obstacle avoidance DDPG: env steps.")
    approach: int = Field(ge=1, description="Local approach DDPG: env steps.")
    tighten: int = Field(ge=1, description="Local tightening DDPG: env steps.")
    master: int = Field(ge=1, description="Master DDQN/DQN: decisions (each = 10 env steps in the budget match).")

    def by_policy(self) -> dict[str, int]:
        """The first run of each policy (later stages and transfers: :class:`TrainSettings`)."""
        return {"global": self.global_, "approach": self.approach, "tighten": self.tighten, "master": self.master}


def _known_keys(value: dict[str, Any], allowed: set[str], where: str) -> None:
    """Refuse keys of a free-form settings table that nothing reads."""
    if set(value) - allowed:
        raise ValueError(f"unknown key(s) {sorted(set(value) - allowed)} in {where}: allowed {sorted(allowed)}")


def _int_at_least(value: dict[str, Any], key: str, minimum: int, where: str) -> None:
    """Refuse ``value[key]`` (when given) unless it is an integer >= ``minimum``."""
    if key in value and (not isinstance(value[key], int) or value[key] < minimum):
        raise ValueError(f"{where}.{key} must be an integer >= {minimum}, got {value[key]!r}")


RECIPE_POLICIES = ("global", "approach", "tighten", "single", "master")
STAGED_POLICIES = ("approach", "tighten")  #: the policies a later stage may continue (``init_from``: DDPG, no expert)


def _check_recipe_name(name: str, where: str) -> str:
    from reproductions.recipes import recipe_names

    if name not in recipe_names():
        raise ValueError(f"{where} {name!r}: allowed recipes {', '.join(recipe_names())}")
    return name


class Stage(_Strict):
    """A later training stage of a sub-policy: ``recipe``'s settings for ``steps`` more env steps, starting
    from the actor of the stage before (``init_from``; e.g. the tightening's reseat stage, A34)."""

    recipe: str = Field(description="Recipe of reproductions/recipes/ of this stage.")
    steps: int = Field(ge=1, description="Env steps of this stage.")
    settings: list[str] = Field(default_factory=list,
                                description="Only these settings (DAMPER/DIFFICULTY) get it; empty: every setting.")

    @field_validator("recipe")
    @classmethod
    def _known(cls, value: str) -> str:
        return _check_recipe_name(value, "stage recipe")

    @field_validator("settings")
    @classmethod
    def _settings(cls, value: list[str]) -> list[str]:
        for item in value:
            _check_setting(item, "stage setting")
        return value

    def applies(self, damper: str, difficulty: str) -> bool:
        """Whether the setting (``damper``, ``difficulty``) gets this stage."""
        return not self.settings or f"{damper}/{difficulty}" in self.settings


class Transfer(Stage):
    """A sub-policy of every setting but ``source`` (or of ``settings`` only) starts from ``source``'s first stage
    of the same seed (A31: FDZ-5F's tightening from FD-5 low's; A37: FD-5 high's approach) and trains ``steps`` env
    steps with ``recipe``."""

    source: str = Field(description="The setting transferred from, as DAMPER/DIFFICULTY (e.g. FD-5/low).")

    @field_validator("source")
    @classmethod
    def _setting(cls, value: str) -> str:
        return _check_setting(value, "transfer source")

    @property
    def setting(self) -> tuple[str, str]:
        return _setting_of(self.source)

    def applies(self, damper: str, difficulty: str) -> bool:
        """Whether the setting (``damper``, ``difficulty``) is a transfer's target (never its source)."""
        return (damper, difficulty) != self.setting and super().applies(damper, difficulty)


def _check_setting(value: str, where: str) -> str:
    damper, difficulty = _setting_of(value)
    if damper not in ("FD-5", "FDZ-5F") or difficulty not in ("low", "high"):
        raise ValueError(f"{where} {value!r}: allowed FD-5/low, FD-5/high, FDZ-5F/low, FDZ-5F/high")
    return value


def _setting_of(source: str) -> tuple[str, str]:
    """(damper, difficulty) of a DAMPER/DIFFICULTY string."""
    damper, _, difficulty = source.partition("/")
    return damper, difficulty


class TrainSettings(_Strict):
    """How every training run is configured (passed to :class:`agents.run_config.TrainConfig`)."""

    interface: Literal["bolt", "paper"] = Field(
        "bolt", description="Operation-policy interface of every run (sim2d.interface): 'bolt' (learnable, A22, A26) "
                            "or 'paper' (the paper's letter: world-frame errors, joint torques, tightening by feed).")
    recipes: dict[str, str] = Field(
        default_factory=dict,
        description="Per policy, a recipe of reproductions/recipes/<name>.toml (a run config) that its runs start "
                    "from; the preset then sets damper, difficulty, seed, budget, interface and APCE workers.")

    stages: dict[str, list[Stage]] = Field(
        default_factory=dict,
        description="Per policy (approach, tighten), later stages after its first run, each from the one before; "
                    "the hierarchy uses the last. Needs the policy in recipes.")
    transfer: dict[str, Transfer] = Field(
        default_factory=dict,
        description="Per policy (approach, tighten), its first run in every setting but the source is a transfer "
                    "from the source's first run of the same seed. Needs the policy in recipes.")

    apce_workers: int = Field(1, ge=1, le=64, description="APCE workers inside one training run (paper: 16).")
    seed_batch: bool = Field(True, description="Train the seeds of a policy that differ only in their seed in one "
                                               "process (agents.seed_batch_run; the same numbers, ~1.4x faster).")
    global_init: Literal["imitation", "none"] = Field(
        "imitation", description="Global policy of the hierarchy: imitation-initialised (paper) or plain DDPG; "
                                 "falls back to 'none' (recorded) when agents.imitation is unavailable.")
    train_difficulty: Literal["each", "high"] = Field(
        "each", description="'each': policies of a Table 2 setting are trained on its own difficulty; "
                            "'high': once per damper on the high difficulty, evaluated on both.")
    eval_every: int = Field(0, ge=0, description="Trainer's own periodic evaluation (0: only at the end).")
    eval_episodes: int = Field(0, ge=0, description="Episodes of the trainer's own evaluation (0: none).")
    checkpoint_every: int = Field(0, ge=0, description="resume.pt every this many env steps (0: only at the end).")
    save_buffer: bool = Field(False, description="Keep the replay buffer in resume.pt (exact resume, big files).")
    ddpg: dict[str, Any] = Field(default_factory=dict, description="Overrides of agents.config.DDPGConfig.")
    dqn: dict[str, Any] = Field(default_factory=dict, description="Overrides of agents.config.DQNConfig.")
    imitation: dict[str, Any] = Field(
        default_factory=dict, description="Overrides of agents.imitation.ImitationConfig (imitation-initialised runs; "
                                          "with a global recipe, over the recipe's own [imitation] table).")
    global_policy: dict[str, Any] = Field(
        default_factory=dict,
        description="Extra settings of every global-policy run (hierarchy and Fig. 4b arms): eval_every, eval_episodes "
                    "(Fig. 4b's evaluation curves) and ddpg = {...} (also given to the single policy, which uses the "
                    "global policy's network and settings).")

    operation_init: Literal["none", "scripted"] = Field(
        "none", description="Local approach, local tightening AND the single-policy baseline: plain DDPG (paper) or "
                            "DDPG fine-tuning of a clone of the scripted controller (init = 'scripted', departure A19); "
                            "both architectures get the same expert help, so Table 2 stays a like-for-like comparison.")
    operation_policy: dict[str, Any] = Field(
        default_factory=dict,
        description="Settings of the operation_init = 'scripted' runs: demo_episodes, imitation = {...} "
                    "(cloning and DAgger) and ddpg = {...} (applied after global_policy's for the single policy).")

    @model_validator(mode="after")
    def _scripted_needs_paper_interface(self) -> TrainSettings:
        if self.operation_init == "scripted" and self.interface != "paper":
            raise ValueError("train.operation_init 'scripted' clones the scripted controller's joint torques: "
                             "it needs train.interface = 'paper'")
        return self

    @field_validator("recipes")
    @classmethod
    def _check_recipes(cls, value: dict[str, str]) -> dict[str, str]:
        _known_keys(value, set(RECIPE_POLICIES), "train.recipes")
        for policy, name in value.items():
            _check_recipe_name(name, f"train.recipes.{policy}")
        return value

    @model_validator(mode="after")
    def _stages_need_recipes(self) -> TrainSettings:
        for where, table in (("train.stages", self.stages), ("train.transfer", self.transfer)):
            _known_keys(table, set(STAGED_POLICIES), where)
            for policy in table:
                if policy not in self.recipes:
                    raise ValueError(f"{where}.{policy} continues a recipe run: name {policy}'s recipe in "
                                     "train.recipes")
        return self

    @field_validator("operation_policy")
    @classmethod
    def _check_operation_policy(cls, value: dict[str, Any]) -> dict[str, Any]:
        from agents.config import DDPGConfig
        from agents.imitation import ImitationConfig

        _known_keys(value, {"demo_episodes", "imitation", "ddpg"}, "train.operation_policy")
        _int_at_least(value, "demo_episodes", 1, "train.operation_policy")
        DDPGConfig(**value.get("ddpg", {}))
        ImitationConfig(**value.get("imitation", {}))
        return value

    @field_validator("ddpg")
    @classmethod
    def _check_ddpg(cls, value: dict[str, Any]) -> dict[str, Any]:
        from agents.config import DDPGConfig

        DDPGConfig(**value)
        return value

    @field_validator("dqn")
    @classmethod
    def _check_dqn(cls, value: dict[str, Any]) -> dict[str, Any]:
        from agents.config import DQNConfig

        if "double" in value:
            raise ValueError("set the master algorithm by name (ddqn/dqn), not dqn.double")
        DQNConfig(**value)
        return value

    @field_validator("global_policy")
    @classmethod
    def _check_global_policy(cls, value: dict[str, Any]) -> dict[str, Any]:
        from agents.config import DDPGConfig

        _known_keys(value, {"eval_every", "eval_episodes", "ddpg"}, "train.global_policy")
        for key in ("eval_every", "eval_episodes"):
            _int_at_least(value, key, 0, "train.global_policy")
        DDPGConfig(**value.get("ddpg", {}))
        return value

    @field_validator("imitation")
    @classmethod
    def _check_imitation(cls, value: dict[str, Any]) -> dict[str, Any]:
        from agents.imitation import ImitationConfig

        ImitationConfig(**value)
        return value


Damper = Literal["FD-5", "FDZ-5F"]
DifficultyName = Literal["low", "high"]


class Fig4Settings(_Strict):
    damper: Damper = Field("FD-5", description="Setting whose training curves Fig. 4 shows.")
    difficulty: DifficultyName = Field("low", description="Difficulty of the Fig. 4 setting.")
    smooth: int = Field(20, ge=1, description="Moving-average window (episodes) of the plotted curves.")
    imitation_arm: bool = Field(True, description="Train Fig. 4b's imitation arm (needs agents.imitation; its expert "
                                                  "takes minutes per damper).")


class Fig5Settings(_Strict):
    damper: Damper = Field("FD-5", description="Setting of the Fig. 5 target task (its trained policies are used).")
    difficulty: DifficultyName = Field("low", description="Difficulty of the Fig. 5 setting.")
    training_seed: int = Field(0, ge=0, description="Which training seed's hierarchy drives Fig. 5.")
    episode_seed: int = Field(5_000_000, ge=0, description="reset(seed=...) of the target task (same under every wind).")
    beaufort: list[int] = Field([0, 2, 3], min_length=3, description="Wind loads (Beaufort levels 0-3), at least three.")
    wind_angle_deg: float = Field(0.0, ge=-180.0, le=180.0, description="Mean wind direction (deg from +x).")
    scripted_reference: bool = Field(True, description="Also trace the scripted reference under the same winds.")
    tasks: int = Field(20, ge=0, le=10_000, description="Many-task panel: random tasks per wind load run by the learned "
                                                        "hierarchy (order of sub-policies, switch times; 0: none).")

    @field_validator("beaufort")
    @classmethod
    def _levels(cls, value: list[int]) -> list[int]:
        bad = [v for v in value if v not in (0, 1, 2, 3)]
        if bad:
            raise ValueError(f"Beaufort levels {bad}: allowed 0, 1, 2, 3")
        if len(set(value)) != len(value):
            raise ValueError("Beaufort levels must be distinct")
        return value


class Table2Settings(_Strict):
    dampers: list[Damper] = Field(["FD-5", "FDZ-5F"], min_length=1)
    difficulties: list[DifficultyName] = Field(["low", "high"], min_length=1)
    episodes: int = Field(100, ge=1, description="Evaluation episodes per training seed (same seeds for every row).")
    eval_seed: int = Field(2_000_000, ge=0, description="Evaluation episode i is reset with eval_seed + i.")
    max_time_s: float = Field(100.0, gt=0.0, le=100.0, description="Evaluation episode cap in simulated seconds (paper: 100).")
    scripted_episodes: int = Field(0, ge=0, description="Episodes of the scripted reference row per setting (0: no row).")
    bootstrap: int = Field(2000, ge=100, description="Bootstrap resamples for the 95% CIs.")


class Preset(_Strict):
    """One reproduction preset (see the module docstring)."""

    name: str
    description: str
    seeds: int = Field(ge=1, le=100, description="How many training seeds: first_seed .. first_seed + seeds - 1.")
    first_seed: int = Field(0, ge=0, le=1_000_000, description="The first training seed (0 in every shipped preset; "
                                                                "another start trains seeds nobody selected on).")
    workers: int = Field(1, ge=1, le=64, description="Training/evaluation jobs run in parallel (processes).")
    budgets: Budgets
    train: TrainSettings = Field(default_factory=TrainSettings)
    fig4: Fig4Settings = Field(default_factory=Fig4Settings)
    fig5: Fig5Settings = Field(default_factory=Fig5Settings)
    table2: Table2Settings = Field(default_factory=Table2Settings)
    notes: str = Field("", description="What this preset departs from in the paper, and why.")

    @model_validator(mode="after")
    def _fig5_seed(self) -> Preset:
        if self.fig5.training_seed not in self.seed_range:
            raise ValueError(f"fig5.training_seed {self.fig5.training_seed} must be one of the training seeds "
                             f"{self.first_seed}..{self.seed_range[-1]}")
        return self

    @property
    def seed_range(self) -> range:
        """The training seeds of every policy of the preset."""
        return range(self.first_seed, self.first_seed + self.seeds)

    def with_overrides(self, seeds: int | None = None, workers: int | None = None, first_seed: int | None = None,
                       dampers: list[str] | None = None, difficulties: list[str] | None = None) -> Preset:
        """A copy with the command line's ``--seeds`` / ``--first-seed`` / ``--workers`` / ``--damper`` /
        ``--difficulty`` applied (the last two: which Table 2 settings are trained and evaluated)."""
        data = self.model_dump(by_alias=True)
        if seeds is not None:
            data["seeds"] = seeds
        if first_seed is not None:
            data["first_seed"] = first_seed
        if seeds is not None or first_seed is not None:  # Fig. 5 keeps its seed's place among the training seeds
            offset = min(data["fig5"]["training_seed"] - self.first_seed, data["seeds"] - 1)
            data["fig5"]["training_seed"] = data["first_seed"] + max(offset, 0)
        if workers is not None:
            data["workers"] = workers
        if dampers:
            data["table2"]["dampers"] = list(dict.fromkeys(dampers))
        if difficulties:
            data["table2"]["difficulties"] = list(dict.fromkeys(difficulties))
        return Preset.model_validate(data)


def _one_line(exc: ValidationError, source: str) -> str:
    err = exc.errors(include_url=False)[0]
    key = ".".join(str(p) for p in err.get("loc", ())) or "(preset)"
    if err["type"] == "extra_forbid" or err["type"] == "extra_forbidden":
        return f"{source}: unknown key {key!r}"
    msg = str(err.get("msg", "invalid")).replace("Value error, ", "")
    return f"{source}: invalid value {err.get('input')!r} for {key!r}: {msg}"


def parse_preset(data: dict[str, Any], source: str = "preset") -> Preset:
    try:
        return Preset.model_validate(data)
    except ValidationError as exc:
        raise PresetError(_one_line(exc, source)) from None


def load_preset(name_or_path: str | Path) -> Preset:
    """A shipped preset by name (``smoke``, ``quick``, ``paper``) or a preset TOML file by path."""
    if str(name_or_path) in PRESET_NAMES:
        ref = resources.files("reproductions").joinpath("presets", f"{name_or_path}.toml")
        text, source = ref.read_text(encoding="utf-8"), f"presets/{name_or_path}.toml"
    else:
        path = Path(name_or_path)
        try:
            text, source = path.read_text(encoding="utf-8"), str(path)
        except OSError as exc:
            raise PresetError(f"{path}: cannot read preset: {exc.strerror or exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{source}: not valid TOML: {exc}") from None
    return parse_preset(data, source)
