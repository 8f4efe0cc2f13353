"""Networks of Sect. 2.2.2 (actor, critic, master Q network).

All fully connected layers are initialised like MATLAB's ``fullyConnectedLayer`` defaults (Glorot/Xavier
uniform weights, zero biases), so the starting point matches the paper's toolbox rather than PyTorch's
Kaiming-uniform default. Action bounds are registered buffers, so they travel with the weights in every
``state_dict``.

Two options depart from the paper's toolbox defaults (docs/departures_agents.md), both off unless asked for:

* ``obs_offset``/``obs_scale``: a fixed per-input normalisation ``(S - offset) / scale`` in front of the
  first layer (A14; :mod:`agents.obsnorm`), registered as buffers ``obs_offset``/``obs_scale`` so it
  travels with the weights. Without it the modules have no such buffers and the forward is unchanged.
* ``out_init``: the actor's output layer drawn uniformly from ``+-out_init`` (weights and biases), as in
  Lillicrap et al. (2015), so the initial policy is close to zero torque (A15). 0 keeps Glorot.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch import nn


def _init_matlab_(module: nn.Module) -> None:
    """Glorot-uniform weights and zero biases for every ``nn.Linear`` in ``module`` (MATLAB defaults)."""
    for m in module.modules():
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)


def _obs_norm(offset: Sequence[float] | np.ndarray | None, scale: Sequence[float] | np.ndarray | None,
              obs_dim: int) -> tuple[torch.Tensor, torch.Tensor] | None:
    if offset is None and scale is None:
        return None
    off = torch.zeros(obs_dim) if offset is None else torch.as_tensor(np.asarray(offset, dtype=np.float32))
    sc = torch.ones(obs_dim) if scale is None else torch.as_tensor(np.asarray(scale, dtype=np.float32))
    if off.shape != (obs_dim,) or sc.shape != (obs_dim,):
        raise ValueError(f"observation offset/scale must have shape ({obs_dim},), got {tuple(off.shape)} and {tuple(sc.shape)}")
    if not (torch.isfinite(off).all() and torch.isfinite(sc).all()) or bool((sc <= 0).any()):
        raise ValueError("observation scales must be finite and > 0, offsets finite")
    return off.float(), sc.float()


def normalise(obs: torch.Tensor, norm: tuple[torch.Tensor, torch.Tensor] | None) -> torch.Tensor:
    """``(obs - offset) / scale`` for ``norm = (offset, scale)``, else ``obs`` (departure A14).

    The one place this op is written, so the module forwards and the fused update (:mod:`agents.ddpg`,
    which caches the pair) stay bit-identical.
    """
    return obs if norm is None else (obs - norm[0]) / norm[1]


def obs_norm_of(module: nn.Module) -> tuple[torch.Tensor, torch.Tensor] | None:
    """The module's ``(obs_offset, obs_scale)`` buffers, or None when it takes raw observations."""
    return (module.obs_offset, module.obs_scale) if module.normalises_obs else None


def normalise_obs(module: nn.Module, obs: torch.Tensor) -> torch.Tensor:
    """:func:`normalise` with the module's own buffers."""
    return normalise(obs, obs_norm_of(module))


def _bounds(low: Sequence[float] | np.ndarray, high: Sequence[float] | np.ndarray) -> tuple[torch.Tensor, torch.Tensor]:
    low_t = torch.as_tensor(np.asarray(low, dtype=np.float32))
    high_t = torch.as_tensor(np.asarray(high, dtype=np.float32))
    if low_t.shape != high_t.shape or low_t.ndim != 1:
        raise ValueError(f"action bounds must be 1-D and of equal shape, got {tuple(low_t.shape)} and {tuple(high_t.shape)}")
    if not (torch.isfinite(low_t).all() and torch.isfinite(high_t).all()) or bool((high_t <= low_t).any()):
        raise ValueError(f"action bounds must be finite with high > low, got low={low_t.tolist()} high={high_t.tolist()}")
    return (high_t - low_t) / 2.0, (high_t + low_t) / 2.0


def _register_obs_norm(module: nn.Module, norm: tuple[torch.Tensor, torch.Tensor] | None) -> None:
    module.normalises_obs = norm is not None
    if norm is not None:
        module.register_buffer("obs_offset", norm[0])
        module.register_buffer("obs_scale", norm[1])


class Actor(nn.Module):
    """Policy network mu(S | theta_mu) of eq. 1: obs -> 128 ReLU -> 256 ReLU -> n_act -> tanh -> scale + bias.

    The tanh output is normalised to [-1, 1] and then scaled to the action bounds (Sect. 2.2.2: "the
    output signal is scaled up to ... coverage"; local policies get half the global scale through their
    env's action bounds).
    """

    def __init__(self, obs_dim: int, act_dim: int, low: Sequence[float], high: Sequence[float],
                 hidden: Sequence[int] = (128, 256), *, obs_offset: Sequence[float] | np.ndarray | None = None,
                 obs_scale: Sequence[float] | np.ndarray | None = None, out_init: float = 0.0) -> None:
        super().__init__()
        if not (math.isfinite(out_init) and out_init >= 0.0):
            raise ValueError(f"out_init must be finite and >= 0, got {out_init!r}")
        scale, bias = _bounds(low, high)
        if scale.shape != (act_dim,):
            raise ValueError(f"action bounds have shape {tuple(scale.shape)}, expected ({act_dim},)")
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, act_dim))
        self.body = nn.Sequential(*layers)
        self.register_buffer("action_scale", scale)
        self.register_buffer("action_bias", bias)
        _register_obs_norm(self, _obs_norm(obs_offset, obs_scale, obs_dim))
        _init_matlab_(self)
        if out_init > 0.0:  # Lillicrap et al. 2015, Sect. 7: final layer U(-3e-3, 3e-3), weights and biases
            last = self.body[-1]
            nn.init.uniform_(last.weight, -out_init, out_init)
            nn.init.uniform_(last.bias, -out_init, out_init)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.body(normalise_obs(self, obs))) * self.action_scale + self.action_bias


class Critic(nn.Module):
    """Value network Q(S, A | theta_Q) of the DDPG agents (Sect. 2.2.2).

    State path Linear(obs, 128)-ReLU-Linear(128, 256); action path Linear(n_act, 256); the two are joined
    by addition, then ReLU, then Linear(256, 1). The action enters normalised to [-1, 1] with the same
    bounds as the actor (buffers here too), so torque units do not condition the critic.
    """

    def __init__(self, obs_dim: int, act_dim: int, low: Sequence[float], high: Sequence[float],
                 hidden: Sequence[int] = (128, 256), action_hidden: int = 256, *,
                 obs_offset: Sequence[float] | np.ndarray | None = None,
                 obs_scale: Sequence[float] | np.ndarray | None = None) -> None:
        super().__init__()
        if len(hidden) < 1 or hidden[-1] != action_hidden:
            raise ValueError(f"critic state path must end at action_hidden={action_hidden} to join by addition, got hidden={tuple(hidden)}")
        scale, bias = _bounds(low, high)
        if scale.shape != (act_dim,):
            raise ValueError(f"action bounds have shape {tuple(scale.shape)}, expected ({act_dim},)")
        layers: list[nn.Module] = []
        width = obs_dim
        for i, h in enumerate(hidden):
            layers.append(nn.Linear(width, h))
            if i < len(hidden) - 1:
                layers.append(nn.ReLU())
            width = h
        self.state_path = nn.Sequential(*layers)
        self.action_path = nn.Linear(act_dim, action_hidden)
        self.out = nn.Linear(action_hidden, 1)
        self.register_buffer("action_scale", scale)
        self.register_buffer("action_bias", bias)
        _register_obs_norm(self, _obs_norm(obs_offset, obs_scale, obs_dim))
        _init_matlab_(self)

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Q value, shape (B,)."""
        a = (action - self.action_bias) / self.action_scale
        joined = torch.relu(self.state_path(normalise_obs(self, obs)) + self.action_path(a))
        return self.out(joined).squeeze(-1)


class QNetwork(nn.Module):
    """Master value network Q(S, . | theta_Q): obs -> 128 ReLU -> 256 ReLU -> one output per sub-policy."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: Sequence[int] = (128, 256)) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width = obs_dim
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, n_actions))
        self.body = nn.Sequential(*layers)
        _init_matlab_(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.body(obs)


@torch.no_grad()
def soft_update_(target: nn.Module, online: nn.Module, tau: float) -> None:
    """Target smoothing theta' <- tau*theta + (1 - tau)*theta' (Sect. 4, tau = 1e-3); buffers copied."""
    for tp, p in zip(target.parameters(), online.parameters(), strict=True):
        tp.lerp_(p, tau)
    for tb, b in zip(target.buffers(), online.buffers(), strict=True):
        tb.copy_(b)


def obs_to_tensor(obs: np.ndarray, obs_dim: int) -> tuple[torch.Tensor, bool]:
    """A float32 (B, obs_dim) tensor from one observation or a batch; the flag says whether it was single."""
    arr = np.asarray(obs, dtype=np.float32)
    if arr.shape == (obs_dim,):
        return torch.from_numpy(arr).unsqueeze(0), True
    if arr.ndim == 2 and arr.shape[1] == obs_dim:
        return torch.from_numpy(arr), False
    raise ValueError(f"observation has shape {arr.shape}, expected ({obs_dim},) or (batch, {obs_dim})")
