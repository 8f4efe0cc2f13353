"""Gradient thresholding with MATLAB's ``GradientThresholdMethod="l2norm"`` semantics (Sect. 4).

MATLAB offers two norm-based methods:

* ``"l2norm"`` (the paper's choice): *each learnable parameter* (every weight matrix and every bias
  vector, separately) whose gradient has an L2 norm above the threshold is rescaled so its norm equals
  the threshold. This is :func:`clip_grad_per_parameter_`.
* ``"global-l2norm"``: all gradients are rescaled together by one factor so that the norm of their
  concatenation equals the threshold. This is ``torch.nn.utils.clip_grad_norm_``; do *not* use it here.
"""
from __future__ import annotations

from collections.abc import Iterable

import torch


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
