"""Fast update machinery shared by :mod:`agents.ddpg` and :mod:`agents.dqn` (same math, fewer ops).

These nets are tiny (~37k parameters each, batch 64), so on a CPU an update is dominated by per-op
Python/dispatcher overhead rather than by FLOPs. Everything here keeps the exact semantics of the
straightforward update (L2 on weights added to the gradients, per-parameter "l2norm" clipping, Adam with
PyTorch/MATLAB defaults, soft target updates) and only changes how many ops carry it out:

* :func:`flatten_parameters_` lays a module's parameters out as views of one contiguous buffer, so the
  soft target update of a whole network is a single ``lerp_`` (bit-identical to per-parameter lerps);
* :class:`FusedAdam` drives one ``torch._fused_adam_`` call per step over the moment buffers *held in*
  a regular ``torch.optim.Adam`` object, so ``opt.state_dict()``/``opt.load_state_dict()`` (and therefore
  the checkpoint layout) are exactly those of ``torch.optim.Adam``; the state is created once, never per
  update;
* :func:`linear_stack` is the functional ``nn.Sequential(Linear, ReLU, ..., Linear)`` forward on the
  same parameter objects (``F.linear`` as ``nn.Linear`` calls it; in-place ReLU on fresh outputs), which
  skips ``nn.Module.__call__``; results are bit-identical to the module forward.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from agents.clipping import l2_and_clip_


@torch.no_grad()
def flatten_parameters_(module: nn.Module) -> torch.Tensor:
    """Re-home every parameter of ``module`` as a view into one new contiguous buffer; returns it.

    Values, shapes, ``requires_grad`` and Parameter identities are unchanged (``load_state_dict`` copies
    into the views in place, so the layout survives it). Calling it again re-flattens.
    """
    params = list(module.parameters())
    if not params:
        return torch.zeros(0)
    dtype = params[0].dtype
    if any(p.dtype != dtype or p.device != params[0].device for p in params):
        raise ValueError("flatten_parameters_ needs parameters of one dtype and device")
    flat = torch.empty(sum(p.numel() for p in params), dtype=dtype, device=params[0].device)
    offset = 0
    for p in params:
        n = p.numel()
        view = flat[offset:offset + n].view_as(p)
        view.copy_(p)
        p.data = view
        offset += n
    return flat


def is_flat_in(module: nn.Module, flat: torch.Tensor) -> bool:
    """Whether every parameter of ``module`` still lives in ``flat`` (in :func:`flatten_parameters_` order)."""
    ptr, size, offset = flat.untyped_storage().data_ptr(), flat.element_size(), flat.storage_offset()
    for p in module.parameters():
        if p.untyped_storage().data_ptr() != ptr or p.storage_offset() != offset or not p.is_contiguous():
            return False
        offset += p.numel()
    return offset == flat.storage_offset() + flat.numel() and size == flat.element_size()


class FusedAdam:
    """Adam steps of ``opt`` (a plain ``torch.optim.Adam``) as one ``torch._fused_adam_`` call.

    ``opt`` keeps owning the state (``step``, ``exp_avg``, ``exp_avg_sq`` per parameter, exactly as
    ``torch.optim.Adam`` creates them) and the hyperparameters (read from its param group at every step,
    so a loaded ``lr`` is honoured); call :meth:`bind` after ``opt.load_state_dict`` since that replaces
    the state tensors. Only the configuration this project uses is supported: one param group, no weight
    decay (our L2 is MATLAB's coupled term, added to the gradients *before* clipping), no amsgrad, no
    maximize, float32 CPU parameters.
    """

    def __init__(self, opt: torch.optim.Adam) -> None:
        self.opt = opt
        self.bind()

    def bind(self) -> None:
        """(Re)build the lists of parameters and state tensors, creating Adam's state where missing."""
        if len(self.opt.param_groups) != 1:
            raise ValueError("FusedAdam supports exactly one param group")
        group = self.opt.param_groups[0]
        if group.get("weight_decay", 0) != 0 or group.get("amsgrad") or group.get("maximize"):
            raise ValueError("FusedAdam supports weight_decay=0, amsgrad=False, maximize=False only")
        self.group = group
        self.params: list[torch.Tensor] = list(group["params"])
        self.exp_avgs: list[torch.Tensor] = []
        self.exp_avg_sqs: list[torch.Tensor] = []
        step_values: list[float] = []
        for p in self.params:
            state = self.opt.state[p]
            if len(state) == 0:  # what torch.optim.Adam._init_group creates on the first step
                state["step"] = torch.tensor(0.0, dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            step_values.append(float(state["step"]))
            for key in ("exp_avg", "exp_avg_sq"):
                t = state[key]
                if t.dtype != p.dtype or t.device != p.device or t.shape != p.shape or not t.is_contiguous():
                    state[key] = t.to(dtype=p.dtype, device=p.device).contiguous().reshape(p.shape)
            self.exp_avgs.append(state["exp_avg"])
            self.exp_avg_sqs.append(state["exp_avg_sq"])
        # Adam keeps one float32 0-d "step" tensor per parameter; here they are 0-d views of one vector,
        # so the per-step increment is a single op (a list-wide add on 0-d tensors costs ~5x more).
        self.step_buffer = torch.tensor(step_values, dtype=torch.float32)
        self.steps: list[torch.Tensor] = list(self.step_buffer.unbind())
        for p, step in zip(self.params, self.steps):
            self.opt.state[p]["step"] = step

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor]) -> None:
        """One Adam step with these gradients (one per parameter, in ``opt``'s order)."""
        g = self.group
        beta1, beta2 = g["betas"]
        self.step_buffer.add_(1.0)
        torch._fused_adam_(self.params, list(grads), self.exp_avgs, self.exp_avg_sqs, [], self.steps,
                           lr=float(g["lr"]), beta1=float(beta1), beta2=float(beta2), weight_decay=0.0,
                           eps=float(g["eps"]), amsgrad=False, maximize=False)


class GradStep:
    """The learning step of one network: grads -> +L2 on weights -> per-parameter clip -> Adam.

    ``module``'s parameters in ``parameters()`` order; biases are the parameters whose name ends in
    "bias" (MATLAB ``BiasL2Factor = 0``), everything else gets ``l2 * w``.
    """

    def __init__(self, module: nn.Module, opt: torch.optim.Adam, l2: float, threshold: float) -> None:
        named = list(module.named_parameters())
        self.params = [p for _, p in named]
        self.weight_idx = [i for i, (n, _) in enumerate(named) if not n.endswith("bias")]
        self.weights = [self.params[i] for i in self.weight_idx]
        self.l2 = float(l2)
        self.threshold = float(threshold)
        self.adam = FusedAdam(opt)
        if [id(p) for p in self.adam.params] != [id(p) for p in self.params]:
            raise ValueError("the optimiser must hold exactly the module's parameters, in order")

    def __call__(self, loss: torch.Tensor) -> None:
        grads = torch.autograd.grad(loss, self.params)
        with torch.no_grad():
            l2_and_clip_(grads, self.weight_idx, self.weights, self.l2, self.threshold)
            self.adam.step(grads)


def linear_layers(seq: nn.Sequential) -> list[tuple[torch.Tensor, torch.Tensor, bool]]:
    """(weight, bias, relu_after) for an ``nn.Sequential`` of ``nn.Linear`` and ``nn.ReLU`` modules."""
    mods = list(seq)
    out: list[tuple[torch.Tensor, torch.Tensor, bool]] = []
    for i, m in enumerate(mods):
        if isinstance(m, nn.Linear):
            relu = i + 1 < len(mods) and isinstance(mods[i + 1], nn.ReLU)
            out.append((m.weight, m.bias, relu))
        elif not isinstance(m, nn.ReLU):
            raise TypeError(f"linear_layers: unsupported module {type(m).__name__}")
        elif i == 0 or not isinstance(mods[i - 1], nn.Linear):
            raise TypeError("linear_layers: a ReLU must follow a Linear")
    return out


def linear_stack(layers: Sequence[tuple[torch.Tensor, torch.Tensor, bool]], x: torch.Tensor) -> torch.Tensor:
    """The forward of the ``nn.Sequential`` that :func:`linear_layers` read, bit-identical to it."""
    for w, b, relu in layers:
        x = F.linear(x, w, b)
        if relu:
            x = torch.relu_(x)
    return x
