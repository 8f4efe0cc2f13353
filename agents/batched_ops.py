"""Linear/ReLU stacks of K seeds at once: :func:`agents.fused.linear_stack` and the backward passes of
:mod:`agents.manual_grad` with a leading seed axis, each product one ``torch.baddbmm`` / ``torch.bmm``
(:mod:`agents.seed_batch`, Sect. 2.2.2's nets for several seeds in one process)."""
from __future__ import annotations

from collections.abc import Sequence

import torch

from agents.manual_grad import relu_backward

# ---- batched Linear/ReLU stacks (agents.fused.linear_stack / agents.manual_grad, with a seed axis) -------
_ZERO = torch.zeros(1)


def bgemm(a: torch.Tensor, b: torch.Tensor, c: torch.Tensor | None = None, *, beta: float = 1.0, alpha: float = 1.0,
          out: torch.Tensor | None = None) -> torch.Tensor:
    """``beta c + alpha a @ b`` for K seeds: a (K, m, k), b (K, k, n), c broadcasting to (K, m, n).

    One ``baddbmm``/``bmm``, except for a product with one row or one column (the critic's one-unit output,
    a one-dimensional action, a single observation): the solo ``addmm`` runs that as a matrix-vector product
    and rounds differently from a batched gemm, so then it is the solo op once per seed (K small ops), which
    keeps every seed bit-identical to its solo run.
    """
    if a.shape[1] > 1 and b.shape[2] > 1:
        if c is None:
            r = torch.bmm(a, b, out=out)
        else:
            r = torch.baddbmm(c, a, b, beta=beta, out=out)
        return r if alpha == 1.0 else r.mul_(alpha)
    if c is None:
        c, beta = _ZERO.expand(a.shape[0], 1, 1), 0.0
    if out is None:  # (also under autograd, which refuses out=)
        return torch.stack([torch.addmm(c[k], a[k], b[k], beta=beta, alpha=alpha) for k in range(a.shape[0])])
    for k in range(a.shape[0]):
        torch.addmm(c[k], a[k], b[k], beta=beta, alpha=alpha, out=out[k])
    return out


def blinear(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``F.linear`` for K seeds: x (K, B, in), w (K, out, in), b (K, out) -> (K, B, out)."""
    return bgemm(x, w.transpose(1, 2), b.unsqueeze(1))


def bstack_forward(layers: Sequence[tuple[torch.Tensor, torch.Tensor, bool]], x: torch.Tensor
                   ) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """:func:`agents.manual_grad.stack_forward` for K seeds: output and each layer's input."""
    inputs = []
    for w, b, relu in layers:
        inputs.append(x)
        x = blinear(x, w, b)
        if relu:
            x = torch.relu_(x)
    return x, inputs


def bstack(layers: Sequence[tuple[torch.Tensor, torch.Tensor, bool]], x: torch.Tensor) -> torch.Tensor:
    return bstack_forward(layers, x)[0]


def blinear_backward(x: torch.Tensor, g: torch.Tensor, gw: torch.Tensor, gb: torch.Tensor, w: torch.Tensor,
                     l2: float) -> None:
    """:func:`agents.manual_grad.linear_backward` for K seeds: ``gw = g^T x + l2 W``, ``gb = sum g``."""
    if l2:
        bgemm(g.transpose(1, 2), x, w, beta=l2, out=gw)
    else:
        bgemm(g.transpose(1, 2), x, out=gw)
    torch.sum(g, 1, out=gb)


def bstack_backward(layers: Sequence[tuple[torch.Tensor, torch.Tensor, bool]], inputs: Sequence[torch.Tensor],
                    g: torch.Tensor, grads: Sequence[tuple[torch.Tensor, torch.Tensor]], l2: float) -> None:
    """:func:`agents.manual_grad.stack_backward` for K seeds."""
    for i in range(len(layers) - 1, -1, -1):
        w = layers[i][0]
        blinear_backward(inputs[i], g, grads[i][0], grads[i][1], w, l2)
        if i > 0:
            g = bgemm(g, w)
            if layers[i - 1][2]:
                g = relu_backward(g, inputs[i])
