"""Thread policy of the library's tiny-tensor loops (closed-loop simulation, the gymnasium views, experts).

A game step or an RHC decision works on tensors of a few hundred elements, hundreds of times per episode.
At that size torch's intra-op thread pool costs more than it saves: on a loaded 2-core machine a paper
case ran 10x slower with torch's default threads than with one (Fig. DOC_colli: 41.8 s vs 4.0 s). So the
library runs such loops inside :func:`small_tensor_threads`, which sets the intra-op thread count for the
duration of the call and restores the caller's setting afterwards. Nothing changes outside those calls: a
training script that wants 16 threads for its matrix products keeps them.

How many threads the loops use (first match wins):

1. an explicit ``with small_tensor_threads(n):`` around the call (nested library calls inherit it;
   ``small_tensor_threads(None)`` leaves torch's setting alone inside the block);
2. :func:`set_loop_threads` (``set_loop_threads(None)`` opts out for the whole process);
3. the environment variable ``LEARNGAME_THREADS``: a count, or ``off`` to leave torch alone;
4. if ``OMP_NUM_THREADS`` is set, torch's own setting is left alone (you asked for that many threads);
5. otherwise :data:`DEFAULT_LOOP_THREADS` (one).

torch's thread count is process-wide: a loop running under this policy in one Python thread also changes
it for matrix products running concurrently in another one (rare; opt out with ``LEARNGAME_THREADS=off``).
``torch`` is imported on first use, so importing this module stays cheap.
"""

from __future__ import annotations

import contextvars
import os
from collections.abc import Iterator
from contextlib import contextmanager

DEFAULT_LOOP_THREADS = 1
"""Intra-op threads of the library's tiny-tensor loops unless configured otherwise."""
ENV_VAR = "LEARNGAME_THREADS"
"""Environment variable read by :func:`loop_threads`: a positive count, or ``off``."""

_UNSET = object()
_configured: object = _UNSET  # set_loop_threads()
_override: contextvars.ContextVar[object] = contextvars.ContextVar("learngame_loop_threads", default=_UNSET)


def _check(n: int | None, what: str) -> int | None:
    if n is None:
        return None
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"{what}: expected a thread count >= 1 or None, got {n!r}")
    return n


def set_loop_threads(n: int | None) -> None:
    """Process-wide thread count of the library's loops; ``None`` opts out (torch's setting is left alone)."""
    global _configured
    _configured = _check(n, "set_loop_threads")


def reset_loop_threads() -> None:
    """Forget :func:`set_loop_threads`: back to ``LEARNGAME_THREADS`` / ``OMP_NUM_THREADS`` / the default."""
    global _configured
    _configured = _UNSET


def loop_threads() -> int | None:
    """The thread count the library's loops will use now (``None``: torch's current setting is kept)."""
    override = _override.get()
    if override is not _UNSET:
        return override  # type: ignore[return-value]
    if _configured is not _UNSET:
        return _configured  # type: ignore[return-value]
    env = os.environ.get(ENV_VAR, "").strip().lower()
    if env:
        if env in ("off", "none", "torch"):
            return None
        try:
            return _check(int(env), ENV_VAR)
        except ValueError:
            raise ValueError(f"{ENV_VAR}: expected a thread count >= 1 or 'off', got {env!r}") from None
    if os.environ.get("OMP_NUM_THREADS"):
        return None
    return DEFAULT_LOOP_THREADS


@contextmanager
def small_tensor_threads(n: int | None | object = _UNSET) -> Iterator[int | None]:
    """Run a block (or, as ``@small_tensor_threads()``, a function) with ``n`` intra-op threads, then restore.

    Without ``n`` the policy of :func:`loop_threads` applies; with ``n`` (a count, or ``None`` for "leave
    torch alone") it also becomes the policy of every library loop nested inside the block. Yields the
    thread count in force (``None`` when untouched). Cheap when nothing changes (one ``get_num_threads``).
    """
    token = None
    if n is _UNSET:
        n = loop_threads()
    else:
        n = _check(n, "small_tensor_threads")  # type: ignore[arg-type]
        token = _override.set(n)
    try:
        if n is None:
            yield None
            return
        import torch

        previous = torch.get_num_threads()
        if previous == n:
            yield n
            return
        torch.set_num_threads(n)
        try:
            yield n
        finally:
            torch.set_num_threads(previous)
    finally:
        if token is not None:
            _override.reset(token)


__all__ = [
    "DEFAULT_LOOP_THREADS",
    "ENV_VAR",
    "loop_threads",
    "reset_loop_threads",
    "set_loop_threads",
    "small_tensor_threads",
]
