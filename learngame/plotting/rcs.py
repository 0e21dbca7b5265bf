"""Fig. RCS_norm: the pursuer's RCS norm ``||S_gamma||`` on a grid around the nominal obstacle, and its figure.

:func:`rcs_norm_field` evaluates :func:`learngame.game.sensitivity.pursuer_rcs` on the grid (the field
``learngame rcs-field`` also writes as ``field.json``); :func:`rcs_figure` draws one panel per uncertainty
model, :func:`plot_rcs_field` saves it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Circle

from learngame.plotting.scene import PARAM_LABELS, TIME_UNIT, label_axes
from learngame.plotting.style import new_figure, save

RCS_CMAP = "viridis"
"""Perceptually uniform colour map of the RCS-norm figure (Fig. RCS_norm)."""


def rcs_norm_field(
    scenario_cfg: Any,
    t: float,
    grid: int = 201,
    half_width: float | None = None,
    uncertainty: Sequence[str] | None = None,
) -> dict[str, np.ndarray]:
    """The RCS norm ``||S_gamma||`` of the pursuer on a grid around the NOMINAL obstacle at time ``t``.

    ``S_gamma = R S_g`` is the ``1 x 2`` RCS matrix from :func:`learngame.game.sensitivity.pursuer_rcs`
    (eq. pe_Sg, or eqs. Sg_speed/Sg_heading for the polar model, times ``gamma(g)`` of the scenario's
    relevance function), evaluated at the pursuer position ``x_p`` = each grid point. The norm is the
    Frobenius norm (= 2-norm, as the matrix has one row) of ``S_gamma`` restricted to the parameters
    named in ``uncertainty`` (default: the scenario's), i.e. the columns of certain parameters are
    dropped. It does not depend on ``Q``.

    Args:
        scenario_cfg: a :class:`learngame.game.config.ScenarioConfig`.
        t: time since ``t_0`` (the field scales with ``t``; it vanishes at ``t = 0``).
        grid: points per axis (odd, so the axes through the centre lie on the grid).
        half_width: half side of the square window; default ``4 r_o``.
        uncertainty: a subset of ``(rho_1, rho_2)`` or of ``(speed, heading)``.
    Returns:
        dict with ``x1 [G]``, ``x2 [G]`` (grid axes), ``norm [G, G]`` (row = x2 index, column = x1 index,
        finite everywhere), ``inside [G, G]`` (bool, ``g > 0``: inside the nominal obstacle),
        ``centre [2]`` (nominal obstacle centre).
    """
    import torch

    from learngame.game.config import CARTESIAN, POLAR
    from learngame.game.dynamics import constraint_g, nominal_obstacle
    from learngame.game.sensitivity import pursuer_rcs

    t = float(t)
    if not np.isfinite(t) or t < 0:
        raise ValueError(f"t: must be a finite time >= 0, got {t}")
    grid = int(grid)
    if grid < 3:
        raise ValueError(f"grid: need at least 3 points per axis, got {grid}")
    names = tuple(uncertainty) if uncertainty is not None else tuple(scenario_cfg.uncertainty)
    polar = bool(names) and names[0] in POLAR
    space = POLAR if polar else CARTESIAN
    if not names or not set(names) <= set(space):
        raise ValueError(f"uncertainty: must be names from {list(CARTESIAN)} or from {list(POLAR)}, got {list(names)}")
    r_o = float(scenario_cfg.r_o)
    half = float(half_width) if half_width is not None else 4.0 * r_o
    if not half > 0:
        raise ValueError(f"half_width: must be > 0, got {half}")
    kw = dict(dtype=torch.float64)
    x_w0 = torch.tensor(scenario_cfg.x_w0, **kw)
    rho_bar = torch.tensor(scenario_cfg.rho_bar.cartesian(), **kw)
    centre = nominal_obstacle(x_w0, rho_bar, t)
    offsets = torch.linspace(-half, half, grid, **kw)
    offsets = 0.5 * (offsets - offsets.flip(0))  # exactly symmetric: the centre lines lie on the grid
    x1 = centre[0] + offsets
    x2 = centre[1] + offsets
    X2, X1 = torch.meshgrid(x2, x1, indexing="ij")
    x_p = torch.stack([X1, X2], -1)  # [G, G, 2]
    x_w = centre.expand_as(x_p)
    tt = torch.full(X1.shape, t, **kw)
    S_gam = pursuer_rcs(
        x_p, x_w, rho_bar.expand_as(x_p), tt, r_o, torch.full(X1.shape, polar), scenario_cfg.relevance
    )  # [G, G, 1, 2]
    mask = torch.tensor([float(n in names) for n in space], **kw)
    norm = torch.linalg.matrix_norm(S_gam * mask, ord="fro")
    inside = constraint_g(x_p, x_w, r_o) > 0
    return {"x1": x1.numpy(), "x2": x2.numpy(), "norm": norm.numpy(), "inside": inside.numpy(),
            "centre": centre.numpy()}


def _model_label(names: Sequence[str]) -> str:
    labels = ", ".join(PARAM_LABELS.get(n, n) for n in names)
    return f"{labels} uncertain" if len(names) != 1 else f"only {labels} uncertain"


def compare_models(scenario_cfg: Any) -> list[tuple[str, ...]]:
    """Fig. RCS_norm's two cases in the scenario's parametrisation: both components vs the first one."""
    from learngame.game.config import CARTESIAN, POLAR

    space = POLAR if scenario_cfg.polar else CARTESIAN
    return [tuple(space), (space[0],)]


def rcs_figure(
    scenario_cfg: Any,
    t: float,
    grid: int = 201,
    half_width: float | None = None,
    models: Sequence[Sequence[str]] | None = None,
    compare: bool = False,
    levels: int = 10,
    title: str | None = None,
) -> Figure:
    """Fig. RCS_norm: the RCS norm field around the nominal obstacle at time ``t``, one panel per model.

    One panel per uncertainty model in ``models`` (default: the scenario's; ``compare=True``: both
    components vs the first one alone, Fig. RCS_norm (a) and (b)). The field is drawn with the perceptual
    :data:`RCS_CMAP` on one colour scale from 0 to the largest value of all panels (the colour bar spans it,
    so nothing is clipped), with ``levels`` thin contour lines; the obstacle interior is a white disc.
    """
    from matplotlib.colors import Normalize
    from matplotlib.ticker import MaxNLocator

    if compare:
        models = compare_models(scenario_cfg)
    models = [tuple(m) for m in (models or [tuple(scenario_cfg.uncertainty)])]
    fields = [rcs_norm_field(scenario_cfg, t, grid, half_width, m) for m in models]
    vmax = max(float(f["norm"][~f["inside"]].max(initial=0.0)) for f in fields)
    norm = Normalize(0.0, vmax if vmax > 0 else 1.0)
    fig = new_figure(4.4 * len(models) + 1.0, 4.4, layout="constrained")
    axes = fig.subplots(1, len(models), squeeze=False)[0]
    mesh = None
    r_o = float(scenario_cfg.r_o)
    for ax, m, f in zip(axes, models, fields):
        z = np.where(f["inside"], np.nan, f["norm"])
        mesh = ax.pcolormesh(f["x1"], f["x2"], z, cmap=RCS_CMAP, norm=norm, shading="nearest", rasterized=True)
        if vmax > 0:
            ax.contour(f["x1"], f["x2"], z, levels=np.linspace(0, vmax, levels + 1)[1:-1], colors="white",
                       linewidths=0.4, alpha=0.6)
        ax.add_patch(Circle(tuple(f["centre"]), r_o, fc="white", ec="black", lw=1.0, zorder=3))
        ax.plot(*f["centre"], "+", color="black", ms=6, zorder=4)
        ax.set_aspect("equal", adjustable="box")
        label_axes(ax)
        ax.set_title(_model_label(m), fontsize=10)
    cbar = fig.colorbar(mesh, ax=list(axes), label=r"$\|S_\gamma\|$", shrink=0.9)
    if vmax > 0:  # round ticks plus the maximum itself, so the top of the bar is readable
        ticks = MaxNLocator(5).tick_values(0.0, vmax)
        ticks = [float(v) for v in ticks if 0.0 <= v <= 0.93 * vmax] + [vmax]
        cbar.set_ticks(ticks, labels=[f"{v:.3g}" for v in ticks])
    fig.suptitle(title or rf"RCS norm $\|S_\gamma\|$ around the nominal obstacle (+) at t = {float(t):g} {TIME_UNIT}")
    return fig


def plot_rcs_field(scenario_cfg: Any, t: float, path: str | Path, **kwargs: Any) -> Path:
    """:func:`rcs_figure` (``kwargs``: its keywords) saved as a PNG; returns the path."""
    return save(rcs_figure(scenario_cfg, t, **kwargs), path)
