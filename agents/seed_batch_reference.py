"""The seed-batched DDPG update as plain autograd: the readable spec of :meth:`agents.seed_batch.BatchedDDPG.update`.

:func:`agents.reference_update.ddpg_update` with a leading seed axis (Zheng & Wu 2021, Sect. 2.1 eq. 2-4,
MATLAB training options of Sect. 4), on the stacked ``[K, ...]`` parameters of a
:class:`~agents.seed_batch.BatchedDDPG` (``ddpg.update = "reference"``). Every Linear of the K seeds is one
batched matmul (:func:`agents.batched_ops.blinear`). The K seeds share no parameter, so the gradient of the
*sum* of the seeds' losses with respect to seed k's parameters is the gradient of seed k's own loss: one
``autograd.grad`` call serves all seeds. Then, per seed and per parameter, as for one seed:

1. L2: ``g += l2 * w`` on every weight, not on biases;
2. "l2norm" threshold: a gradient whose norm exceeds ``grad_threshold`` is rescaled to that norm;
3. Adam (betas 0.9, 0.999, eps 1e-8), written from its equations (``tests/test_fast_update.py`` checks
   ``torch.optim.Adam`` against the same equations), on the stacked moments;

then the soft target updates theta' <- tau theta + (1 - tau) theta'. ``tests/test_seed_batch.py`` checks
this path against the fast one to float32 rounding.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from agents.base import Batch
from agents.networks import normalise
from agents.batched_ops import blinear, bstack
from agents.seed_batch import NetStack

if TYPE_CHECKING:
    from agents.seed_batch import BatchedDDPG


def _leaves(stack: NetStack) -> dict[str, torch.Tensor]:
    """The stacked parameters ``[K, *shape]`` as autograd leaves that share the stack's storage."""
    return {name: stack.stacked(name).detach().requires_grad_(True) for name in stack.names}


def _sequential(p: dict[str, torch.Tensor], prefix: str) -> list[tuple[torch.Tensor, torch.Tensor, bool]]:
    """(W, b, relu_after) of the Linear layers of the ``nn.Sequential`` named ``prefix`` (ReLU between them)."""
    idx = sorted({int(name.split(".")[1]) for name in p if name.startswith(prefix + ".")})
    return [(p[f"{prefix}.{i}.weight"], p[f"{prefix}.{i}.bias"], j < len(idx) - 1) for j, i in enumerate(idx)]


def actor_forward(learner: BatchedDDPG, p: dict[str, torch.Tensor], obs: torch.Tensor) -> torch.Tensor:
    """mu(S) of eq. 1 for K seeds: normalised S -> Linear-ReLU-...-Linear -> tanh -> action bounds."""
    return torch.tanh(bstack(_sequential(p, "body"), normalise(obs, learner.norm))) * learner.a_scale + learner.a_bias


def critic_forward(learner: BatchedDDPG, p: dict[str, torch.Tensor], obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
    """Q(S, A) for K seeds, (K, B): relu(state_path(S) + action_path(normalised A)) -> Linear(256, 1)."""
    state = bstack(_sequential(p, "state_path"), normalise(obs, learner.norm))
    a = (action - learner.a_bias) / learner.a_scale
    joined = torch.relu(state + blinear(a, p["action_path.weight"], p["action_path.bias"]))
    return blinear(joined, p["out.weight"], p["out.bias"]).squeeze(-1)


def gradient_step(learner: BatchedDDPG, name: str, params: dict[str, torch.Tensor], loss: torch.Tensor) -> None:
    """One step of network ``name`` of every seed on ``loss`` (the sum of the seeds' losses)."""
    c, stack = learner.config, learner.stacks[name]
    grads = torch.autograd.grad(loss, list(params.values()))
    with torch.no_grad():
        for (pname, w), g in zip(params.items(), grads):
            if not pname.endswith("bias"):
                g.add_(w, alpha=c.l2)  # 1. L2 on the weights (BiasL2Factor = 0)
            norm = torch.linalg.vector_norm(g.flatten(1), dim=1)  # 2. per seed, per parameter "l2norm"
            scale = torch.where(norm > c.grad_threshold, c.grad_threshold / norm, torch.ones_like(norm))
            stack.stacked(pname, stack.grad).copy_(g * scale.view(-1, *[1] * (g.dim() - 1)))
        # 3. Adam from its equations, elementwise on the stacked buffers (hyperparameters of seed 0's optimiser).
        group = getattr(learner.agents[0], f"{name}_opt").param_groups[0]
        (beta1, beta2), lr, eps = group["betas"], group["lr"], group["eps"]
        stack.steps.add_(1.0)
        t = float(stack.steps[0])
        m, v, g = stack.exp_avg, stack.exp_avg_sq, stack.grad
        m.mul_(beta1).add_(g, alpha=1.0 - beta1)
        v.mul_(beta2).addcmul_(g, g, value=1.0 - beta2)
        m_hat, v_hat = m / (1.0 - beta1 ** t), v / (1.0 - beta2 ** t)
        stack.flat.sub_(lr * m_hat / (v_hat.sqrt() + eps))


@torch.enable_grad()
def batched_ddpg_update(learner: BatchedDDPG, batch: Batch) -> dict[str, list[float]]:
    """One DDPG update of every seed: critic step, actor step on the updated critic, then targets."""
    c, s = learner.config, learner.stacks
    p = {name: _leaves(s[name]) for name in s}

    # Critic target, eq. 3: y = R + gamma * (1 - terminated) * Q'(S', mu'(S')), per seed.
    with torch.no_grad():
        q_next = critic_forward(learner, p["critic_target"], batch.next_obs,
                                actor_forward(learner, p["actor_target"], batch.next_obs))
        y = batch.rewards * c.reward_scale + c.gamma * (1.0 - batch.terminated) * q_next

    # Critic loss, eq. 2, per seed: L_k = 1/B sum_i (y_ki - Q_k(S_ki, A_ki))^2.
    q = critic_forward(learner, p["critic"], batch.obs, batch.actions)
    critic_loss = ((q - y) ** 2).mean(dim=1)
    gradient_step(learner, "critic", p["critic"], critic_loss.sum())

    # Actor loss, eq. 4, per seed: -1/B sum_i Q_k(S_ki, mu_k(S_ki)) on the just-updated critic (A16 warm-up).
    q_pi = critic_forward(learner, p["critic"], batch.obs, actor_forward(learner, p["actor"], batch.obs))
    actor_loss = -q_pi.mean(dim=1)
    if learner.n_updates >= c.actor_warmup_updates:
        gradient_step(learner, "actor", p["actor"], actor_loss.sum())

    # Soft target updates (Sect. 4, tau): theta' <- tau theta + (1 - tau) theta'.
    with torch.no_grad():
        for name in ("critic", "actor"):
            s[f"{name}_target"].flat.mul_(1.0 - c.tau).add_(s[name].flat, alpha=c.tau)
    return {"critic_loss": critic_loss.tolist(), "actor_loss": actor_loss.tolist(),
            "q_mean": q.mean(dim=1).tolist()}
