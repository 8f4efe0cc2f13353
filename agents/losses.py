"""Loss terms written once, for every update that uses them."""
from __future__ import annotations

import torch


def imitation_loss(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Eq. 5 with pi* known: the batch mean of |pi*(S) - pi_theta(S)|^2 (rows are samples; any one action unit).

    Behaviour cloning (``agents.imitation.behaviour_clone``), the TD3+BC term of DDPG fine-tuning (A17) and
    the reference update (``agents.reference_update``) all minimise it."""
    return torch.mean(torch.sum((pred - target) ** 2, dim=1))
