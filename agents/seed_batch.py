"""K independent DDPG learners updated together: stacked parameters, one batched matmul per layer.

The operation policies' nets (Sect. 2.2.2: 128-256 units, batch 64) are so small that on a CPU an update
costs per-op overhead, not FLOPs (:mod:`agents.fused`). Seeds of the same config share every shape, so
K of them can run the *same* ops on stacked tensors: each network of all K seeds lives in one
``[K, N]`` buffer (row k laid out like that seed's ``module.parameters()``), each Linear of the K seeds is
one ``[K, out, in]`` view of it, and each layer of the update is one ``torch.baddbmm`` / ``torch.bmm``
over the seeds instead of K ``addmm``. Seeds share no parameter and no data: seed k's gradients are
those of its own loss (eq. 2 for the critic, eq. 4 for the actor) on its own mini-batch, the per-parameter
"l2norm" threshold (Sect. 4) is applied per seed and per parameter, and Adam and the soft target update
(tau) are elementwise, so one ``torch._fused_adam_`` and one ``torch._foreach_lerp_`` per network serve all seeds.

Two update paths, as for one seed (``ddpg.update``):

* ``"fast"`` -- :meth:`BatchedDDPG.update`: :meth:`agents.ddpg.DDPG._fast_update`'s hand-written backward
  passes (:mod:`agents.manual_grad`), each matrix product batched over the seeds;
* ``"reference"`` -- :func:`agents.seed_batch_reference.batched_ddpg_update`: plain autograd on the stacked
  networks, the readable spec (:func:`agents.reference_update.ddpg_update` with a leading seed axis).

Seed k's numbers equal those of the same seed trained alone up to float32 rounding: ``bmm`` and ``mm``
may sum a product's terms in a different order (``tests/test_seed_batch.py`` compares with a tolerance;
on this machine's MKL they came out bit-identical). The per-seed :class:`~agents.ddpg.DDPG` agents stay the
truth for everything outside the update (acting, evaluation, checkpoints, resume): :meth:`BatchedDDPG.sync`
copies the stacked state into them (done lazily by :class:`agents.seed_batch_run.SeedAgent`, the view of one
seed the :class:`~agents.trainer.Trainer` holds), :meth:`BatchedDDPG.restack` reads them back after a load.
Only the configuration the project trains is batched: the TD3+BC actor loss (``bc_alpha``, A17) keeps
autograd per seed and is refused here, as are actor and critic with different action bounds (never so).
:class:`SeedStack` is the part every batched learner shares (:mod:`agents.seed_batch_dqn` for the master).
"""
from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch import nn

from agents.base import Batch
from agents.clipping import clip_where_needed_no_grad_
from agents.ddpg import DDPG
from agents.batched_ops import bgemm, blinear, blinear_backward, bstack, bstack_backward, bstack_forward
from agents.manual_grad import relu_backward, tanh_backward
from agents.networks import normalise, obs_norm_of

NETS = ("actor", "critic", "actor_target", "critic_target")  #: the networks of a DDPG agent


# ---- one network of K seeds in one buffer --------------------------------------------------------------
class NetStack:
    """The parameters of K copies of one network (one per seed) as a ``[K, N]`` buffer (rows padded) plus views.

    Row k holds seed k's parameters flattened in ``parameters()`` order (the layout of
    :func:`agents.fused.flatten_parameters_`); :meth:`stacked` gives parameter ``name`` of all seeds as one
    ``[K, *shape]`` view, :meth:`per_seed` the ``K * P`` contiguous per-seed slices of a buffer laid out alike
    (what the per-parameter clipping of each seed runs on). ``grad``, ``exp_avg`` and ``exp_avg_sq`` are
    buffers of the same layout; ``steps`` is Adam's step count (one per parameter, all equal).
    """

    def __init__(self, modules: Sequence[nn.Module]) -> None:
        named = list(modules[0].named_parameters())
        self.names = [n for n, _ in named]
        self.shapes = [tuple(p.shape) for _, p in named]
        self.offsets, offset = [], 0
        for _, p in named:
            self.offsets.append(offset)
            offset += p.numel()
        self.k, self.n = len(modules), offset
        # Rows padded to 64 bytes: row k then has the alignment of a solo buffer, which some BLAS kernels
        # (a one-row product) round by.
        row = -(-offset // 16) * 16
        self.flat, self.grad, self.exp_avg, self.exp_avg_sq = (torch.zeros(self.k, row)[:, :offset] for _ in range(4))
        self.steps = torch.zeros(len(named))
        self.grad_slots = self.per_seed(self.grad)
        self.rows, self.grad_rows = list(self.flat.unbind()), list(self.grad.unbind())
        self.exp_avg_rows, self.exp_avg_sq_rows = list(self.exp_avg.unbind()), list(self.exp_avg_sq.unbind())

    def _slice(self, t: torch.Tensor, j: int) -> torch.Tensor:
        return t[..., self.offsets[j]:self.offsets[j] + int(np.prod(self.shapes[j]))]

    def stacked(self, name: str, t: torch.Tensor | None = None) -> torch.Tensor:
        """Parameter ``name`` of all seeds, ``[K, *shape]``, a view of ``t`` (default: the parameters)."""
        j = self.names.index(name)
        return self._slice(self.flat if t is None else t, j).view(self.k, *self.shapes[j])

    def per_seed(self, t: torch.Tensor) -> list[torch.Tensor]:
        return [self._slice(t[k], j) for k in range(self.k) for j in range(len(self.names))]

    def layers(self, seq_prefix: str, seq: nn.Sequential, t: torch.Tensor | None = None) -> list[tuple[torch.Tensor, torch.Tensor, bool]]:
        """(W [K, out, in], b [K, out], relu_after) of an ``nn.Sequential`` named ``seq_prefix`` (as
        :func:`agents.fused.linear_layers`)."""
        mods, out = list(seq), []
        for i, m in enumerate(mods):
            if isinstance(m, nn.Linear):
                relu = i + 1 < len(mods) and isinstance(mods[i + 1], nn.ReLU)
                out.append((self.stacked(f"{seq_prefix}.{i}.weight", t), self.stacked(f"{seq_prefix}.{i}.bias", t), relu))
        return out

    def read(self, k: int, module: nn.Module, opt: torch.optim.Optimizer | None) -> float | None:
        """Copy seed k's parameters (and Adam state) in; returns its Adam step count (None without opt)."""
        params = list(module.parameters())
        for j, p in enumerate(params):
            self._slice(self.flat[k], j).copy_(p.detach().reshape(-1))
        if opt is None:
            return None
        steps = set()
        for j, p in enumerate(params):
            st = opt.state.get(p) or {}
            for key, buf in (("exp_avg", self.exp_avg), ("exp_avg_sq", self.exp_avg_sq)):
                self._slice(buf[k], j).copy_(st[key].reshape(-1) if key in st else torch.zeros(p.numel()))
            steps.add(float(st["step"]) if "step" in st else 0.0)
        if len(steps) != 1:
            raise ValueError(f"seed batching needs one Adam step count per network, found {sorted(steps)}")
        return steps.pop()

    @torch.no_grad()
    def write(self, k: int, module: nn.Module, opt: torch.optim.Optimizer | None) -> None:
        """Copy seed k's stacked parameters (and Adam state) into its own module (and optimiser), in place."""
        params = list(module.parameters())
        for j, p in enumerate(params):
            p.copy_(self._slice(self.flat[k], j).view_as(p))
        if opt is None:
            return
        for j, p in enumerate(params):
            st = opt.state[p]
            if len(st) == 0:  # what torch.optim.Adam creates on its first step
                st.update(step=torch.tensor(0.0), exp_avg=torch.zeros_like(p), exp_avg_sq=torch.zeros_like(p))
            st["exp_avg"].copy_(self._slice(self.exp_avg[k], j).view_as(p))
            st["exp_avg_sq"].copy_(self._slice(self.exp_avg_sq[k], j).view_as(p))
            st["step"].fill_(float(self.steps[j]))

    def adam_step(self, opt: torch.optim.Optimizer) -> None:
        """One Adam step of all seeds on ``grad`` (already with L2 and clipped), as
        :meth:`agents.fused.FusedAdam.step_flat` per seed (hyperparameters read from ``opt``, seed 0's optimiser).

        One ``torch._fused_adam_`` call on the K rows as K tensors, not on the ``[K, N]`` buffer as one: the
        vectorised kernel rounds its tail elements differently, and a row's tail must be where its solo
        buffer's is for the seeds to stay bit-identical to their solo runs.
        """
        g = opt.param_groups[0]
        beta1, beta2 = g["betas"]
        self.steps.add_(1.0)
        torch._fused_adam_(self.rows, self.grad_rows, self.exp_avg_rows, self.exp_avg_sq_rows, [],
                           [self.steps[0]] * self.k, lr=float(g["lr"]), beta1=float(beta1), beta2=float(beta2),
                           weight_decay=0.0, eps=float(g["eps"]), amsgrad=False, maximize=False)

    def lerp_from(self, online: NetStack, tau: float) -> None:
        """The soft target update theta' <- theta' + tau (theta - theta') of every seed (row by row, as Adam)."""
        torch._foreach_lerp_(self.rows, online.rows, tau)


def _stack_buffer(agents: Sequence[Any], get: Any) -> torch.Tensor:
    """A per-seed constant (action bounds, input normalisation) as ``[K, 1, dim]``."""
    return torch.stack([get(a).detach().reshape(1, -1) for a in agents])


class SeedStack:
    """What every seed-batched learner shares: the K seeds' own agents, one :class:`NetStack` per network, the
    copy in (:meth:`restack`) and out (:meth:`sync`) of their networks and Adam states, and the lockstep check.

    ``OPTS`` maps each network attribute of the agent to its optimiser attribute (None for a target network);
    ``ACTOR`` is the network a worker acts with (what :meth:`sync` writes alone with ``actor_only``).
    """

    OPTS: dict[str, str | None] = {}
    ACTOR = ""

    def __init__(self, agents: Sequence[Any]) -> None:
        if not agents:
            raise ValueError("seed batching needs at least one agent")
        self.agents = list(agents)
        self.config = agents[0].config
        if any(a.config != self.config for a in agents):
            raise ValueError("seed batching needs agents of one config (only the seed differs)")
        self.k = len(agents)
        self.stacks = {name: NetStack([getattr(a, name) for a in agents]) for name in self.OPTS}
        self.dirty = [False] * self.k

    @property
    def n_updates(self) -> int:
        return self.agents[0].n_updates

    def _opt(self, agent: Any, name: str) -> torch.optim.Optimizer | None:
        attr = self.OPTS[name]
        return None if attr is None else getattr(agent, attr)

    @torch.no_grad()
    def restack(self, seeds: Sequence[int] | None = None) -> None:
        """Read the seeds' own agents (all, or ``seeds``) into the stacked buffers, e.g. after a load."""
        for k in range(self.k) if seeds is None else seeds:
            a = self.agents[k]
            for name in self.OPTS:
                step = self.stacks[name].read(k, getattr(a, name), self._opt(a, name))
                if step is not None:
                    self.stacks[name].steps.fill_(step)  # lockstep: equal for every seed (check_lockstep)
            self.dirty[k] = False
        self._read_constants()

    def _read_constants(self) -> None:
        """Per-seed constants of the update (buffers that are not parameters), after a (re)stack."""

    def check_lockstep(self) -> None:
        """A ``ValueError`` unless every seed is at the same update count (and Adam step counts)."""
        def counts(a: Any) -> tuple[float, ...]:
            opts = [(n, self._opt(a, n)) for n in self.OPTS if self.OPTS[n] is not None]
            return (a.n_updates, *(float(o.state[next(iter(getattr(a, n).parameters()))].get("step", 0)) for n, o in opts))
        found = {counts(a) for a in self.agents}
        if len(found) != 1:
            raise ValueError(f"seed batching needs every seed at the same update count, found (updates, Adam steps) "
                             f"{sorted(found)}")

    @torch.no_grad()
    def sync(self, k: int, actor_only: bool = False) -> None:
        """Write seed k's stacked state into its own agent (the acting network alone with ``actor_only``)."""
        if not self.dirty[k]:
            return
        a = self.agents[k]
        for name in (self.ACTOR,) if actor_only else self.OPTS:
            self.stacks[name].write(k, getattr(a, name), None if actor_only else self._opt(a, name))
        if not actor_only:
            self.dirty[k] = False

    def sync_all(self) -> None:
        for k in range(self.k):
            self.sync(k)

    def _updated(self) -> None:
        for a in self.agents:
            a.n_updates += 1
        self.dirty = [True] * self.k


class BatchedDDPG(SeedStack):
    """K :class:`~agents.ddpg.DDPG` learners of one config (seeds differ) updated as one (module doc).

    ``agents`` are the seeds' own agents: their networks and optimisers are read in here (:meth:`restack`)
    and written back by :meth:`sync`; in between, :meth:`update` changes only the stacked copy.
    """

    OPTS = {"actor": "actor_opt", "critic": "critic_opt", "actor_target": None, "critic_target": None}
    ACTOR = "actor"

    def __init__(self, agents: Sequence[DDPG]) -> None:
        super().__init__(agents)
        c = self.config
        for a in agents:
            if a.obs_dim != agents[0].obs_dim or a.act_dim != agents[0].act_dim:
                raise ValueError("seed batching needs agents of one env interface (only the seed differs)")
            if not (torch.equal(a.actor.action_scale, a.critic.action_scale)
                    and torch.equal(a.actor.action_bias, a.critic.action_bias)):
                raise ValueError("seed batching needs actor and critic with the same action bounds")
        if c.bc_alpha > 0:
            raise ValueError("seed batching does not implement ddpg.bc_alpha > 0 (TD3+BC, A17): train those seeds one by one")
        s = self.stacks
        a0 = agents[0]
        self.actor_layers = s["actor"].layers("body", a0.actor.body)
        self.actor_target_layers = s["actor_target"].layers("body", a0.actor.body)
        self.critic_state = s["critic"].layers("state_path", a0.critic.state_path)
        self.critic_target_state = s["critic_target"].layers("state_path", a0.critic.state_path)
        self.head = {name: tuple(s[name].stacked(p) for p in ("action_path.weight", "action_path.bias", "out.weight",
                                                               "out.bias")) for name in ("critic", "critic_target")}
        cg = s["critic"]
        self.critic_state_g = [(w, b) for w, b, _ in cg.layers("state_path", a0.critic.state_path, cg.grad)]
        self.critic_head_g = tuple(cg.stacked(p, cg.grad) for p in ("action_path.weight", "action_path.bias",
                                                                   "out.weight", "out.bias"))
        self.actor_g = [(w, b) for w, b, _ in s["actor"].layers("body", a0.actor.body, s["actor"].grad)]
        self.restack()
        self.check_lockstep()

    def _read_constants(self) -> None:
        a = self.agents[0]  # equal in online and target networks, read per seed
        self.norm = None
        if obs_norm_of(a.actor) is not None:
            self.norm = (_stack_buffer(self.agents, lambda x: x.actor.obs_offset),
                         _stack_buffer(self.agents, lambda x: x.actor.obs_scale))
        self.a_scale = _stack_buffer(self.agents, lambda x: x.actor.action_scale)
        self.a_bias = _stack_buffer(self.agents, lambda x: x.actor.action_bias)
        self.a_inv = 1.0 / self.a_scale
        self.a_shift = -self.a_bias * self.a_inv

    # ---- acting -------------------------------------------------------------------------------------
    @torch.no_grad()
    def act_stacked(self, layers: list, obs: np.ndarray) -> np.ndarray:
        """mu(S) of eq. 1 for K observations (one per seed, ``(K, obs_dim)``) with stacked actor ``layers``."""
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32)).unsqueeze(1)
        return (torch.tanh(bstack(layers, normalise(x, self.norm))) * self.a_scale + self.a_bias)[:, 0].numpy()

    # ---- learning -----------------------------------------------------------------------------------
    def update(self, batch: Batch) -> dict[str, list[float]]:
        """One update of eq. 2-4 for every seed; ``batch`` holds seed k's mini-batch at index k (``(K, B, ...)``)."""
        if self.config.update == "reference":
            from agents.seed_batch_reference import batched_ddpg_update

            out = batched_ddpg_update(self, batch)
        else:
            out = self._fast_update(batch)
        self._updated()
        return out

    def _targets(self, next_obs: torch.Tensor, rewards: torch.Tensor, terminated: torch.Tensor) -> torch.Tensor:
        """y of eq. 3 for every seed, (K, B), from the target networks (:meth:`DDPG._targets`)."""
        x = normalise(next_obs, self.norm)
        a_next = torch.tanh(bstack(self.actor_target_layers, x))
        wa, ba, wo, bo = self.head["critic_target"]
        z = torch.relu_(bstack(self.critic_target_state, x).add_(blinear(a_next, wa, ba)))
        q_next = blinear(z, wo, bo).squeeze(-1)
        if self.config.reward_scale != 1.0:  # departure A24
            rewards = rewards * self.config.reward_scale
        return torch.addcmul(rewards, 1.0 - terminated, q_next, value=self.config.gamma)

    @torch.no_grad()
    def _fast_update(self, batch: Batch) -> dict[str, list[float]]:
        c, s = self.config, self.stacks
        obs, actions = batch.obs.float(), batch.actions.float()
        y = self._targets(batch.next_obs, batch.rewards, batch.terminated)
        critic_in = normalise(obs, self.norm)
        n = obs.shape[1]
        # Critic, eq. 2 (DDPG._critic_update): q = z w_o^T + b_o, z = relu(state_path(S) + action_path(a)).
        state, state_in = bstack_forward(self.critic_state, critic_in)
        a = torch.addcmul(self.a_shift, actions, self.a_inv)
        wa, ba, wo, bo = self.head["critic"]
        z = torch.relu_(state.add_(blinear(a, wa, ba)))
        q = blinear(z, wo, bo).squeeze(-1)
        dq = torch.sub(q, y).mul_(2.0 / n)  # d mean((q - y)^2) / dq, per seed
        g_wa, g_ba, g_wo, g_bo = self.critic_head_g
        dq_col = dq.unsqueeze(2)  # (K, B, 1)
        blinear_backward(z, dq_col, g_wo, g_bo, wo, c.l2)
        dz = relu_backward(dq_col * wo, z)
        blinear_backward(a, dz, g_wa, g_ba, wa, c.l2)
        bstack_backward(self.critic_state, state_in, dz, self.critic_state_g, c.l2)
        self._apply(s["critic"], "critic")
        # Actor, eq. 4 (DDPG._actor_update) on the just-updated critic; evaluated only during the warm-up (A16).
        u, actor_in = bstack_forward(self.actor_layers, critic_in)
        t = torch.tanh(u)
        z = torch.relu_(bstack(self.critic_state, critic_in).add_(blinear(t, wa, ba)))
        q_pi = blinear(z, wo, bo).mean(dim=(1, 2))
        if self.n_updates >= c.actor_warmup_updates:
            dt = bgemm(relu_backward(wo, z), wa, alpha=-1.0 / n)  # dL/dtanh = -(1/B) dz W_a
            bstack_backward(self.actor_layers, actor_in, tanh_backward(dt, t), self.actor_g, c.l2)
            self._apply(s["actor"], "actor")
        # Soft target updates (Sect. 4, tau): one lerp per network for all seeds.
        s["critic_target"].lerp_from(s["critic"], c.tau)
        s["actor_target"].lerp_from(s["actor"], c.tau)
        critic_loss = (dq * dq).sum(1) * (n / 4.0)  # dq = 2 (q - y) / B: mean((y - q)^2) = B / 4 |dq|^2
        return {"critic_loss": critic_loss.tolist(), "actor_loss": (-q_pi).tolist(), "q_mean": q.mean(1).tolist()}

    def _apply(self, stack: NetStack, name: str) -> None:
        """Per seed and per parameter "l2norm" clipping (L2 already folded in), then Adam for all seeds."""
        clip_where_needed_no_grad_(stack.grad_slots, self.config.grad_threshold)
        stack.adam_step(getattr(self.agents[0], f"{name}_opt"))
