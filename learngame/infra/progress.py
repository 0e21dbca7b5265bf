"""Lines that keep a long start-up from looking hung (stdlib only: importable before torch).

:func:`say` prints ``learngame: ...`` on stderr and records when; :func:`quiet_guard` wraps a block (imports,
set-up, a first numba compile) and prints ``... still <what> (N s)`` whenever nothing was said for
:data:`HEARTBEAT_S` seconds. The numba compile watcher (:mod:`learngame.strategies.warmup`) uses the same clock,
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
_lock = threading.RLock()
"""Held while a heartbeat decides and prints: two heartbeats never print over each other."""
_busy = [0]
"""Reporters that print their own heartbeats now (a numba compile): the guard stays quiet meanwhile."""


@contextmanager
def reporting() -> Iterator[None]:
    """Mark a stretch in which another reporter keeps the user informed (the guards stay quiet)."""
    with _lock:
        _busy[0] += 1
    try:
        yield
    finally:
        with _lock:
            _busy[0] -= 1


def beat_if_quiet(emit: Callable[[str], None], text: Callable[[], str], guard: bool = False) -> bool:
    """Print ``text()`` through ``emit`` if nothing was said for :data:`HEARTBEAT_S` (a ``guard`` also waits while
    another reporter is busy); returns whether it printed."""
    with _lock:
        if silent_for() < HEARTBEAT_S or (guard and _busy[0]):
            return False
        emit(text())
        mark()
        return True


def mark() -> None:
    """Record that a line was just printed (by whoever printed it)."""
    _last_said[0] = time.monotonic()


def silent_for() -> float:
    return time.monotonic() - _last_said[0]


def say(msg: str) -> None:
    with _lock:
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
            beat_if_quiet(emit, lambda: f"  ... still {what} ({time.monotonic() - t0:.0f} s)", guard=True)

    thread = threading.Thread(target=beat, name="learngame-heartbeat", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()


def resolve_progress(flag: bool | None, configured: bool = True) -> bool:
    """Whether a command draws progress bars: the one rule of every ``--progress`` / ``--no-progress``.

    The flag wins when given; otherwise the config's ``progress`` key (``configured``; commands without one
    pass ``True``) decides, and bars appear only on a terminal (stderr redirected to a log gets none).
    """
    if flag is not None:
        return bool(flag)
    return bool(configured) and sys.stderr.isatty()
