"""Compile the RHC experts' numba solvers once per install, and say so while it happens.

The CPU backend of the experts (:mod:`learngame.experts.numba_backend`) is numba-compiled on first use and cached next to the sources (``cache=True``). On a fresh clone that first
compile takes minutes (:data:`COMPILE_ESTIMATE_S`); later processes load the cache in about a second. So that
a first run never looks hung:

- :func:`watch_compiles` installs a numba event listener: when numba starts compiling (a cache miss; loading
  from the cache is silent) it prints what is happening at once, then a progress line at most every
  :data:`learngame.infra.progress.HEARTBEAT_S` seconds (functions compiled so far, the one being compiled) until it is done;
- :func:`ensure_compiled` plays one decision of each expert game (P_r against E_d, then P_o against E_o) on a
  tiny scenario, one stage after the other, so the compile happens at a known point, before a command's real
  work, with a line per stage. The strategy registry calls it the first time it builds a numba-backed
  expert in a process; ``learngame compile`` calls it up front (e.g. right after ``pip install``).

It drives the experts only through the public strategy interface, so it does not depend on which compiled
functions exist inside the solvers.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

from learngame.infra import progress
from learngame.infra.progress import quiet_guard  # noqa: F401 - quiet_guard is re-exported
from learngame.infra.progress import say as _say

COMPILE_ESTIMATE_S = 120
"""CPU seconds of the first compile: :func:`ensure_compiled` on an empty cache took 118 s of user CPU (123
functions; 259 s before numba's callees stopped being specialised on literal arguments), measured on the 2-core
development machine at load ~7; the "~N" printed."""
BEAT_POLL_S = 1.0
"""How often the heartbeat thread looks at the clock."""

_done = False
_watching = False


class _CompileWatch:
    """numba ``numba:compile`` listener: an announcement at the first compile, heartbeats while compiling."""

    def __init__(self, say: Callable[[str], None], hint: bool = True) -> None:
        self.say = say
        self.hint = hint
        self.depth = 0
        self.functions = 0
        self.current = ""
        self.started: float | None = None
        self.announced = False
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def event(self, event) -> None:  # noqa: ANN001 - numba's Event
        disp = (event.data or {}).get("dispatcher")
        name = getattr(getattr(disp, "py_func", None), "__qualname__", "?")
        module = getattr(getattr(disp, "py_func", None), "__module__", "") or ""
        if event.is_start:
            with self.lock:
                self.depth += 1
                self.current = f"{module.rsplit('.', 1)[-1]}.{name}"
                if self.depth == 1 and self.started is None:
                    self.started = time.monotonic()
                    if not self.announced:
                        self.announced = True
                        progress.mark()
                        self.say(f"compiling the RHC solvers (numba), once per install: ~{COMPILE_ESTIMATE_S // 60} min "
                                 "of CPU time (longer on a busy machine); later runs load them from the cache in seconds"
                                 + (" (`learngame compile` does this up front)" if self.hint else ""))
                    self._start_heartbeat()
        elif event.is_end:
            with self.lock:
                self.depth = max(0, self.depth - 1)
                self.functions += 1
                if self.depth == 0 and self.started is not None:
                    self._stop_heartbeat()
                    self.started = None

    def _start_heartbeat(self) -> None:
        self._busy = progress.reporting()
        self._busy.__enter__()  # the start-up guard stays quiet while this one reports
        self.stop.clear()
        self.thread = threading.Thread(target=self._beat, name="learngame-compile-heartbeat", daemon=True)
        self.thread.start()

    def _stop_heartbeat(self) -> None:
        self.stop.set()
        self._busy.__exit__(None, None, None)

    def _beat(self) -> None:
        t0 = time.monotonic()
        while not self.stop.wait(BEAT_POLL_S):
            with self.lock:
                progress.beat_if_quiet(self.say, lambda: f"  ... compiling ({time.monotonic() - t0:.0f} s, "
                                       f"{self.functions} functions done; now {self.current})")


_WATCH: _CompileWatch | None = None


def watch_compiles(say: Callable[[str], None] = _say, hint: bool = True) -> None:
    """Install the compile listener in this process (once); a no-op without numba."""
    global _watching, _WATCH
    if _watching:
        return
    _watching = True
    try:
        from numba.core import event
    except ImportError:  # numba missing: the torch backend serves, nothing compiles
        return
    _WATCH = _CompileWatch(say, hint)

    class _Listener(event.Listener):  # numba checks the type
        def on_start(self, ev) -> None:  # noqa: ANN001
            _WATCH.event(ev)

        def on_end(self, ev) -> None:  # noqa: ANN001
            _WATCH.event(ev)

    event.register("numba:compile", _Listener())


def _stage_games() -> list[tuple[str, dict]]:
    """(label, how to play it): one decision of each game family on a tiny scenario."""
    return [
        ("P_r (Q=1) vs E_d: the desensitized pursuer's and the deceptive evader's solvers",
         {"Q": 1.0, "pursuer": "rhc", "evader": "deceptive"}),
        ("P_o vs E_o: the Gauss-Seidel game", {"Q": 0.0, "pursuer": "rhc", "evader": "rhc"}),
    ]


def _play(stage: dict) -> None:
    import torch

    from learngame.game.config import ScenarioConfig
    from learngame.game.scenario import scenario_params
    from learngame.simulate import simulate
    from learngame.strategies.registry import make_strategy

    sc = ScenarioConfig(Q=stage["Q"], t_max=0.2)  # two decisions of the default (Fig. DOC_colli) scene
    params = scenario_params(sc, 1, "cpu", torch.float64)
    p = make_strategy("pursuer", stage["pursuer"], {}, sc, "cpu")
    e = make_strategy("evader", stage["evader"], {}, sc, "cpu")
    simulate(params, p, e)


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def ensure_compiled(say: Callable[[str], None] = _say, verbose: bool = False) -> float | None:
    """Compile (or load from the cache) the experts' numba solvers now, once per process.

    Prints nothing when everything comes from the cache (unless ``verbose``); when numba compiles, the
    listener of :func:`watch_compiles` announces it at once and this adds a line per stage. Returns the
    seconds it took (``None`` if it had already run in this process or numba is missing).
    """
    global _done
    if _done:
        return None
    _done = True
    if not numba_available():
        if verbose:
            say("numba is not installed: the experts use their torch backend (nothing to compile)")
        return None
    watch_compiles(say, hint=not verbose)
    before = _WATCH.functions if _WATCH is not None else 0
    stages = _stage_games()
    t0 = time.perf_counter()
    for i, (label, stage) in enumerate(stages, 1):
        t1 = time.perf_counter()
        if verbose:
            say(f"[{i}/{len(stages)}] {label} ...")
        _play(stage)
        compiled = _WATCH is not None and _WATCH.functions > before
        if verbose or compiled:
            say(f"[{i}/{len(stages)}] {label}: done in {time.perf_counter() - t1:.1f} s")
    total = time.perf_counter() - t0
    n = (_WATCH.functions - before) if _WATCH is not None else 0
    if n:
        say(f"compiled {n} numba functions in {total:.0f} s; cached for the next runs")
    elif verbose:
        say(f"the RHC solvers were already compiled (loaded from numba's cache in {total:.1f} s)")
    return total
