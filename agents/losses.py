"""Loss terms written once, for every update that uses them."""
from __future__ import annotations

import torch


def imitation_loss(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. 5 with pi* known: the batch mean of |pi*(S) - pi_theta(S)|^2 (rows are samples; any one action unit),
    each row's term times ``weights`` if given (``agents.imitation.clearance_weights``).

    Behaviour cloning (``agents.imitation.behaviour_clone``), the TD3+BC term of DDPG fine-tuning (A17) and
    the reference update (``agents.reference_update``) all minimise it."""
    per_row = torch.sum((pred - target) ** 2, dim=1)
    return torch.mean(per_row if weights is None else weights * per_row)
