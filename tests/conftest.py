"""Fixtures shared by several test modules."""
from __future__ import annotations

import pytest
import torch


@pytest.fixture
def one_torch_thread():
    """Single-threaded torch, restored afterwards: on a small shared CPU extra intra-op threads make the
    tiny matmuls of these nets many times slower (oversubscription), and the trainer and workers act
    single-threaded too. Modules opt in with ``pytestmark = pytest.mark.usefixtures("one_torch_thread")``."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
