"""K independent DQN/DDQN masters updated together (Sect. 2.1 eq. 2-3 with a seed axis).

:class:`BatchedDQN` is :meth:`agents.dqn.DQN._fast_update` for K seeds of one config, on the stacked
parameters of :class:`agents.seed_batch.SeedStack`: the Q network's Linear/ReLU stack (128-256 units,
Sect. 2.2.2) is one batched matmul per layer over the seeds (:func:`agents.batched_ops.bstack_forward`), the
hand-written backward of eq. 2 likewise, then per seed and per parameter the "l2norm" threshold and one
fused Adam call and one soft target update (tau) for all seeds. Each seed's numbers equal its solo run's
(``tests/test_seed_batch.py``; bit-identical on the machine this was written on). The workers' epsilon-greedy
acting stays per seed (its exploration draw decides whether the network is evaluated at all).
"""
from __future__ import annotations

from collections.abc import Sequence

import torch

from agents.base import Batch
from agents.clipping import clip_where_needed_no_grad_
from agents.dqn import DQN
from agents.batched_ops import bstack_backward, bstack_forward
from agents.seed_batch import SeedStack


class BatchedDQN(SeedStack):
    """K :class:`~agents.dqn.DQN` learners (DQN or DDQN, ``dqn.double``) updated as one (module doc)."""

    OPTS = {"qnet": "opt", "qnet_target": None}
    ACTOR = "qnet"

    def __init__(self, agents: Sequence[DQN]) -> None:
        super().__init__(agents)
        if self.config.update != "fast":
            raise ValueError("seed batching of DQN implements dqn.update = \"fast\" only: train reference-update "
                             "seeds one by one")
        a0 = agents[0]
        if any((a.obs_dim, a.n_actions, a.start) != (a0.obs_dim, a0.n_actions, a0.start) for a in agents):
            raise ValueError("seed batching needs agents of one env interface (only the seed differs)")
        self.start, self.n_actions = a0.start, a0.n_actions
        s = self.stacks
        self.layers = s["qnet"].layers("body", a0.qnet.body)
        self.target_layers = s["qnet_target"].layers("body", a0.qnet.body)
        self.grads = [(w, b) for w, b, _ in s["qnet"].layers("body", a0.qnet.body, s["qnet"].grad)]
        self.restack()
        self.check_lockstep()

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, list[float]]:
        """One update of eq. 2-3 for every seed; seed k's mini-batch at index k (``(K, B, ...)``)."""
        c = self.config
        idx = batch.actions.long().reshape(self.k, -1) - self.start
        lo, hi = torch.aminmax(idx)
        if int(lo) < 0 or int(hi) >= self.n_actions:
            raise ValueError(f"batch holds actions outside Discrete({self.n_actions}, start={self.start})")
        # Eq. 3: DDQN y = R + gamma (1 - terminated) Q'(S', argmax_a Q(S', a)); DQN max_a Q'(S', a)
        # (agents.dqn.td_targets on the seeds' axis).
        q_target_next, _ = bstack_forward(self.target_layers, batch.next_obs)
        if c.double:
            a_star = bstack_forward(self.layers, batch.next_obs)[0].argmax(dim=2, keepdim=True)
            q_next = q_target_next.gather(2, a_star).squeeze(2)
        else:
            q_next = q_target_next.max(dim=2).values
        y = batch.rewards + c.gamma * (1.0 - batch.terminated) * q_next
        # Eq. 2 by hand (DQN._fast_update): dL/dq = 2 (q - y) / B on the taken action's output, 0 elsewhere.
        q_all, inputs = bstack_forward(self.layers, batch.obs)
        idx_col = idx.unsqueeze(2)
        q = q_all.gather(2, idx_col).squeeze(2)
        n = q.shape[1]
        dq = torch.sub(q, y).mul_(2.0 / n)
        g = torch.zeros_like(q_all).scatter_(2, idx_col, dq.unsqueeze(2))
        bstack_backward(self.layers, inputs, g, self.grads, c.l2)
        stack = self.stacks["qnet"]
        clip_where_needed_no_grad_(stack.grad_slots, c.grad_threshold)
        stack.adam_step(self.agents[0].opt)
        self.stacks["qnet_target"].lerp_from(stack, c.tau)
        self._updated()
        return {"q_loss": ((dq * dq).sum(1) * (n / 4.0)).tolist(), "q_mean": q.mean(1).tolist()}
