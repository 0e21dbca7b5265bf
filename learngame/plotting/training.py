"""Learning-curve figures of the training jobs: panels of metric columns against a step index.

One function draws every trainer's curves, so distillation (loss and heading error per epoch, closed-loop
metrics per round) and fine-tuning (loss terms per iteration, held-out outcome rates per evaluation)
look alike.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learngame.plotting.style import new_figure, save


@dataclass
class Panel:
    """One axes of a curve figure."""

    ylabel: str
    """Y-axis label (and title when ``title`` is empty)."""
    series: Sequence[tuple[str, str]]
    """``(column, legend label)`` pairs drawn as lines."""
    log: bool = False
    """Logarithmic y axis (non-positive values are dropped)."""
    target: float | None = None
    """A dashed horizontal target line."""
    title: str = ""
    """Axes title."""
    marker: str = ""
    """Matplotlib marker of the lines (e.g. ``o`` for sparse points)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of ``ax.plot``."""


def _value(row: dict, key: str) -> float:
    v = row.get(key)
    try:
        v = float(v)
    except (TypeError, ValueError):
        return math.nan
    return v


def plot_curves(
    path: str | Path,
    rows: Sequence[dict],
    panels: Sequence[Panel],
    x: str | None = None,
    xlabel: str = "step",
    breaks: Sequence[int] = (),
    break_label: str = "",
) -> Path | None:
    """Draw ``panels`` side by side from ``rows`` (x: column ``x`` or the row index); returns the file.

    ``breaks`` are x positions of dotted vertical lines (e.g. the start of a new round). Rows lacking a
    column are skipped for that series. Nothing is written when ``rows`` is empty.
    """
    if not rows:
        return None
    xs_all = [(_value(r, x) if x else float(i)) for i, r in enumerate(rows)]
    fig = new_figure(4.6 * len(panels), 3.8)
    axes = fig.subplots(1, len(panels), squeeze=False)
    for ax, panel in zip(axes[0], panels):
        for key, label in panel.series:
            pts = [(xv, _value(r, key)) for xv, r in zip(xs_all, rows)]
            pts = [(a, b) for a, b in pts if math.isfinite(b) and (b > 0 or not panel.log)]
            if pts:
                ax.plot([a for a, _ in pts], [b for _, b in pts], marker=panel.marker, label=label, **panel.extra)
        if panel.target is not None:
            ax.axhline(panel.target, color="red", ls="--", lw=0.8, label="target")
        for b in breaks:
            ax.axvline(b, color="grey", ls=":", lw=0.8)
        ax.set_xlabel(xlabel + (f" ({break_label})" if breaks and break_label else ""))
        ax.set_ylabel(panel.ylabel)
        if panel.log:
            ax.set_yscale("log")
        if panel.title:
            ax.set_title(panel.title)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    return save(fig, path, dpi=110, tight=False)
