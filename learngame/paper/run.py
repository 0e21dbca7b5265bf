"""Play the paper's cases (:mod:`learngame.paper.cases`) and their variants, and measure the table's row.

:func:`run_case` plays one case (batch of one) under the shared referee through the one rollout engine
(:func:`learngame.rollout.rollout`): the decision times are the engine's :class:`~learngame.rollout.Latency`
and the experts' per-decision diagnostics (Gauss-Seidel sweeps, convergence, constraint violation) are
read from their recorded outputs. :func:`run_cases` runs a list of cases one after another into a
:class:`learngame.infra.runs.RunDir` (table, JSON metrics, snapshot figures of
:func:`learngame.plotting.paper.plot_case`).

As a diagnostic of being stuck we also report the pursuer's net displacement over the last
:data:`STALL_WINDOW` seconds relative to the distance he could have covered (``stall_ratio``; about 1 for a
straight chase, near 0 when he circles or dithers in place).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.game.config import GameConfig
from learngame.game.events import Outcome
from learngame.game.scenario import dtype_of, scenario_params
from learngame.paper.cases import PaperCase, get_case, load_case_config, snapshot_times
from learngame.paper.tables import markdown_table
from learngame.paper.variants import Variant
from learngame.plotting.paper import plot_case as _plot_case
from learngame.plotting.scene import game_label
from learngame.rollout import Rollout, rollout
from learngame.simulate import RECORD, summarize, trajectory
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy
from learngame.strategies.wrappers import HorizonRelativeTime

STALL_WINDOW = 2.0
"""Seconds at the end of a game over which :attr:`CaseResult.stall_ratio` is measured."""
DIAGNOSTICS = ("sweeps", "converged", "violation")
"""The experts' per-decision outputs the table summarises (:mod:`learngame.experts.strategies`)."""


@dataclass
class CaseResult:
    """What one case produced: the reproduction table's row plus the trajectory for figures."""

    case: PaperCase
    outcome: str
    t_end: float
    min_clearance_pursuer: float
    min_clearance_evader: float
    final_distance: float
    stall_ratio: float
    decisions: int
    sweeps_pursuer: list[float]
    sweeps_evader: list[float]
    converged_pursuer: list[float]
    converged_evader: list[float]
    violation_pursuer: list[float]
    violation_evader: list[float]
    wall_pursuer: list[float]
    wall_evader: list[float]
    mode: str
    overrides: list[str]
    config: GameConfig
    traj: TensorDict = field(repr=False)
    params: TensorDict = field(repr=False)
    figure: Path | None = None
    games: str = ""
    """The games as played (overrides such as ``scenario.Q=5`` included); ``case.games`` is the paper's."""

    @property
    def match(self) -> bool:
        return self.outcome == self.case.paper_outcome

    def row(self) -> dict[str, Any]:
        """Flat JSON-able metrics (no trajectory)."""

        def mean(x: list[float]) -> float | None:
            return sum(x) / len(x) if x else None

        def median(x: list[float]) -> float | None:  # robust to one-time costs (the experts' kernel load)
            return sorted(x)[len(x) // 2] if x else None

        return {
            "case": self.case.name,
            "games": self.games or self.case.games,
            "paper_games": self.case.games,
            "paper_outcome": self.case.paper_outcome,
            "outcome": self.outcome,
            "match": self.match,
            "t_end": self.t_end,
            "min_clearance_pursuer": self.min_clearance_pursuer,
            "min_clearance_evader": self.min_clearance_evader,
            "final_distance": self.final_distance,
            "stall_ratio": self.stall_ratio,
            "decisions": self.decisions,
            "sweeps_pursuer_mean": mean(self.sweeps_pursuer),
            "sweeps_pursuer_max": max(self.sweeps_pursuer) if self.sweeps_pursuer else None,
            "sweeps_evader_mean": mean(self.sweeps_evader),
            "sweeps_evader_max": max(self.sweeps_evader) if self.sweeps_evader else None,
            "converged_pursuer": mean(self.converged_pursuer),
            "converged_evader": mean(self.converged_evader),
            "violation_pursuer_max": max(self.violation_pursuer) if self.violation_pursuer else None,
            "violation_evader_max": max(self.violation_evader) if self.violation_evader else None,
            "wall_ms_pursuer_mean": 1e3 * mean(self.wall_pursuer) if self.wall_pursuer else None,
            "wall_ms_evader_mean": 1e3 * mean(self.wall_evader) if self.wall_evader else None,
            "wall_ms_pursuer_median": 1e3 * median(self.wall_pursuer) if self.wall_pursuer else None,
            "wall_ms_evader_median": 1e3 * median(self.wall_evader) if self.wall_evader else None,
            "mode": self.mode,
            "overrides": list(self.overrides),
            "figure": str(self.figure) if self.figure is not None else None,
        }


def stall_ratio(traj: TensorDict, u_c: float, dt: float) -> float:
    """Net pursuer displacement over the last :data:`STALL_WINDOW` s / (u_c * window); nan for shorter games."""
    steps = int(traj[0, -1]["step"])
    k = int(round(STALL_WINDOW / dt))
    if steps < k or k <= 0:
        return float("nan")
    x = traj[0]["x_p"]
    disp = float(torch.linalg.vector_norm(x[steps] - x[steps - k]))
    return disp / (u_c * k * dt)


def diagnostics(res: Rollout, player: str, key: str) -> list[float]:
    """Output ``key`` of ``player``'s strategy at every decision of game 0 (empty when it has none)."""
    if res.decisions is None:
        return []
    dec = res.decisions[res.decisions["row"] == 0]
    if (player, "out", key) not in dec.keys(include_nested=True):
        return []
    return [float(v) for v in dec[player, "out", key].reshape(dec.batch_size[0], -1)[:, 0].tolist()]


def played_games(cfg: GameConfig, params: TensorDict | None = None) -> str:
    """The games a case's config makes the players solve, e.g. ``P_r (Q=5, rho_2) vs E_o`` after ``scenario.Q=5``."""
    if params is None:
        params = scenario_params(cfg.scenario, 1)
    return game_label(cfg.pursuer.strategy, cfg.evader.strategy, params, 0)


def run_case(
    case: PaperCase,
    overrides: Sequence[str] = (),
    mode: str | None = None,
    device: str | None = None,
    progress: bool = False,
    wrap_pursuer: Callable[[Strategy], Strategy] | None = None,
) -> CaseResult:
    """Play one case (batch of one) with the strategies of its config and measure the table's row.

    ``wrap_pursuer`` (experiments only) wraps the pursuer's strategy (e.g. :class:`HorizonRelativeTime`).
    """
    cfg = load_case_config(case, overrides, mode)
    dev = device or cfg.device
    dtype = dtype_of(cfg.dtype)
    torch.manual_seed(cfg.seed)
    params = scenario_params(cfg.scenario, 1, dev, dtype)
    pursuer = make_strategy("pursuer", cfg.pursuer.strategy, cfg.pursuer.settings, cfg.scenario, device=dev)
    if wrap_pursuer is not None:
        pursuer = wrap_pursuer(pursuer)
    evader = make_strategy("evader", cfg.evader.strategy, cfg.evader.settings, cfg.scenario, device=dev)
    res = rollout(params, pursuer, evader, mode=cfg.scenario.event_mode, record=RECORD, progress=progress)
    traj = trajectory(res)
    row = summarize(traj)[0]
    final = traj[0, -1]
    return CaseResult(
        case=case,
        outcome=Outcome.name_of(final["outcome"]),
        t_end=row["t_end"],
        min_clearance_pursuer=row["min_clearance_pursuer"],
        min_clearance_evader=row["min_clearance_evader"],
        final_distance=float(torch.linalg.vector_norm(final["x_p"] - final["x_e"])),
        stall_ratio=stall_ratio(traj, cfg.scenario.u_c, cfg.scenario.dt),
        decisions=res.latency["pursuer"].calls,
        sweeps_pursuer=diagnostics(res, "pursuer", "sweeps"),
        sweeps_evader=diagnostics(res, "evader", "sweeps"),
        converged_pursuer=diagnostics(res, "pursuer", "converged"),
        converged_evader=diagnostics(res, "evader", "converged"),
        violation_pursuer=diagnostics(res, "pursuer", "violation"),
        violation_evader=diagnostics(res, "evader", "violation"),
        wall_pursuer=list(res.latency["pursuer"].seconds),
        wall_evader=list(res.latency["evader"].seconds),
        mode=cfg.scenario.event_mode,
        overrides=list(overrides),
        config=cfg,
        traj=traj,
        params=params,
        games=played_games(cfg, params),
    )


def plot_case(result: CaseResult, path: str | Path) -> Path:
    """The case's snapshot figure at its caption times (:func:`learngame.plotting.paper.plot_case`)."""
    times = snapshot_times(result.case, result.t_end, result.config.scenario.dt)
    result.figure = _plot_case(result, times, path)
    return result.figure


def run_variant(v: Variant, mode: str | None = None, device: str | None = None, progress: bool = False) -> CaseResult:
    """Play variant ``v`` (:mod:`learngame.paper.variants`): its case with its overrides."""
    return run_case(get_case(v.case), v.overrides, mode, device, progress,
                    wrap_pursuer=HorizonRelativeTime if v.relative_time else None)


def run_cases(
    cases: Sequence[PaperCase],
    run_dir: Any,
    overrides: Sequence[str] = (),
    mode: str | None = None,
    device: str | None = None,
    figures: bool = True,
    progress: bool = False,
    log: Any = None,
) -> list[CaseResult]:
    """Run ``cases`` one at a time into ``run_dir`` (a :class:`learngame.infra.runs.RunDir`).

    Writes ``configs/<case>.yaml`` (resolved), ``figures/<case>.png``, ``table.md`` and
    ``metrics.{csv,json}``; returns the results in order.
    """
    results = []
    for i, case in enumerate(cases, 1):
        t0 = time.perf_counter()
        if log is not None:
            games = played_games(load_case_config(case, overrides, mode))
            also = f"; the paper's: {case.games}" if games != case.games else ""
            log(f"[{i}/{len(cases)}] {case.name} ({games}{also}; paper's outcome: {case.paper_outcome}) ...")
        res = run_case(case, overrides, mode, device, progress)
        run_dir.write_config(res.config, f"configs/{case.name}.yaml")
        if figures:
            plot_case(res, run_dir.path(f"figures/{case.name}.png"))
        results.append(res)
        # written after every case, so a long run leaves its finished rows behind
        run_dir.write_metrics([r.row() for r in results])
        run_dir.path("table.md").write_text(markdown_table(results))
        if log is not None:
            log(
                f"{case.name}: paper {case.paper_outcome}, ours {res.outcome} at t = {res.t_end:.2f} s "
                f"({len(res.wall_pursuer)} decisions, {time.perf_counter() - t0:.1f} s)"
            )
    run_dir.write_metrics([r.row() for r in results])
    run_dir.path("table.md").write_text(markdown_table(results))
    return results
