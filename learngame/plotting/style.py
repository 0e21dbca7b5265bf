"""The one figure and save helper of every learngame plot: an Agg canvas (pyplot never imported, so no GUI
backend is touched) and an atomic PNG write whose failure names the file
(:func:`learngame.infra.fsutil.save_figure`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 120
"""Resolution of the saved figures."""


def new_figure(width: float, height: float, dpi: int = 100, layout: str | None = None) -> Figure:
    """A figure of ``width x height`` inches on its own Agg canvas."""
    fig = Figure(figsize=(width, height), dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save(fig: Figure, path: str | Path, dpi: int = DPI, tight: bool = True) -> Path:
    """``fig`` written to ``path`` atomically (format from the suffix); ``tight``: cropped to its artists."""
    from learngame.infra.fsutil import save_figure

    return save_figure(fig, path, dpi=dpi, **({"bbox_inches": "tight"} if tight else {}))


def to_numpy(x: Any) -> np.ndarray:
    """Array-like / tensor -> float64 numpy array (detached, on the CPU)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)
