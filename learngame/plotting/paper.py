"""The paper reproduction's figure: a case's snapshots at its caption times, titled with ours vs the paper's."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from learngame.plotting.scene import game_label, plot_snapshots


def plot_case(result: Any, times: Sequence[float], path: str | Path) -> Path:
    """Snapshots of a :class:`learngame.paper.run.CaseResult` at ``times`` (the caption's, clipped to our end:
    :func:`learngame.paper.cases.snapshot_times`), via :func:`learngame.plotting.scene.plot_snapshots`.

    The title names the games as played (overrides included), the paper's outcome and ours, and the caption
    times that fall after our game ended.
    """
    cfg = result.config
    clipped = [t for t in result.case.times if t > result.t_end + 1e-9]
    games = game_label(cfg.pursuer.strategy, cfg.evader.strategy, result.params, 0, tex=True)
    title = (f"Fig. {result.case.name}: {games}\npaper: {result.case.paper_outcome}; "
             f"ours: {result.outcome} at t = {result.t_end:.2f} s")
    if clipped:
        title += f" (caption t = {', '.join(f'{t:g}' for t in clipped)} s after our end)"
    return plot_snapshots(result.traj, result.params, 0, times, path, title=title, relevance=cfg.scenario.relevance)
