"""The DDPG and DQN/DDQN updates as plain autograd: the readable spec of the fast updates.

Each function reads top to bottom as the paper's equations (Zheng & Wu 2021, Sect. 2.1) with the MATLAB
training options of Sect. 4, CleanRL style: module forwards, ``backward()``, ``torch.optim.Adam``. It runs
on the agent's own networks and optimisers, so checkpoints are the same in both modes. Select it with
``update = "reference"`` in ``[ddpg]`` / ``[dqn]``; the default ``"fast"`` (hand-written backward passes in
:mod:`agents.ddpg` and :mod:`agents.dqn`) is tested equal to it to float32 rounding
(``tests/test_fast_update.py``), and is several times faster.

Every gradient step (:func:`gradient_step`) follows MATLAB's ``rlOptimizerOptions`` of Sect. 4:

1. L2 regularisation: ``g += l2 * w`` on every weight, not on biases (``L2RegularizationFactor``,
   ``BiasL2Factor = 0``), before the threshold;
2. per-parameter "l2norm" gradient threshold: each weight matrix and each bias vector whose gradient norm
   exceeds ``grad_threshold`` is rescaled on its own to that norm (not the global norm);
3. Adam with the PyTorch/MATLAB defaults (betas 0.9, 0.999, eps 1e-8), no weight decay.

After every update the target networks move by the soft update theta' <- tau theta + (1 - tau) theta'.

To add a loss term: give it a config field (default: off) and write it here. The fast update refuses any
config field it does not know with a non-default value (:func:`refuse_fields_unknown_to_fast_path`),
naming it, until it implements the term.
"""
from __future__ import annotations

from collections.abc import Collection
from typing import TYPE_CHECKING

import torch
from pydantic import BaseModel
from torch import nn
from torch.nn import functional as F

from agents.base import Batch
from agents.clipping import add_l2_to_grads_, clip_grad_per_parameter_
from agents.losses import imitation_loss
from agents.networks import soft_update_

if TYPE_CHECKING:
    from agents.config import DDPGConfig, DQNConfig
    from agents.ddpg import DDPG
    from agents.dqn import DQN


def gradient_step(module: nn.Module, opt: torch.optim.Optimizer, loss: torch.Tensor, l2: float,
                  grad_threshold: float) -> None:
    """One step of ``module``'s parameters on ``loss``: gradients, + L2 on weights, per-parameter clip, Adam.

    Only ``module``'s parameters receive gradients (the actor loss also runs through the critic). The
    clipped gradients stay in ``.grad`` until the next step, for inspection.
    """
    opt.zero_grad(set_to_none=True)
    loss.backward(inputs=list(module.parameters()))
    add_l2_to_grads_(module, l2)
    clip_grad_per_parameter_(module.parameters(), grad_threshold)
    opt.step()


@torch.enable_grad()  # also when a caller runs under no_grad
def ddpg_update(agent: DDPG, batch: Batch) -> dict[str, float]:
    """One DDPG update (Sect. 2.1 eq. 2–4): critic step, then actor step on the updated critic, then targets."""
    c = agent.config
    actor, critic, actor_target, critic_target = agent.actor, agent.critic, agent.actor_target, agent.critic_target

    # Critic target, eq. 3 (DDPG): y = R + gamma * (1 - terminated) * Q'(S', mu'(S')). A time-limit
    # truncation is stored with terminated = 0, so it bootstraps. reward_scale is 1 in the paper (A24).
    with torch.no_grad():
        q_next = critic_target(batch.next_obs, actor_target(batch.next_obs))
        y = batch.rewards * c.reward_scale + c.gamma * (1.0 - batch.terminated) * q_next

    # Critic loss, eq. 2: L = 1/K sum_i (y_i - Q(S_i, A_i))^2.
    q = critic(batch.obs, batch.actions)
    critic_loss = F.mse_loss(q, y)
    gradient_step(critic, agent.critic_opt, critic_loss, c.l2, c.grad_threshold)

    # Actor loss, eq. 4: ascend 1/K sum_i Q(S_i, mu(S_i)), i.e. minimise -mean Q, on the just-updated critic.
    q_pi = critic(batch.obs, actor(batch.obs))
    actor_loss = -q_pi.mean()
    step_actor = agent.n_updates >= c.actor_warmup_updates  # critic-only warm-up (A16; 0 in the paper)
    if step_actor and c.bc_alpha > 0 and agent.bc_data is not None:
        # TD3+BC (A17): -alpha Q / mean|Q| + eq. 5 (behaviour cloning) on a sample of the expert data D.
        obs_d, target_d = agent.bc_sample(c.batch_size)
        pred_d = (actor(obs_d) - actor.action_bias) / actor.action_scale  # normalised actions, as target_d
        bc_loss = imitation_loss(pred_d, target_d)
        actor_loss = -(c.bc_alpha / q_pi.detach().abs().mean().clamp_min(1e-6)) * q_pi.mean() + bc_loss
    if step_actor:
        gradient_step(actor, agent.actor_opt, actor_loss, c.l2, c.grad_threshold)

    # Soft target updates (Sect. 4, tau).
    soft_update_(critic_target, critic, c.tau)
    soft_update_(actor_target, actor, c.tau)
    agent.n_updates += 1
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item(), "q_mean": q.mean().item()}


@torch.enable_grad()
def dqn_update(agent: DQN, batch: Batch) -> dict[str, float]:
    """One DQN / DDQN update of the master (Sect. 2.1 eq. 2–3), then the target network's soft update."""
    c = agent.config
    qnet, qnet_target = agent.qnet, agent.qnet_target
    a = batch.actions.long().reshape(-1) - agent.start  # network output index of the env action taken

    # Target, eq. 3. DDQN: y = R + gamma * (1 - terminated) * Q'(S', argmax_a' Q(S', a')), the online network
    # picks the action and the target network scores it; DQN: y = R + gamma * (1 - terminated) * max_a' Q'(S', a').
    with torch.no_grad():
        q_next_all = qnet_target(batch.next_obs)
        if c.double:
            a_star = qnet(batch.next_obs).argmax(dim=1, keepdim=True)
            q_next = q_next_all.gather(1, a_star).squeeze(1)
        else:
            q_next = q_next_all.max(dim=1).values
        y = batch.rewards + c.gamma * (1.0 - batch.terminated) * q_next

    # Loss, eq. 2: L = 1/K sum_i (y_i - Q(S_i, A_i))^2, on the taken actions' outputs.
    q = qnet(batch.obs).gather(1, a.unsqueeze(1)).squeeze(1)
    loss = F.mse_loss(q, y)
    gradient_step(qnet, agent.opt, loss, c.l2, c.grad_threshold)

    soft_update_(qnet_target, qnet, c.tau)
    agent.n_updates += 1
    return {"q_loss": loss.item(), "q_mean": q.mean().item()}


def fields_unknown_to_fast_path(config: BaseModel, known: Collection[str]) -> list[str]:
    """``"name = value"`` of every config field outside ``known`` that is not at its default.

    A fast update lists the fields it implements (or that do not touch the update); a field added later
    for a new loss term is then refused by it, with this name, instead of being silently ignored.
    """
    return [f"{name} = {getattr(config, name)!r}" for name, info in type(config).model_fields.items()
            if name not in known and getattr(config, name) != info.get_default(call_default_factory=True)]


def refuse_fields_unknown_to_fast_path(config: DDPGConfig | DQNConfig, known: Collection[str], section: str) -> None:
    """With ``config.update == "fast"``, a ``ValueError`` naming every :func:`fields_unknown_to_fast_path`.

    ``section`` is both the config table and the module of the fast update: "ddpg" (``[ddpg]``,
    ``agents/ddpg.py``) or "dqn" (``[dqn]``, ``agents/dqn.py``).
    """
    unknown = fields_unknown_to_fast_path(config, known) if config.update == "fast" else []
    if unknown:
        fields = ", ".join(f"{section}.{field}" for field in unknown)
        raise ValueError(f"the fast {section.upper()} update does not implement {fields}: "
                         f"set {section}.update = \"reference\" (agents/reference_update.py), "
                         f"or implement it in agents/{section}.py and add it to FAST_PATH_FIELDS")
