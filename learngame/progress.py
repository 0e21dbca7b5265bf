"""Lines that keep a long start-up from looking hung (stdlib only: importable before torch).

:func:`say` prints ``learngame: ...`` on stderr and records when; :func:`quiet_guard` wraps a block (imports,
set-up, a first numba compile) and prints ``... still <what> (N s)`` whenever nothing was said for
:data:`HEARTBEAT_S` seconds. The numba compile watcher (:mod:`learngame.experts.warmup`) uses the same clock,
so the two never speak over each other.
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

HEARTBEAT_S = 5.0
"""Longest silence while a guarded block runs."""
POLL_S = 1.0
"""How often a heartbeat thread looks at the clock."""

_last_said = [time.monotonic()]
"""When a line was last printed through :func:`say` (or :func:`mark`)."""


def mark() -> None:
    """Record that a line was just printed (by whoever printed it)."""
    _last_said[0] = time.monotonic()


def silent_for() -> float:
    return time.monotonic() - _last_said[0]


def say(msg: str) -> None:
    print(f"learngame: {msg}", file=sys.stderr, flush=True)
    mark()


@contextmanager
def quiet_guard(what: str, emit: Callable[[str], None] = say) -> Iterator[None]:
    """While the block runs, print ``... still <what> (N s)`` whenever nothing was said for :data:`HEARTBEAT_S`."""
    stop = threading.Event()
    mark()
    t0 = _last_said[0]

    def beat() -> None:
        while not stop.wait(POLL_S):
            if silent_for() >= HEARTBEAT_S:
                emit(f"  ... still {what} ({time.monotonic() - t0:.0f} s)")
                mark()

    thread = threading.Thread(target=beat, name="learngame-heartbeat", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
