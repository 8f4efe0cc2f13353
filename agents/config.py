"""Typed hyperparameters of the learning algorithms (Sect. 4 of Zheng & Wu 2021, MATLAB semantics).

Defaults are the paper's values where it gives them (gamma, target smoothing, learning rates, gradient
threshold, L2 factor, OU noise std/decay/attraction); the rest are MATLAB Reinforcement Learning
Toolbox defaults or our choices, marked as such in the field description. Every field carries a one-line
description and a range, so ``--help`` of a CLI built from these models is the hyperparameter table.
"""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, SerializerFunctionWrapHandler, model_serializer

PositiveInt = Annotated[int, Field(gt=0)]
Update = Literal["fast", "reference"]
_UPDATE_HELP = ("fast: the hand-written update of agents.ddpg / agents.dqn (default); reference: the plain autograd "
                "update of agents.reference_update, the readable spec the fast one is tested equal to. Same results "
                "to float32 rounding; a loss term the fast update does not implement needs reference.")


class _AlgoConfig(BaseModel):
    """Shared by both configs: the dump omits ``update`` when it is the default "fast", so configs, hashes
    and manifests written before the field existed stay equal (resume and checkpoint checks compare them);
    "reference" is recorded."""

    @model_serializer(mode="wrap")
    def _omit_fast_update(self, handler: SerializerFunctionWrapHandler) -> dict:
        data = handler(self)
        if isinstance(data, dict) and data.get("update") == "fast":
            del data["update"]
        return data


class DDPGConfig(_AlgoConfig):
    """DDPG for the operation policies (global obstacle avoidance, local approach, local tightening)."""

    model_config = ConfigDict(extra="forbid")

    gamma: float = Field(0.99, gt=0.0, le=1.0, description="Discount factor gamma (Sect. 4).")
    tau: float = Field(1e-3, gt=0.0, le=1.0, description="Target smoothing factor: theta' <- tau*theta + (1-tau)*theta' each update (Sect. 4).")
    critic_lr: float = Field(1e-3, gt=0.0, description="Adam learning rate of the critic (value network) (Sect. 4).")
    actor_lr: float = Field(1e-4, gt=0.0, description="Adam learning rate of the actor (policy network) (Sect. 4).")
    grad_threshold: float = Field(1.0, gt=0.0, description="Per-parameter 'l2norm' gradient threshold (Sect. 4).")
    l2: float = Field(1e-4, ge=0.0, description="L2 regularisation factor on weights, not biases (MATLAB L2RegularizationFactor) (Sect. 4).")
    batch_size: int = Field(64, gt=0, description="Mini-batch size K of eq. 2 (MATLAB default MiniBatchSize).")
    buffer_size: int = Field(1_000_000, gt=0, description="Replay buffer capacity in transitions (MATLAB default ExperienceBufferLength).")
    learning_starts: int = Field(1000, ge=0, description="Environment steps collected with actor+noise (no uniform-random warmup) before updates start.")
    ou_std: float = Field(0.2, ge=0.0, description="Initial OU noise standard deviation, in normalised action units [-1, 1] (Sect. 4).")
    ou_std_decay: float = Field(1e-4, ge=0.0, lt=1.0, description="OU std decay rate: std <- max(std*(1-rate), std_min) per sample (Sect. 4).")
    ou_std_min: float = Field(0.0, ge=0.0, description="Floor of the decaying OU std (MATLAB StandardDeviationMin default 0).")
    ou_mean_attraction: float = Field(0.15, ge=0.0, description="OU mean attraction constant (Sect. 4).")
    sample_time: float = Field(0.1, gt=0.0, description="Agent sample time Ts in seconds used by the OU discretisation (10 Hz control, Sect. 4).")
    hidden: tuple[PositiveInt, PositiveInt] = Field((128, 256), description="Hidden widths of the actor and of the critic's state path (Sect. 2.2.2).")
    action_hidden: int = Field(256, gt=0, description="Width of the critic's action path; must equal hidden[-1] (joined by addition) (Sect. 2.2.2).")
    updates_per_step: int = Field(1, gt=0, description="Gradient updates per environment step collected (trainer-side).")
    obs_norm: Literal["none", "indicators"] = Field(
        "none", description="Fixed input normalisation of actor and critic: none (paper/MATLAB) or indicators ((S - offset)/scale from the Table 1 typical magnitudes of agents.obsnorm; sim2d policies only; departure A14).")
    actor_warmup_updates: int = Field(
        0, ge=0, description="The first this many updates train the critic only, the actor stays as initialised (0: paper; for an imitation-initialised actor, so it does not follow an untrained critic; departure A16).")
    bc_alpha: float = Field(
        0.0, ge=0.0, description="0: paper (eq. 4 alone). > 0 and expert data set (imitation runs): actor loss -alpha*Q/mean|Q| + |pi(S_D) - u*|^2 on D's states, TD3+BC (Fujimoto & Gu 2021), so fine-tuning keeps the cloned behaviour where the critic is uncertain; departure A17.")
    reward_scale: float = Field(
        1.0, gt=0.0, description="1: paper. Rewards enter eq. 3's target times this factor: the same optimal policy (the return scales alike), but Q, its gradients and hence the per-parameter clipping and L2 work at another scale (departure A24).")
    actor_out_init: float = Field(
        0.0, ge=0.0, le=1.0, description="0: Glorot actor output layer (MATLAB); > 0: its weights and biases uniform in +-this (Lillicrap et al. 2015: 3e-3), a near-zero initial policy (departure A15).")
    update: Update = Field("fast", description=_UPDATE_HELP)


class DQNConfig(_AlgoConfig):
    """DQN / DDQN for the master policy (selects global, approach or tightening)."""

    model_config = ConfigDict(extra="forbid")

    gamma: float = Field(0.99, gt=0.0, le=1.0, description="Discount factor gamma (Sect. 4).")
    tau: float = Field(1e-3, gt=0.0, le=1.0, description="Target smoothing factor: theta' <- tau*theta + (1-tau)*theta' each update (Sect. 4).")
    lr: float = Field(1e-3, gt=0.0, description="Adam learning rate of the Q (value) network (Sect. 4).")
    grad_threshold: float = Field(1.0, gt=0.0, description="Per-parameter 'l2norm' gradient threshold (Sect. 4).")
    l2: float = Field(1e-4, ge=0.0, description="L2 regularisation factor on weights, not biases (MATLAB L2RegularizationFactor) (Sect. 4).")
    batch_size: int = Field(64, gt=0, description="Mini-batch size K of eq. 2 (MATLAB default MiniBatchSize).")
    buffer_size: int = Field(100_000, gt=0, description="Replay buffer capacity in transitions (our choice; the master acts at 1 Hz).")
    learning_starts: int = Field(500, ge=0, description="Environment steps collected epsilon-greedily before updates start.")
    epsilon: float = Field(1.0, ge=0.0, le=1.0, description="Initial exploration probability (MATLAB EpsilonGreedyExploration.Epsilon).")
    epsilon_min: float = Field(0.01, ge=0.0, le=1.0, description="Floor of epsilon (MATLAB EpsilonMin).")
    epsilon_decay: float = Field(0.005, ge=0.0, lt=1.0, description="Per-step decay: epsilon <- epsilon*(1-decay) while epsilon > epsilon_min (MATLAB EpsilonDecay).")
    double: bool = Field(True, description="True: DDQN target of eq. 3 (online argmax, target evaluation); False: plain DQN max target.")
    hidden: tuple[PositiveInt, PositiveInt] = Field((128, 256), description="Hidden ReLU widths of the Q network (Sect. 2.2.2).")
    updates_per_step: int = Field(1, gt=0, description="Gradient updates per environment step collected (trainer-side).")
    update: Update = Field("fast", description=_UPDATE_HELP)
