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
  update; given the flat parameter buffer, the moments are views of two flat buffers too and the step is
  one call on flat tensors;
* :class:`GradStep` is one network's L2 + clipping + Adam, for autograd's gradients (:meth:`GradStep.__call__`)
  or for the flat gradient buffer of :mod:`agents.manual_grad` (:meth:`GradStep.apply_flat`);
* :func:`linear_stack` is the functional ``nn.Sequential(Linear, ReLU, ..., Linear)`` forward on the
  same parameter objects (``F.linear`` as ``nn.Linear`` calls it; in-place ReLU on fresh outputs), which
  skips ``nn.Module.__call__``; results are bit-identical to the module forward.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

from agents.clipping import clip_where_needed_no_grad_, l2_and_clip_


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

    With ``flat`` (the buffer of :func:`flatten_parameters_` holding exactly the optimiser's parameters,
    in order), the moment tensors in ``opt.state`` are made views of two flat buffers laid out the same
    way, and :meth:`step_flat` updates everything as one tensor (elementwise the same arithmetic).
    """

    def __init__(self, opt: torch.optim.Adam, flat: torch.Tensor | None = None) -> None:
        self.opt = opt
        self.flat = flat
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
        flat = self.flat if self.flat is not None and _is_flat_list(self.params, self.flat) else None
        flat_m = flat_v = None
        if flat is not None:
            flat_m, flat_v = torch.zeros_like(flat), torch.zeros_like(flat)
        self.exp_avgs: list[torch.Tensor] = []
        self.exp_avg_sqs: list[torch.Tensor] = []
        step_values: list[float] = []
        offset = 0
        for p in self.params:
            state = self.opt.state[p]
            if len(state) == 0:  # what torch.optim.Adam._init_group creates on the first step
                state["step"] = torch.tensor(0.0, dtype=torch.float32)
                state["exp_avg"] = torch.zeros_like(p, memory_format=torch.preserve_format)
                state["exp_avg_sq"] = torch.zeros_like(p, memory_format=torch.preserve_format)
            step_values.append(float(state["step"]))
            for key, buf in (("exp_avg", flat_m), ("exp_avg_sq", flat_v)):
                t = state[key]
                if buf is not None:  # re-home into the flat moment buffer (values unchanged)
                    view = buf[offset:offset + p.numel()].view_as(p)
                    view.copy_(t.reshape(p.shape))
                    state[key] = view
                elif t.dtype != p.dtype or t.device != p.device or t.shape != p.shape or not t.is_contiguous():
                    state[key] = t.to(dtype=p.dtype, device=p.device).contiguous().reshape(p.shape)
            self.exp_avgs.append(state["exp_avg"])
            self.exp_avg_sqs.append(state["exp_avg_sq"])
            offset += p.numel()
        # Adam keeps one float32 0-d "step" tensor per parameter; here they are 0-d views of one vector,
        # so the per-step increment is a single op (a list-wide add on 0-d tensors costs ~5x more).
        self.step_buffer = torch.tensor(step_values, dtype=torch.float32)
        self.steps: list[torch.Tensor] = list(self.step_buffer.unbind())
        for p, step in zip(self.params, self.steps):
            self.opt.state[p]["step"] = step
        # One flat step needs one step count for all parameters (always so unless a state was edited).
        self._flat = (flat, flat_m, flat_v) if flat is not None and len(set(step_values)) <= 1 else None

    def _kwargs(self) -> dict:
        g = self.group
        beta1, beta2 = g["betas"]
        return dict(lr=float(g["lr"]), beta1=float(beta1), beta2=float(beta2), weight_decay=0.0,
                    eps=float(g["eps"]), amsgrad=False, maximize=False)

    @torch.no_grad()
    def step(self, grads: Sequence[torch.Tensor]) -> None:
        """One Adam step with these gradients (one per parameter, in ``opt``'s order)."""
        self.step_buffer.add_(1.0)
        torch._fused_adam_(self.params, list(grads), self.exp_avgs, self.exp_avg_sqs, [], self.steps,
                           **self._kwargs())

    def step_flat(self, flat_grad: torch.Tensor, grads: Sequence[torch.Tensor]) -> None:
        """:meth:`step` given the gradients also as one flat tensor (laid out like ``flat``); call it under
        ``torch.no_grad()``."""
        if self._flat is None:
            self.step(grads)
            return
        p, m, v = self._flat
        self.step_buffer.add_(1.0)
        torch._fused_adam_([p], [flat_grad], [m], [v], [], self.steps[:1], **self._kwargs())


def _is_flat_list(params: Sequence[torch.Tensor], flat: torch.Tensor) -> bool:
    ptr, offset = flat.untyped_storage().data_ptr(), flat.storage_offset()
    for p in params:
        if p.untyped_storage().data_ptr() != ptr or p.storage_offset() != offset or not p.is_contiguous():
            return False
        offset += p.numel()
    return offset == flat.storage_offset() + flat.numel() and bool(params)


class GradStep:
    """The learning step of one network: grads -> +L2 on weights -> per-parameter clip -> Adam.

    ``module``'s parameters in ``parameters()`` order; biases are the parameters whose name ends in
    "bias" (MATLAB ``BiasL2Factor = 0``), everything else gets ``l2 * w``. With ``flat`` (the module's
    :func:`flatten_parameters_` buffer), :meth:`apply_flat` runs Adam on whole flat tensors.
    """

    def __init__(self, module: nn.Module, opt: torch.optim.Adam, l2: float, threshold: float,
                 flat: torch.Tensor | None = None) -> None:
        named = list(module.named_parameters())
        self.params = [p for _, p in named]
        self.weight_idx = [i for i, (n, _) in enumerate(named) if not n.endswith("bias")]
        self.weights = [self.params[i] for i in self.weight_idx]
        self.l2 = float(l2)
        self.threshold = float(threshold)
        if not self.threshold > 0:
            raise ValueError(f"gradient threshold must be > 0, got {threshold!r}")
        self.adam = FusedAdam(opt, flat)
        if [id(p) for p in self.adam.params] != [id(p) for p in self.params]:
            raise ValueError("the optimiser must hold exactly the module's parameters, in order")

    def __call__(self, loss: torch.Tensor) -> None:
        """The step with the gradients of ``loss`` from autograd."""
        self.apply(torch.autograd.grad(loss, self.params))

    @torch.no_grad()
    def apply(self, grads: Sequence[torch.Tensor]) -> None:
        """The step with given gradients (one per parameter, in order; modified in place by L2 and clipping)."""
        l2_and_clip_(grads, self.weight_idx, self.weights, self.l2, self.threshold)
        self.adam.step(grads)

    def apply_flat(self, flat_grad: torch.Tensor, grads: Sequence[torch.Tensor]) -> None:
        """The step for gradients that already include the L2 term (``g = dL/dw + l2 * w`` for the weights,
        as :mod:`agents.manual_grad` computes them), held in one flat buffer laid out like the parameters
        (``grads`` its per-parameter views): clip, then one Adam call on the whole buffer. Call it under
        ``torch.no_grad()`` (the updates do; entering it here would cost more than the clipping)."""
        clip_where_needed_no_grad_(grads, self.threshold)
        self.adam.step_flat(flat_grad, grads)  # per-tensor Adam if the layout was not flat at bind()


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
