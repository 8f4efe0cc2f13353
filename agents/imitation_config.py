"""Settings of the imitation chain (Sect. 2.2.3): the planner expert, the random forest, behaviour cloning.

Plain pydantic models, apart from the code that uses them, so that validating a run config
(:mod:`agents.run_config`) imports neither torch nor the RRT planner. Re-exported where they are used:
``agents.expert.planner.PlannerConfig``, ``agents.expert.forest.ForestConfig``,
``agents.imitation.ImitationConfig``.
"""
from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_serializer


def drop_defaults(data: dict[str, Any], model: BaseModel, names: tuple[str, ...]) -> dict[str, Any]:
    """``data`` (a dump of ``model``) without the fields ``names`` that hold their default values: settings added
    after a model's configs were first hashed stay out of the hash until they are used."""
    fields = type(model).model_fields
    return {k: v for k, v in data.items() if not (k in names and getattr(model, k) == fields[k].default)}


class PlannerConfig(BaseModel):
    """Settings of the RRT-forest planner expert (lengths in m of arm motion, angles in rad)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    node_margin: float = Field(0.02, ge=0.0, le=0.1, description="Clearance of goal configurations (m).")
    edge_margin: float = Field(0.015, ge=0.0, le=0.1, description="Clearance along planned segments (m).")
    resolution: float = Field(0.01, gt=0.0, le=0.05, description="Max arm-point motion between checked samples of a segment (m); <= edge_margin makes segments provably free.")
    recheck_margin: float = Field(0.006, ge=0.0, le=0.1, description="Clearance below which the remaining path counts as blocked while executing (m).")
    axis_margin: float = Field(0.008, ge=0.0, le=0.1, description="Clearance of the tool 5 cm before the bolt head on the approach line of a goal (m).")
    head_margin: float = Field(0.004, ge=0.0, le=0.1, description="Clearance of the tool at the bolt head on the approach line of a goal (m).")
    extend: float = Field(1.0, gt=0.0, le=2.0, description="RRT extension length, in lever-arm-weighted joint distance (m of arm motion).")
    max_iters: int = Field(400, gt=0, le=100_000, description="RRT-Connect iterations per planning call.")
    goal_bias: float = Field(0.15, ge=0.0, le=1.0, description="Probability of sampling a goal root (or, for the goal forest, the start) instead of a random configuration.")
    informed: float = Field(0.35, ge=0.0, le=1.0, description="Probability of sampling the IK solution of a random tool pose around the bundle (objective growth) instead of a uniform configuration.")
    via_share: float = Field(0.5, ge=0.0, le=1.0, description="Share of informed samples placed at the bundle's corridor points (VIA_TIPS) rather than uniformly around the bundle.")
    roots: int = Field(80, ge=0, le=10_000, description="Random collision-free configurations planted as tree roots before growing (workspace-informed).")
    lazy_checks: int = Field(200, ge=0, le=100_000, description="Segment checks of the lazy shortest-path search over start, roots and goals before the trees grow.")
    new_root: float = Field(0.3, ge=0.0, le=1.0, description="Probability that a free sample becomes the root of a new tree of the forest instead of extending the nearest tree.")
    connect_k: int = Field(3, gt=0, le=100, description="Other trees a new node tries to connect to (their nearest nodes), per iteration.")
    connect_radius: float = Field(8.0, gt=0.0, le=10.0, description="Longest straight connection tried between trees (m of arm motion, lever-arm weighted).")
    min_progress: float = Field(0.01, gt=0.0, le=1.0, description="Smallest partial extension kept (m of arm motion).")
    goal_order: str = Field("clearance_time", pattern="^(clearance|clearance_time)$", description="Order of the goal configurations: by clearance alone (the same goal from any start: easier to imitate) or by 1 cm clearance bins, then time to reach from the start.")
    base_angles: int = Field(25, gt=0, le=500, description="Base angles swept when solving the goal pose by IK.")
    max_goals: int = Field(12, gt=0, le=500, description="Goal configurations kept as roots of the goal forest (the fastest to reach).")
    direct_tries: int = Field(6, ge=0, le=500, description="Goals tried by a straight segment before growing trees.")
    shortcut_iters: int = Field(30, ge=0, le=10_000, description="Random shortcut attempts on a found path.")
    recheck_every: int = Field(3, gt=0, le=1000, description="Control steps between re-checks of the remaining path on the moving scene.")
    retry_every: int = Field(3, gt=0, le=1000, description="Control steps to wait (holding still) after a failed planning call.")
    goal_shortcut: bool = Field(False, description="While executing, drop the remaining waypoints as soon as the straight segment to the goal is free (checked every step).")
    waypoint_tol: float = Field(1e-3, gt=0.0, le=0.5, description="Max joint error (rad) at which a waypoint counts as reached.")
    pass_tol: float = Field(0.05, ge=0.0, le=1.0, description="Max joint error (rad) within which a waypoint is passed when the straight segment from the current configuration to the next one is free (an arm pushed off the path, by noise or by another policy under DAgger, still advances).")
    wide_margins: float = Field(1.0, ge=1.0, le=5.0, description="Every planning call first tries node_margin, edge_margin and recheck_margin times this, and falls back to them when it finds no path (A33: paths with room for a clone's tracking error where the scene has it; 1: one try).")

    @model_serializer(mode="wrap")
    def _hash_stable(self, handler):
        """Leave ``wide_margins`` out while it is 1, so the cache keys of the data sets made before it hold."""
        return drop_defaults(handler(self), self, ("wide_margins",))

    def margins_scaled(self, scale: float) -> PlannerConfig:
        """This config with the margins of :data:`WIDE_MARGINS` times ``scale``, and no wider try of its own."""
        return self.model_copy(update={**{k: getattr(self, k) * scale for k in WIDE_MARGINS}, "wide_margins": 1.0})

    def attempts(self) -> list[PlannerConfig]:
        """The configs a planning call tries in turn: the wide margins first when ``wide_margins`` > 1."""
        return [self] if self.wide_margins == 1.0 else [self.margins_scaled(self.wide_margins), self.margins_scaled(1.0)]


#: the planner margins that ``PlannerConfig.wide_margins`` widens
WIDE_MARGINS = ("node_margin", "edge_margin", "recheck_margin")


class ForestConfig(BaseModel):
    """Random-forest hyperparameters (scikit-learn names)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    n_estimators: int = Field(100, gt=0, le=10_000, description="Trees in the forest.")
    max_depth: int | None = Field(None, gt=0, description="Depth limit of each tree (None: grow until pure / min leaf).")
    min_samples_leaf: int = Field(2, gt=0, description="Smallest leaf.")
    max_features: float = Field(0.5, gt=0.0, le=1.0, description="Fraction of the features tried at each split.")
    holdout: float = Field(0.2, ge=0.0, lt=1.0, description="Fraction of D's episodes held out for the reported fit.")
    seed: int = Field(0, ge=0, description="Random state of the forest and of the held-out split.")
    n_jobs: int = Field(1, description="scikit-learn n_jobs (1: one core; the machine has two).")


class ImitationConfig(BaseModel):
    """Settings of the imitation initialisation (dataset, forest, behaviour cloning, DAgger, critic)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    episodes: int = Field(800, gt=0, le=100_000, description="Planner-expert episodes in D (FD-5 low, with DAgger: 400 -> 800 episodes raised the clone's mean success over 3 seeds 69% -> 73%).")
    data_seed: int = Field(0, ge=0, description="Episode i of D is reset with data_seed + i.")
    action_noise: float = Field(0.2, ge=0.0, le=2.0, description="DART noise on the executed expert action while collecting D (units of the action half-range; labels stay the expert's).")
    normalise_inputs: bool = Field(True, description="Train on standardised observations and fold the standardisation into the actor's first layer.")
    label_source: str = Field("planner", pattern="^(planner|forest)$", description="pi* of eq. 5: the planner's labels u* or the random forest's predictions.")
    epochs: int = Field(40, gt=0, le=10_000, description="Passes over the (aggregated) data per training phase.")
    batch_size: int = Field(256, gt=0, description="Mini-batch size of behaviour cloning.")
    lr: float = Field(1e-3, gt=0.0, description="Adam learning rate of behaviour cloning.")
    weight_decay: float = Field(0.0, ge=0.0, description="Adam weight decay of behaviour cloning.")
    lr_schedule: str = Field("constant", pattern="^(constant|cosine)$", description="Learning rate over each training phase: constant, or cosine-annealed from lr to 0 (ends every phase on a settled actor).")
    holdout: float = Field(0.2, ge=0.0, lt=1.0, description="Fraction of D's episodes held out to report eq. 5's loss.")
    dagger_rounds: int = Field(3, ge=0, le=100, description="DAgger rounds (0: plain behaviour cloning on D, eq. 5 alone; FD-5 low, 100 episodes: 66% without, 73% with 3 rounds of 40).")
    dagger_episodes: int = Field(40, gt=0, le=100_000, description="Actor roll-outs per DAgger round, labelled by the planner expert.")
    dagger_keep: str = Field("last", pattern="^(last|best)$", description="Which DAgger iterate initialises DDPG: the last, or the best by its own roll-out success (each round's roll-outs measure the previous iterate; the last one gets dagger_episodes unlabelled validation roll-outs; Ross et al. 2011 return the best iterate).")
    dagger_epochs: int = Field(15, gt=0, le=10_000, description="Passes over the aggregated data after each DAgger round.")
    replay_demos: bool = Field(True, description="Fine-tuning starts with D's expert transitions in the replay buffer (DDPG from demonstrations, Vecerik et al. 2017; departure E14).")
    critic_steps: int = Field(2000, ge=0, le=1_000_000, description="Critic regression steps onto Monte-Carlo returns of D (0: leave the critic as initialised).")
    planner: PlannerConfig = Field(default_factory=lambda: PlannerConfig(goal_order="clearance", goal_shortcut=True),
                                   description="Planner expert settings (default: the imitable variant, docs/departures_expert.md E13).")
    forest: ForestConfig = Field(default_factory=ForestConfig, description="Random-forest settings.")
    proximity: bool = Field(False, description="The global env senses the arm's clearances (sim2d.proximity, A32): D, DAgger and the clone use the 34-dim observation. A training run sets it from its env.")
    mode_refits: int = Field(0, ge=0, le=20, description="Mode-seeking refits after every cloning phase (A32): the samples are redrawn with weights exp(-|mu(S) - u*|^2 / (2 mode_sigma^2)) (normalised torques, mean over joints) and cloned again for dagger_epochs at lr / 3, so the actor keeps one way round an obstacle instead of averaging the planner's two.")
    mode_sigma: float = Field(0.2, gt=0.0, le=10.0, description="Width of the mode-seeking weights (normalised torque units).")
    clearance_weight: float = Field(0.0, ge=0.0, le=100.0, description="Eq. 5 weighted towards tight states (needs proximity): sample weight 1 + clearance_weight (1 - c)^2, c the arm's smallest sensed clearance (0..1 of sim2d.proximity.CLIP), normalised to mean 1 (0: unweighted).")

    @model_serializer(mode="wrap")
    def _hash_stable(self, handler):
        """Leave the A32 settings out while they are at their defaults, so the cache keys of D and of the clones
        made before they existed still hold."""
        return drop_defaults(handler(self), self, ("proximity", "mode_refits", "mode_sigma",
                                                    "clearance_weight"))
