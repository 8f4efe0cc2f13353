"""The hierarchical agent and the single-policy baseline (Sect. 2.2.1, 3.2, 4.3), and their training plan.

**Hierarchy.** Three DDPG operation policies (global obstacle avoidance, local approach, local
tightening) are trained on their own envs; then a master (Double DQN, eq. 3; plain DQN for the
Fig. 4a comparison) is trained on ``plmr/Master-v0`` over the *frozen* trained sub-policies: once
per second it picks -1/0/1 (eq. 9) and the chosen sub-policy drives the joints for 10 control steps;
its reward is eq. 12 (computed by :class:`sim2d.envs.MasterEnv`). :class:`HierarchicalAgent` is the
resulting policy: the master's ``predict`` on the full state, with the env carrying the sub-policies.

**Single-policy baseline.** One DDPG agent on ``plmr/FullTask-v0``: the global policy's network and
hyperparameters (same :class:`agents.config.DDPGConfig`), all Table 1 indicators as its state, the
staged Sect. 3.3 reward, and the *same total training budget in environment steps* as the whole
hierarchy: ``global + approach + tighten + 10 * master decisions``
(:func:`single_policy_steps`, later stages and transfer sources included; a master decision stands for one second
= 10 control steps). Not counted on either side: the imitation expert's own planning (it produces a
dataset, not env steps of the learner) — see docs/reproductions.md.

:func:`plan_policies` lists every training run an artefact needs, each with its cache key and its
folder in the cache (:mod:`reproductions.cache`), so Fig. 4, Fig. 5 and Table 2 name the same runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from reproductions import cache
from reproductions.preset import MASTER_STEP_WEIGHT, Preset
from sim2d.tasks import SUBTASKS as SUB_POLICIES
MASTER_ALGOS = ("ddqn", "dqn")


# --------------------------------------------------------------------------------------------------
# Imitation availability (agents.imitation is written separately)
# --------------------------------------------------------------------------------------------------
def imitation_status() -> tuple[bool, str]:
    """(available, reason): whether ``agents.imitation.init_actor_from_expert`` can be imported."""
    try:
        from agents import imitation  # type: ignore[attr-defined]
    except Exception as exc:  # noqa: BLE001 - any import failure means "unavailable"
        return False, f"agents.imitation cannot be imported ({type(exc).__name__}: {exc})"
    if not callable(getattr(imitation, "init_actor_from_expert", None)):
        return False, "agents.imitation has no init_actor_from_expert"
    return True, "agents.imitation.init_actor_from_expert"


# --------------------------------------------------------------------------------------------------
# Training configs
# --------------------------------------------------------------------------------------------------
#: the runs that ``train.operation_init = "scripted"`` initialises from the scripted controller
SCRIPTED_INIT_POLICIES = ("approach", "tighten", "single")


def train_config(preset: Preset, policy: str, damper: str, difficulty: str, seed: int, steps: int, *,
                 algo: str | None = None, init: str = "none", sub_policies: dict[str, str] | None = None,
                 recipe: str | None = None, init_from: str | None = None) -> dict[str, Any]:
    """A full :class:`agents.run_config.TrainConfig` (as JSON data) for one run of ``preset``.

    ``recipe`` replaces the preset's recipe of ``policy`` (a later stage, :class:`reproductions.preset.Stage`),
    ``init_from`` the recipe's own checkpoint path (a stage starts from the plan's run before it)."""
    from agents.run_config import TrainConfig

    t = preset.train
    run = {"policy": policy, "damper": damper, "difficulty": difficulty, "seed": seed, "steps": int(steps),
           "workers": t.apce_workers, "checkpoint_every": t.checkpoint_every, "interface": t.interface,
           "sub_policies": dict(sub_policies or {})}
    recipe = recipe or t.recipes.get(policy)
    if recipe is not None:  # the recipe's settings, with the preset's setting, seed, budget and interface
        from reproductions.recipes import load_recipe

        data = {k: v for k, v in load_recipe(recipe).items() if k not in ("episodes", "seed", "init_from")}
        data.update(run)
        if init_from is not None:
            data["init_from"] = init_from
        if policy == "global":  # the hierarchy's arm or Fig. 4b's plain / imitation arm
            data["init"] = init
            if t.imitation:  # the preset's lighter or heavier expert over the recipe's
                data["imitation"] = {**data.get("imitation", {}), **t.imitation}
        env = dict(data.get("env_kwargs") or {})
        if env.get("start") == "rollout":  # the recipe's lead is a shipped policy, not this plan's: its region (A27)
            from sim2d.subpolicy import LEADS

            env.pop("lead_policy", None)
            env["start"] = LEADS[policy][2]
            data["env_kwargs"] = env
        if policy == "master" and algo:
            data["algo"] = algo
        if int(data.get("ensemble", 1)) > 1:  # run s's members s, s + seeds, s + 2 seeds, ...: disjoint across runs
            data["ensemble_seed_stride"] = preset.seeds
        return TrainConfig.model_validate(data).model_dump(mode="json")
    data: dict[str, Any] = {**run, "eval_every": t.eval_every, "eval_episodes": t.eval_episodes,
                            "save_buffer": t.save_buffer, "init": init}
    if policy == "master":
        data["algo"] = algo or "ddqn"
        data["dqn"] = dict(t.dqn)
    else:
        data["ddpg"] = dict(t.ddpg)  # the single policy uses the global policy's network and settings
    if policy in ("global", "single"):
        data["ddpg"].update(t.global_policy.get("ddpg", {}))
        if policy == "global":
            data.update({k: v for k, v in t.global_policy.items() if k != "ddpg"})
    if init == "imitation":
        data["imitation"] = dict(t.imitation)
    if t.operation_init == "scripted" and policy in SCRIPTED_INIT_POLICIES:  # A19, same help for both architectures
        op = t.operation_policy
        data["init"] = "scripted"
        data["ddpg"].update(op.get("ddpg", {}))
        data["imitation"] = dict(op.get("imitation", {}))
        if "demo_episodes" in op:
            data["demo_episodes"] = op["demo_episodes"]
    return TrainConfig.model_validate(data).model_dump(mode="json")


def ensemble_size(preset: Preset, policy: str) -> int:
    """How many members the preset's recipe of ``policy`` trains (``ensemble``, A35; 1 without a recipe)."""
    recipe = preset.train.recipes.get(policy)
    if recipe is None:
        return 1
    from reproductions.recipes import load_recipe

    return int(load_recipe(recipe).get("ensemble", 1))


def sub_policy_steps(preset: Preset, policy: str, damper: str, difficulty: str) -> int:
    """Env steps behind a setting's sub-policy: its first run (each member of an ensemble, and a transfer's
    source run), then its stages."""
    t = preset.train
    steps = preset.budgets.by_policy()[policy] * ensemble_size(preset, policy)
    transfer = t.transfer.get(policy)
    if transfer is not None and transfer.applies(damper, difficulty):
        steps += transfer.steps
    return steps + sum(stage.steps for stage in t.stages.get(policy, ()) if stage.applies(damper, difficulty))


def single_policy_steps(preset: Preset, damper: str = "FD-5", difficulty: str = "low") -> int:
    """The single-policy budget of a trained setting: the hierarchy's total in env steps, its sub-policies'
    stages and transfer sources included and each master decision counted as 10 env steps."""
    subs = sum(sub_policy_steps(preset, name, damper, difficulty) for name in SUB_POLICIES)
    return subs + MASTER_STEP_WEIGHT * preset.budgets.master


@dataclass
class PolicyRun:
    """One training run of the plan: what to train, its cache key and folder."""

    run_id: str  #: e.g. "global/FD-5/low/s0" (role/damper/train-difficulty/seed)
    role: str  #: global, global-plain, global-imitation, approach, tighten, master-ddqn, master-dqn, single
    policy: str
    damper: str
    difficulty: str  #: the difficulty it is trained on
    seed: int
    config: dict[str, Any]
    key: str
    folder: Path
    deps: tuple[str, ...] = ()

    @property
    def agent_path(self) -> Path:
        return self.folder / "agent.pt"

    @property
    def unit_count(self) -> int:
        return int(self.config["steps"]) * int(self.config.get("ensemble", 1))


@dataclass
class Plan:
    """Every training run the requested artefacts need, with the facts they are built on."""

    runs: dict[str, PolicyRun] = field(default_factory=dict)
    imitation_available: bool = False
    imitation_reason: str = ""
    hierarchy_global_init: str = "none"
    notes: list[str] = field(default_factory=list)

    def add(self, run: PolicyRun) -> PolicyRun:
        return self.runs.setdefault(run.run_id, run)


def train_difficulty(preset: Preset, difficulty: str) -> str:
    """The difficulty a setting's policies are trained on (``train.train_difficulty``)."""
    return "high" if preset.train.train_difficulty == "high" else difficulty


def run_id(role: str, damper: str, difficulty: str, seed: int) -> str:
    return f"{role}/{damper}/{difficulty}/s{seed}"


def plan_policies(preset: Preset, cache_dir: Path, settings: list[tuple[str, str]], *, fig4: bool) -> Plan:
    """The training runs for the evaluation ``settings`` (damper, difficulty) and, if ``fig4``, Fig. 4's arms.

    Per trained setting and seed: global (imitation-initialised if the preset asks and
    ``agents.imitation`` is available, else plain DDPG), approach, tighten, the DDQN master over
    those three, and the single-policy baseline. Fig. 4 adds, on its setting: the DQN master over
    the same sub-policies, and whichever global arm (plain / imitation) the hierarchy does not use.
    """
    available, reason = imitation_status()
    plan = Plan(imitation_available=available, imitation_reason=reason)
    want_imitation = preset.train.global_init == "imitation"
    plan.hierarchy_global_init = "imitation" if (want_imitation and available) else "none"
    if want_imitation and not available:
        plan.notes.append(f"global policy of the hierarchy trained as plain DDPG: imitation unavailable ({reason})")
    b = preset.budgets
    trained = sorted({(d, train_difficulty(preset, diff)) for d, diff in settings})
    if fig4:
        trained = sorted(set(trained) | {(preset.fig4.damper, train_difficulty(preset, preset.fig4.difficulty))})
    for damper, diff in trained:
        for seed in preset.seed_range:
            _plan_setting(plan, preset, cache_dir, damper, diff, seed)
    if fig4:
        damper, diff = preset.fig4.damper, train_difficulty(preset, preset.fig4.difficulty)
        for seed in preset.seed_range:
            subs = {name: plan.runs[run_id(name, damper, diff, seed)] for name in SUB_POLICIES}
            _add_master(plan, preset, cache_dir, "dqn", damper, diff, seed, subs)
            for init in ("none", "imitation"):
                if init == "imitation" and not (available and preset.fig4.imitation_arm):
                    continue
                role = "global-imitation" if init == "imitation" else "global-plain"
                # Fig. 4b's curves are one run's, as the paper's: an ensemble recipe's arm trains one member
                cfg = {**train_config(preset, "global", damper, diff, seed, b.global_, init=init), "ensemble": 1}
                plan.add(_run(role, "global", damper, diff, seed, cfg, cache_dir))
    return plan


def _run(role: str, policy: str, damper: str, diff: str, seed: int, cfg: dict[str, Any], cache_dir: Path,
         subs: dict[str, PolicyRun] | None = None, start: PolicyRun | None = None) -> PolicyRun:
    """A plan's run; ``subs`` are a master's sub-policies, ``start`` the run whose actor it starts from."""
    sub_keys = {name: r.key for name, r in (subs or {}).items()}
    if start is not None:  # keyed by the start's key, not its folder's path
        sub_keys["init_from"] = start.key
    key = cache.train_key(cfg, sub_keys)
    deps = tuple(r.run_id for r in (subs or {}).values()) + ((start.run_id,) if start is not None else ())
    return PolicyRun(run_id(role, damper, diff, seed), role, policy, damper, diff, seed, cfg, key,
                     cache.train_dir(cache_dir, policy, key), deps)


def _plan_sub_policy(plan: Plan, preset: Preset, cache_dir: Path, name: str, damper: str, diff: str,
                     seed: int) -> PolicyRun:
    """A setting's sub-policy: its first run (from scratch, or a transfer of the source setting's first run),
    then the preset's later stages, each from the one before. The last has role ``name``, an earlier one
    ``name:recipe``."""
    t = preset.train
    init = plan.hierarchy_global_init if name == "global" else "none"
    first_steps = preset.budgets.by_policy()[name]
    chain: list[tuple[str | None, int]] = [(None, first_steps)]
    transfer = t.transfer.get(name)
    start = None
    if transfer is not None and transfer.applies(damper, diff):
        src_damper, src_diff = transfer.setting
        cfg = train_config(preset, name, src_damper, src_diff, seed, first_steps)
        start = plan.add(_run(f"{name}:{t.recipes[name]}", name, src_damper, src_diff, seed, cfg, cache_dir))
        chain = [(transfer.recipe, transfer.steps)]
    chain += [(stage.recipe, stage.steps) for stage in t.stages.get(name, ()) if stage.applies(damper, diff)]
    for i, (recipe, steps) in enumerate(chain):
        last = i == len(chain) - 1
        cfg = train_config(preset, name, damper, diff, seed, steps, init=init, recipe=recipe,
                           init_from=None if start is None else str(start.agent_path))
        role = name if last else f"{name}:{recipe or t.recipes[name]}"
        start = plan.add(_run(role, name, damper, diff, seed, cfg, cache_dir, start=start))
    assert start is not None
    return start


def _plan_setting(plan: Plan, preset: Preset, cache_dir: Path, damper: str, diff: str, seed: int) -> None:
    subs = {name: _plan_sub_policy(plan, preset, cache_dir, name, damper, diff, seed) for name in SUB_POLICIES}
    _add_master(plan, preset, cache_dir, "ddqn", damper, diff, seed, subs)
    cfg = train_config(preset, "single", damper, diff, seed, single_policy_steps(preset, damper, diff))
    plan.add(_run("single", "single", damper, diff, seed, cfg, cache_dir))


def _add_master(plan: Plan, preset: Preset, cache_dir: Path, algo: str, damper: str, diff: str, seed: int,
                subs: dict[str, PolicyRun]) -> PolicyRun:
    paths = {name: str(r.agent_path) for name, r in subs.items()}
    cfg = train_config(preset, "master", damper, diff, seed, preset.budgets.master, algo=algo, sub_policies=paths)
    return plan.add(_run(f"master-{algo}", "master", damper, diff, seed, cfg, cache_dir, subs))


def budget_table(preset: Preset) -> dict[str, Any]:
    """Env-step budget of each run kind (master also in decisions) — written into manifests. With stages or a
    transfer the totals differ by setting: then per setting (DAMPER/DIFFICULTY) as well."""
    b = preset.budgets
    total = single_policy_steps(preset)  # the single policy's budget is the hierarchy's total
    table: dict[str, Any] = {
        "global": b.global_, "approach": b.approach, "tighten": b.tighten,
        "master_decisions": b.master, "master_env_steps_counted": MASTER_STEP_WEIGHT * b.master,
        "hierarchy_total_env_steps": total, "single_policy_env_steps": total}
    t = preset.train
    if t.stages or t.transfer:
        table["stages"] = {k: [s.model_dump() for s in v] for k, v in t.stages.items()}
        table["transfer"] = {k: v.model_dump() for k, v in t.transfer.items()}
        table["single_policy_env_steps_by_setting"] = {
            f"{d}/{x}": single_policy_steps(preset, d, x) for d in ("FD-5", "FDZ-5F") for x in ("low", "high")}
    return table


# --------------------------------------------------------------------------------------------------
# The hierarchical agent
# --------------------------------------------------------------------------------------------------
class HierarchicalAgent:
    """Master policy over frozen sub-policies; ``predict(full_state) -> -1/0/1`` (eq. 9).

    The sub-policies act inside :class:`sim2d.envs.MasterEnv` (built by :meth:`make_env`), which
    runs the chosen one for 10 control steps per decision.
    """

    def __init__(self, master: Any, sub_policies: dict[str, Any]) -> None:
        missing = [n for n in SUB_POLICIES if n not in sub_policies]
        if missing:
            raise ValueError(f"hierarchical agent needs sub-policies {missing}")
        self.master = master
        self.sub_policies = dict(sub_policies)

    @classmethod
    def load(cls, master_path: str | Path, sub_paths: dict[str, str | Path]) -> HierarchicalAgent:
        from agents.checkpoint import load_policy

        master = load_policy(master_path, expect_policy="master")
        subs = {name: load_policy(p, expect_policy=name) for name, p in sub_paths.items()}
        return cls(master, subs)

    def predict(self, obs: np.ndarray, deterministic: bool = True) -> int:
        from agents.base import predict_action

        return int(np.asarray(predict_action(self.master, obs, deterministic)).item())

    def make_env(self, damper: str, difficulty: str, **kwargs: Any):
        """The master env the master was trained in (its checkpoint's env keyword arguments, e.g. the interface's
        ``tightening``), with ``kwargs`` on top."""
        import sim2d

        kwargs = {**(getattr(self.master, "trained_env_kwargs", None) or {}), **kwargs}
        return sim2d.make_env("master", damper=damper, difficulty=difficulty, sub_policies=self.sub_policies, **kwargs)


def max_steps_for(kind: str, max_time_s: float) -> int | None:
    """Env-step cap of an evaluation episode of ``kind`` for a cap in simulated seconds (None: the env's)."""
    if max_time_s >= 100.0:
        return None
    return max(1, math.ceil(max_time_s)) if kind in ("hierarchical", "oracle", "scripted") else max(1, round(10 * max_time_s))
