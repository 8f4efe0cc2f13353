"""Hand-written backward passes of the update's Linear/ReLU/tanh stacks (gradients of eq. 2 and eq. 4).

The nets of Sect. 2.2.2 are tiny (~37k parameters, batch 64): on a CPU, building and walking an autograd
graph costs more than the matmuls it schedules. The updates of :mod:`agents.ddpg` and :mod:`agents.dqn`
therefore keep the activations of their forwards and compute the parameter gradients with explicit
matrix products, written straight into a preallocated gradient buffer laid out like the flat parameter
buffer of :func:`agents.fused.flatten_parameters_`. The math is the chain rule of the same losses; only
the order of float32 additions inside the products can differ from autograd's (results agree to float32
rounding, see ``tests/test_fast_update.py``). For a layer ``y = x W^T + b`` with upstream gradient ``g``:

* ``dL/dW = g^T x``, ``dL/db = sum_batch g``, ``dL/dx = g W``;
* through a ReLU (kept as its output ``r``): ``g * (r > 0)`` (``aten.threshold_backward``, one op);
* through ``t = tanh(u)``: ``g * (1 - t^2)`` (``aten.tanh_backward``, one op).

Everything here runs under ``torch.no_grad()`` (the callers' job) and never touches ``.grad``.
"""
from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional as F

Layer = tuple[torch.Tensor, torch.Tensor, bool]  # (weight, bias, relu_after) of agents.fused.linear_layers

_threshold_backward = torch.ops.aten.threshold_backward
tanh_backward = torch.ops.aten.tanh_backward


class FlatGrads:
    """One gradient buffer per network: a flat tensor plus one view per parameter (``parameters()`` order).

    ``views`` is the list :class:`agents.fused.GradStep.apply` takes; :meth:`of` finds the view of a
    given parameter (so a layer list from :func:`agents.fused.linear_layers` can be paired with its
    gradient slots). Every slot is fully overwritten by each backward, so the buffer is never zeroed.
    """

    def __init__(self, module: nn.Module) -> None:
        params = list(module.parameters())
        self.flat = torch.zeros(sum(p.numel() for p in params), dtype=params[0].dtype)
        self.views: list[torch.Tensor] = []
        self._by_id: dict[int, torch.Tensor] = {}
        offset = 0
        for p in params:
            view = self.flat[offset:offset + p.numel()].view_as(p)
            self.views.append(view)
            self._by_id[id(p)] = view
            offset += p.numel()

    def of(self, p: torch.Tensor) -> torch.Tensor:
        return self._by_id[id(p)]

    def for_layers(self, layers: Sequence[Layer]) -> list[tuple[torch.Tensor, torch.Tensor]]:
        """The (weight-gradient, bias-gradient) slots of each layer."""
        return [(self.of(w), self.of(b)) for w, b, _ in layers]


def stack_forward(layers: Sequence[Layer], x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """:func:`agents.fused.linear_stack` (same ops, same values) that also returns each layer's input.

    The input of layer i > 0 is the (in-place) ReLU output of layer i - 1 where there is one, which is all
    its backward needs.
    """
    inputs = []
    for w, b, relu in layers:
        inputs.append(x)
        x = F.linear(x, w, b)
        if relu:
            x = torch.relu_(x)
    return x, inputs


def linear_backward(x: torch.Tensor, g: torch.Tensor, gw: torch.Tensor, gb: torch.Tensor,
                    w: torch.Tensor | None = None, l2: float = 0.0) -> None:
    """Parameter gradients of ``y = x W^T + b`` for upstream ``g`` (B, out): ``gw = g^T x``, ``gb = sum g``.

    With ``w`` and ``l2 > 0``, MATLAB's L2 term on the weight (never the bias) is folded into the same
    product: ``gw = g^T x + l2 * W`` (one ``addmm``), the regularised gradient that is then clipped.
    """
    if l2 and w is not None:
        torch.addmm(w, g.t(), x, beta=l2, out=gw)
    else:
        torch.mm(g.t(), x, out=gw)
    torch.sum(g, 0, out=gb)


def relu_backward(g: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    """``g * (r > 0)`` for a ReLU whose output is ``r`` (``g`` may broadcast against ``r``)."""
    return _threshold_backward(g, r, 0)


def stack_backward(layers: Sequence[Layer], inputs: Sequence[torch.Tensor], g: torch.Tensor,
                   grads: Sequence[tuple[torch.Tensor, torch.Tensor]], l2: float = 0.0) -> None:
    """Backward of :func:`stack_forward` from ``g = dL/d(output)``, parameter gradients into ``grads``
    (weights with ``+ l2 * W``, see :func:`linear_backward`).

    The gradient with respect to the stack's input is not formed (nothing upstream learns).
    """
    for i in range(len(layers) - 1, -1, -1):
        w = layers[i][0]
        gw, gb = grads[i]
        linear_backward(inputs[i], g, gw, gb, w, l2)
        if i > 0:
            g = g.mm(w)
            if layers[i - 1][2]:
                g = relu_backward(g, inputs[i])

_ONE = torch.ones(())
_MEAN = 1  # torch's Reduction::Mean


def mse_loss_backward(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``d mean((q - y)^2) / dq = 2 (q - y) / K`` (the gradient of eq. 2's loss), one op."""
    return torch.ops.aten.mse_loss_backward(_ONE, q, y, _MEAN)
