"""Work bounds, checked before a command starts: too much memory or time is one line naming the key.

A typo such as ``--episodes 100000000``, ``monte_carlo.K=1000000``, ``pursuer.settings.N=1000``,
``policy.hidden=[100000000]`` or ``--grid 100000`` would otherwise run into the out-of-memory killer or run
for days without a word. Each command estimates, from its resolved config, the memory it will hold and the
time its expert decisions take, and refuses (:class:`ConfigError`, exit 2) when

- the memory estimate exceeds :data:`MEMORY_FRACTION` of the memory available now (``/proc/meminfo``), or
- the time estimate exceeds the limit of ``learngame --max-hours H`` (default :data:`DEFAULT_MAX_HOURS`;
  ``LEARNGAME_MAX_HOURS`` in the environment), or
- one expert decision would take longer than :data:`MAX_DECISION_S` (a horizon ``N`` in the hundreds: the run
  would show no progress for minutes; ``LEARNGAME_MAX_DECISION_S`` raises it).

The estimates are upper bounds built from costs measured on the development machine (constants below, with
where they come from); every game is assumed to run to ``t_max``. They are meant to catch orders of magnitude,
not to predict a run's wall time. ``LEARNGAME_MEMORY_BYTES`` overrides the available memory (tests).
"""

from __future__ import annotations

import math
import os
from typing import Any

from learngame.infra.config import ConfigError

MEMORY_FRACTION = 0.8
"""Share of the currently available memory a run may plan to use."""
DEFAULT_MAX_HOURS = 24.0
"""Longest estimated run accepted without ``--max-hours``."""
MAX_DECISION_S = 30.0
"""Longest estimated single expert decision accepted."""

# ---- measured costs (CPU, one thread, 2-core development machine, peak-RSS slopes) ------------------------
MARGIN = 1.5
"""Safety factor on the measured memory costs below."""
TRAJ_BYTES_PER_STEP = 600
"""simulate: bytes per (episode, step) of a run without RHC players (peak-RSS slope: 410-490 B, pure pursuit vs
flee, B = 256 and 1024)."""
TRAJ_BYTES_PER_STEP_PER_N = 150
"""... plus this per RHC player and horizon step (look-ahead paths and solver records: 3.4 kB per step at
N = 10 and 12.2 kB at N = 40 for two RHC players)."""
EVAL_BYTES_PER_GAME = 5000
"""evaluate: peak bytes per game held (results, scenarios, rollout state): peak-RSS slope 4.9 kB per game,
quick suite, K = 128 -> 512 (11520 -> 46080 games)."""
DATASET_BYTES_PER_DECISION = 1600
"""generate: bytes per recorded decision with the RHC experts' extras (1584 B on disk, 16 episodes)."""
DISTILL_BYTES_PER_SAMPLE = 600
"""distill: bytes per aggregated sample (features, target, ids; train/val and mirrored copies, resume copy)."""
GRID_BYTES_PER_POINT = 130
"""rcs-field: peak bytes per grid point per panel (peak-RSS slope 106-128 B at grid 1001 and 2001)."""
RHC_DECISION_S = 5.0e-3
"""One RHC expert decision (Gauss-Seidel game, one row) at the default horizon N = 10: a closed-loop step of
Fig. DOC_colli (two RHC players) took 10.5 ms at load 6."""
RHC_N_EXPONENT = 2.2
"""Growth of a decision's cost with the horizon N: the same step took 17 ms, 169 ms, 565 ms and 2.42 s at
N = 20, 40, 80, 160 (2.0-2.4 between the points), so N = 160 is over-estimated about 2x."""
CHEAP_DECISION_S = 2.0e-5
"""A baseline or learned decision per row (pure pursuit, flee, an MLP policy)."""


def available_memory() -> int:
    """Bytes of memory available now (``LEARNGAME_MEMORY_BYTES`` overrides; physical memory as a fallback)."""
    forced = os.environ.get("LEARNGAME_MEMORY_BYTES")
    if forced:
        return int(float(forced))
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 1 << 62


def max_seconds() -> float:
    raw = os.environ.get("LEARNGAME_MAX_HOURS")
    try:
        hours = float(raw) if raw else DEFAULT_MAX_HOURS
    except ValueError:
        raise ConfigError(f"LEARNGAME_MAX_HOURS: expected a number of hours, got {raw!r}") from None
    return hours * 3600.0


def fmt_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def fmt_seconds(s: float) -> str:
    for unit, size in (("years", 3.15e7), ("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.2g} s"


def require_memory(key: str, need: float, what: str) -> None:
    """ConfigError naming ``key`` if ``need`` bytes exceed :data:`MEMORY_FRACTION` of the available memory."""
    have = available_memory()
    if need > MEMORY_FRACTION * have:
        raise ConfigError(f"{key}: {what} needs about {fmt_bytes(need)} of memory, this machine has "
                          f"{fmt_bytes(have)} available; lower {key}")


def require_time(key: str, seconds: float, what: str) -> None:
    """ConfigError naming ``key`` if ``seconds`` exceed the ``--max-hours`` limit."""
    limit = max_seconds()
    if seconds > limit:
        raise ConfigError(f"{key}: {what} would take up to about {fmt_seconds(seconds)} (estimate), more than the "
                          f"{limit / 3600:g} h limit; lower {key}, or raise the limit with learngame --max-hours H")


def _horizon(settings: dict[str, Any]) -> int:
    n = settings.get("N", 10)
    return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else 10


def decision_seconds(spec: str, settings: dict[str, Any] | None) -> float:
    """Estimated seconds of one decision of strategy ``spec`` for one game (one row)."""
    from learngame.strategies.registry import NUMBA_EXPERTS

    base = spec.split(":", 1)[-1] if spec.startswith("informed:") else spec
    if base in NUMBA_EXPERTS:
        return RHC_DECISION_S * (_horizon(settings or {}) / 10.0) ** RHC_N_EXPONENT
    return CHEAP_DECISION_S


def steps_of(scenario: Any) -> int:
    """Steps of a game that runs to ``t_max``."""
    return max(1, math.ceil(scenario.t_max / scenario.dt - 1e-6))


def max_decision_seconds() -> float:
    raw = os.environ.get("LEARNGAME_MAX_DECISION_S")
    try:
        return float(raw) if raw else MAX_DECISION_S
    except ValueError:
        raise ConfigError(f"LEARNGAME_MAX_DECISION_S: expected seconds, got {raw!r}") from None


def check_players_time(games: float, steps: int, players: list[tuple[str, str, dict]], count_key: str,
                       what: str) -> None:
    """Time of ``games`` games of ``steps`` steps with these ``(key prefix, spec, settings)`` players; the key named
    is the horizon of the costliest expert when it is above the default, else ``count_key``. A single decision
    longer than :data:`MAX_DECISION_S` is refused too."""
    per = [(decision_seconds(spec, st), f"{k}.settings.N" if _horizon(st) != 10 else count_key)
           for k, spec, st in players]
    for (sec, key), (_, spec, st) in zip(per, players):
        if sec > max_decision_seconds():
            raise ConfigError(f"{key}: a horizon of {_horizon(st)} makes one {spec} decision take about "
                              f"{fmt_seconds(sec)} (estimate; {fmt_seconds(RHC_DECISION_S)} at the paper's N = 10), "
                              f"more than the {max_decision_seconds():g} s accepted; lower {key}")
    total = games * steps * sum(s for s, _ in per)
    key = max(per, key=lambda x: x[0])[1] if per else count_key
    require_time(key, total, what)


def check_simulate(cfg: Any, episodes: int, count_key: str = "--episodes") -> None:
    """``simulate`` (and each paper case): the recorded trajectory's memory and the decisions' time."""
    from learngame.strategies.registry import NUMBA_EXPERTS

    T = steps_of(cfg.scenario)
    horizons = sum(_horizon(p.settings) for p in (cfg.pursuer, cfg.evader) if p.strategy in NUMBA_EXPERTS)
    per_step = MARGIN * (TRAJ_BYTES_PER_STEP + TRAJ_BYTES_PER_STEP_PER_N * horizons)
    require_memory(count_key, episodes * (T + 1) * per_step,
                   f"{episodes} episodes x {T + 1} steps of recorded trajectory")
    check_players_time(episodes, T, [("pursuer", cfg.pursuer.strategy, cfg.pursuer.settings),
                                     ("evader", cfg.evader.strategy, cfg.evader.settings)], count_key,
                       f"{episodes} episodes x {T} steps of decisions")


def check_grid(grid: int, panels: int = 1) -> None:
    """``rcs-field --grid``: the field's memory (``grid^2`` points per panel)."""
    if isinstance(grid, int) and grid >= 1:
        require_memory("--grid", MARGIN * panels * float(grid) ** 2 * GRID_BYTES_PER_POINT,
                       f"a {grid} x {grid} grid ({panels} panel{'s' if panels > 1 else ''})")


def check_network(hidden: Any, in_dim: int, batch_size: int, key: str = "policy.hidden") -> None:
    """A policy MLP's training memory: weights, gradients, Adam's two moments, the kept best copy and the
    checkpoint buffer (6 copies of 4-byte parameters) plus the activations of a minibatch."""
    widths = [int(in_dim), *[int(h) for h in hidden], 2]
    params = sum((a + 1) * b for a, b in zip(widths, widths[1:]))
    acts = 3 * 4 * batch_size * sum(widths)
    require_memory(key, 6 * 4 * params + acts, f"an MLP {list(hidden)} ({params:.3g} parameters)")


def check_generate(cfg: Any) -> None:
    """``generate``: one chunk in memory and the experts' time (a full disk is caught when it happens: the
    complete chunks stay intact and ``--resume`` finishes)."""
    game = cfg.game
    T = steps_of(game.scenario)
    require_memory("batch_size", 3 * MARGIN * cfg.batch_size * T * DATASET_BYTES_PER_DECISION,  # the chunk + 2 copies
                   f"a chunk of {cfg.batch_size} episodes x {T} steps")
    check_players_time(cfg.episodes, T, [("game.pursuer", game.pursuer.strategy, game.pursuer.settings),
                                         ("game.evader", game.evader.strategy, game.evader.settings)], "episodes",
                       f"{cfg.episodes} expert episodes x {T} steps")


def check_distill(cfg: Any) -> None:
    """``distill``: the network, the aggregated dataset in memory and the expert relabelling time."""
    from learngame.policies.features import policy_input_dim

    check_network(cfg.policy.hidden, policy_input_dim(cfg.player, cfg.policy.features, cfg.policy.memory),
                  cfg.batch_size)
    T = steps_of(cfg.scenario)
    rounds = cfg.dagger.rounds
    collected = (0 if cfg.dataset else cfg.bc_episodes) + rounds * cfg.dagger.episodes
    key = "bc_episodes" if cfg.bc_episodes * (0 if cfg.dataset else 1) >= rounds * cfg.dagger.episodes else "dagger.episodes"
    require_memory(key, MARGIN * collected * T * DISTILL_BYTES_PER_SAMPLE, f"{collected} relabelled episodes x {T} steps")
    evals = cfg.eval.episodes * (2 + (rounds if cfg.eval.every_round else 1))
    check_players_time(collected + evals, T, [("expert", cfg.expert.strategy, cfg.expert.settings),
                                              ("opponent", cfg.opponent.strategy, cfg.opponent.settings)], key,
                       f"{collected + evals} expert episodes x {T} steps (rollouts, relabelling, evaluation)")


def check_evaluate(suite: Any, pursuers: list[str] | None = None, evaders: list[str] | None = None) -> None:
    """``evaluate``: every pairing's games (scenarios x K draws) held as one rollout, and the experts' time."""
    from learngame.evaluation.config import parse_entry

    ps = [parse_entry(s, "pursuer") for s in pursuers] if pursuers else list(suite.pursuers)
    es = [parse_entry(s, "evader") for s in evaders] if evaders else list(suite.evaders)
    from learngame.paper.cases import get_case, load_case_config

    sc = suite.scenarios
    n_scen = len(sc.paper_cases) + sc.sampled
    E = n_scen * suite.monte_carlo.K
    T = max([steps_of(sc.scenario)] + [steps_of(load_case_config(get_case(c)).scenario) for c in sc.paper_cases])
    games = E * len(ps) * len(es)
    require_memory("monte_carlo.K", MARGIN * games * EVAL_BYTES_PER_GAME,
                   f"{len(ps)} x {len(es)} pairings x {E} episodes ({n_scen} scenarios x K={suite.monte_carlo.K})")
    per_game = sum(decision_seconds(e.strategy, e.settings) for e in ps) / max(len(ps), 1) + \
        sum(decision_seconds(e.strategy, e.settings) for e in es) / max(len(es), 1)
    require_time("monte_carlo.K", games * T * per_game, f"{games} games x {T} steps")
