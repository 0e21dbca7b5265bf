"""Shared fixtures: float64 by default in math tests, a fixed torch seed per test."""

from __future__ import annotations

import pytest
import torch

# The tests' tensors are tiny: intra-op threads only add scheduling overhead on a 2-core runner.
torch.set_num_threads(1)


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under pytest-xdist (``-n 2``), compile the experts' numba kernels once in the controller before the workers
    start: otherwise every worker misses numba's cache on a fresh clone and compiles the same kernels at once."""
    if hasattr(session.config, "workerinput") or not session.config.getoption("numprocesses", default=None):
        return
    try:
        import numba  # noqa: F401
    except ImportError:
        return
    from learngame.strategies.warmup import ensure_compiled

    ensure_compiled(verbose=True)


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)
    yield
