"""Gradient thresholding with MATLAB's ``GradientThresholdMethod="l2norm"`` semantics (Sect. 4).

MATLAB offers two norm-based methods:

* ``"l2norm"`` (the paper's choice): *each learnable parameter* (every weight matrix and every bias
  vector, separately) whose gradient has an L2 norm above the threshold is rescaled so its norm equals
  the threshold. This is :func:`clip_grad_per_parameter_`.
* ``"global-l2norm"``: all gradients are rescaled together by one factor so that the norm of their
  concatenation equals the threshold. This is ``torch.nn.utils.clip_grad_norm_``; do *not* use it here.
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence

import torch

_ONE = torch.ones(())


@torch.no_grad()
def clip_grad_per_parameter_(params: Iterable[torch.nn.Parameter], threshold: float) -> torch.Tensor:
    """Rescale, in place, every parameter's gradient on its own to L2 norm ``<= threshold``.

    This is MATLAB's "l2norm" gradient-threshold method (per learnable parameter), in contrast with
    ``torch.nn.utils.clip_grad_norm_`` (MATLAB's "global-l2norm", one factor for all parameters).
    Gradients already within the threshold are left untouched. Parameters without a gradient are skipped.

    Returns the gradient norms *before* clipping (a 1-D tensor, one entry per parameter with a gradient),
    for logging.
    """
    if threshold <= 0:
        raise ValueError(f"gradient threshold must be > 0, got {threshold!r}")
    norms = []
    for p in params:
        if p.grad is None:
            continue
        norm = torch.linalg.vector_norm(p.grad)
        scale = torch.where(norm > threshold, threshold / norm, torch.ones_like(norm))
        p.grad.mul_(scale)
        norms.append(norm)
    return torch.stack(norms) if norms else torch.zeros(0)


@torch.no_grad()
def add_l2_to_grads_(module: torch.nn.Module, factor: float) -> None:
    """Add MATLAB's L2 regularisation gradient ``factor * w`` to every *weight* (not bias) gradient.

    MATLAB's effective L2 factor is ``L2RegularizationFactor * WeightL2Factor`` (default 1) for weights and
    ``L2RegularizationFactor * BiasL2Factor`` (default 0) for biases, added to the gradient before the
    gradient threshold is applied; so call this before :func:`clip_grad_per_parameter_`. Registered
    buffers (action bounds) are not parameters and are never touched.
    """
    if factor == 0:
        return
    for name, p in module.named_parameters():
        if p.grad is not None and not name.endswith("bias"):
            p.grad.add_(p, alpha=factor)


@torch.no_grad()
def clip_grads_per_parameter_(grads: Sequence[torch.Tensor], threshold: float) -> torch.Tensor:
    """:func:`clip_grad_per_parameter_` on a list of gradient tensors, as list-wide ``torch._foreach_*`` ops.

    Same rule: every tensor whose L2 norm exceeds ``threshold`` is scaled by ``threshold / norm``, the
    others by exactly 1 (``fmin`` also maps a NaN ratio, i.e. a NaN norm, to 1, as the ``where`` above
    does). Returns the norms before clipping, one per tensor (a 1-D tensor).
    """
    norms = torch.stack(torch._foreach_norm(grads))
    torch._foreach_mul_(grads, torch.fmin(threshold / norms, _ONE).unbind())
    return norms


@torch.no_grad()
def l2_and_clip_(grads: Sequence[torch.Tensor], weight_idx: Sequence[int], weights: Sequence[torch.Tensor],
                 factor: float, threshold: float) -> torch.Tensor:
    """MATLAB's gradient pipeline on a list of gradients: ``g += factor * w`` for the weights, then clip.

    ``grads[i]`` for ``i`` in ``weight_idx`` are the weight gradients, ``weights`` the matching weights
    (biases get no L2, ``BiasL2Factor = 0``); then :func:`clip_grads_per_parameter_` at ``threshold``.
    """
    if threshold <= 0:
        raise ValueError(f"gradient threshold must be > 0, got {threshold!r}")
    if factor != 0 and weight_idx:
        torch._foreach_add_([grads[i] for i in weight_idx], list(weights), alpha=factor)
    return clip_grads_per_parameter_(grads, threshold)



@torch.no_grad()
def clip_grads_where_needed_(grads: Sequence[torch.Tensor], threshold: float) -> torch.Tensor:
    """:func:`clip_grads_per_parameter_` touching only the tensors that need it.

    The norms are read back (one small copy, this is CPU) and only a tensor whose norm exceeds
    ``threshold`` is scaled, by ``threshold / norm``; the others (and a NaN norm, which is not above the
    threshold) are left as they are, which is the same as scaling them by 1. Returns the norms before
    clipping, one per tensor (a 1-D tensor).
    """
    if threshold <= 0:
        raise ValueError(f"gradient threshold must be > 0, got {threshold!r}")
    return clip_where_needed_no_grad_(grads, threshold)


def clip_where_needed_no_grad_(grads: Sequence[torch.Tensor], threshold: float) -> torch.Tensor:
    """:func:`clip_grads_where_needed_` for a caller already under ``torch.no_grad()`` with a checked
    threshold (the updates' hot path: entering ``no_grad`` costs microseconds)."""
    norms = torch.stack(torch._foreach_norm(grads))
    for g, n in zip(grads, norms.tolist()):
        if n > threshold:
            g.mul_(threshold / n)
    return norms
