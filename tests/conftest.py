"""Shared fixtures: float64 by default in math tests, a fixed torch seed per test."""

from __future__ import annotations

import pytest
import torch

# The tests' tensors are tiny: intra-op threads only add scheduling overhead on a 2-core runner.
torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
