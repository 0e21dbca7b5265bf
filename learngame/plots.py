"""Paper-style figures (matplotlib, Agg canvas; pyplot is never imported, so no GUI backend is touched).

Colour code of the paper's figures (Fig. DOC_colli caption): pursuer blue (path, initial marker hollow,
current marker filled), evader red, nominal obstacle blue solid circle, true obstacle red solid circle,
initial obstacle black dashed circle, RHC look-ahead paths green (the pursuer's prediction of the
evader, when a strategy exposes it, green dotted).

- :func:`plot_snapshots`: one panel per requested time (Figs. DOC_colli ... Desensi_Decept).
- :func:`plot_episode`: the whole episode in one panel, final frame.
- :func:`episode_gif`: an animated GIF of an episode (matplotlib ``PillowWriter``).
- :func:`rcs_norm_field` / :func:`plot_rcs_field`: the RCS norm field of Fig. RCS_norm.
- :func:`render_frame`: a single RGB frame as ``uint8 [H, W, 3]`` (gymnasium ``rgb_array`` renderer).

Figures read the trajectory TensorDict of :func:`learngame.simulate.simulate` (batch ``[B, T + 1]``)
and the params TensorDict of :mod:`learngame.scenario`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle

PURSUER_COLOR = "blue"
EVADER_COLOR = "red"
NOMINAL_COLOR = "blue"
TRUE_COLOR = "red"
INITIAL_COLOR = "black"
LOOKAHEAD_COLOR = "green"

_PARAM_LABELS = {"rho_1": r"$\rho_1$", "rho_2": r"$\rho_2$", "speed": r"$\|\rho\|_2$", "heading": r"$\psi_\rho$"}


def _np(x: Any) -> np.ndarray:
    """Array-like / tensor -> float64 numpy array (detached, on the CPU)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _new_figure(width: float, height: float, dpi: int = 100) -> Figure:
    fig = Figure(figsize=(width, height), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: str | Path, dpi: int = 120) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    return path


# --------------------------------------------------------------------------------------------------
# Episode data
# --------------------------------------------------------------------------------------------------


def _episode(traj: Any, params: Any, index: int) -> dict[str, Any]:
    """Numpy view of episode ``index``: the samples ``0 .. steps`` (frozen frames after the end dropped)."""
    B = traj.batch_size[0]
    if not -B <= index < B:
        raise ValueError(f"index: episode {index} out of range for a batch of {B}")
    tr = traj[index]
    n = int(tr["step"][-1]) + 1
    ep: dict[str, Any] = {k: _np(tr[k][:n]) for k in ("x_p", "x_e", "x_w", "x_w_nom", "t")}
    for k in ("lookahead_p", "lookahead_e", "lookahead_pe"):
        ep[k] = _np(tr[k][:n]) if k in tr.keys() else None
    ep["n"] = n
    ep["outcome"] = int(tr["outcome"][-1])
    ep["r_o"] = float(params["r_o"][index])
    ep["eps"] = float(params["eps"][index])
    ep["x_w0"] = _np(params["x_w0"][index])
    return ep


def _outcome_name(code: int) -> str:
    from learngame.game.events import EVENTS

    return EVENTS[code - 1] if code > 0 else "running"


def _episode_limits(ep: dict[str, Any], margin: float = 0.3) -> tuple[float, float, float, float]:
    r = ep["r_o"]
    pts = [ep["x_p"], ep["x_e"]]
    for k in ("x_w", "x_w_nom"):
        pts += [ep[k] - r, ep[k] + r]
    pts += [ep["x_w0"][None] - r, ep["x_w0"][None] + r]
    for k in ("lookahead_p", "lookahead_e"):
        if ep[k] is not None:
            pts.append(ep[k].reshape(-1, 2))
    allp = np.concatenate(pts, 0)
    lo, hi = allp.min(0) - margin, allp.max(0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def _draw_scene(
    ax: Any,
    path_p: np.ndarray,
    path_e: np.ndarray,
    x_w_nom: np.ndarray | None,
    x_w_true: np.ndarray | None,
    r_o: float,
    x_w0: np.ndarray | None = None,
    lookahead_p: np.ndarray | None = None,
    lookahead_e: np.ndarray | None = None,
    lookahead_pe: np.ndarray | None = None,
    linewidth: float = 1.6,
    markersize: float = 6.0,
) -> None:
    """Draw one frame: paths ``[K, 2]`` up to the current sample (last row), obstacles, look-aheads."""
    if x_w0 is not None:
        ax.add_patch(Circle(tuple(x_w0), r_o, fill=False, ls="--", lw=1.2, ec=INITIAL_COLOR, zorder=1))
    if x_w_nom is not None:
        ax.add_patch(Circle(tuple(x_w_nom), r_o, fill=False, ls="-", lw=1.6, ec=NOMINAL_COLOR, zorder=2))
    if x_w_true is not None:
        ax.add_patch(Circle(tuple(x_w_true), r_o, fill=False, ls="-", lw=1.6, ec=TRUE_COLOR, zorder=2))
    for path, la, color in ((path_p, lookahead_p, PURSUER_COLOR), (path_e, lookahead_e, EVADER_COLOR)):
        if la is not None:
            la = np.concatenate([path[-1:], la], 0)
            ax.plot(la[:, 0], la[:, 1], "-", color=LOOKAHEAD_COLOR, lw=1.3, marker=".", ms=3, zorder=3)
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=linewidth, zorder=4)
        ax.plot(*path[0], "o", mfc="none", mec=color, ms=markersize, zorder=5)
        ax.plot(*path[-1], "o", color=color, ms=markersize, zorder=5)
    if lookahead_pe is not None:
        la = np.concatenate([path_e[-1:], lookahead_pe], 0)
        ax.plot(la[:, 0], la[:, 1], ":", color=LOOKAHEAD_COLOR, lw=1.0, zorder=3)


def _legend_handles(has_lookahead: bool, has_prediction: bool = False) -> list[Line2D]:
    h = [
        Line2D([], [], color=PURSUER_COLOR, marker="o", label="pursuer"),
        Line2D([], [], color=EVADER_COLOR, marker="o", label="evader"),
        Line2D([], [], color=NOMINAL_COLOR, lw=1.6, label="nominal obstacle"),
        Line2D([], [], color=TRUE_COLOR, lw=1.6, label="true obstacle"),
        Line2D([], [], color=INITIAL_COLOR, lw=1.2, ls="--", label="initial obstacle"),
    ]
    if has_lookahead:
        h.append(Line2D([], [], color=LOOKAHEAD_COLOR, lw=1.3, label="look-ahead"))
    if has_prediction:
        h.append(Line2D([], [], color=LOOKAHEAD_COLOR, lw=1.0, ls=":", label="pursuer's evader prediction"))
    return h


def _draw_sample(ax: Any, ep: dict[str, Any], k: int, limits: tuple[float, float, float, float]) -> None:
    """Panel at sample ``k``; no look-ahead at a terminal sample (the strategies did not act there)."""
    terminal = k == ep["n"] - 1 and ep["outcome"] != 0
    la = {name: (None if terminal or ep[name] is None else ep[name][k]) for name in ("lookahead_p", "lookahead_e",
                                                                                       "lookahead_pe")}
    _draw_scene(
        ax, ep["x_p"][: k + 1], ep["x_e"][: k + 1], ep["x_w_nom"][k], ep["x_w"][k], ep["r_o"], ep["x_w0"],
        la["lookahead_p"], la["lookahead_e"], la["lookahead_pe"],
    )
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("$x_1$")
    ax.set_ylabel("$x_2$")
    ax.grid(True, lw=0.3, alpha=0.5)


def _panel_size(limits: tuple[float, float, float, float], width: float = 4.0) -> tuple[float, float]:
    dx, dy = limits[1] - limits[0], limits[3] - limits[2]
    return width, float(np.clip(width * dy / max(dx, 1e-9), 1.2, 1.6 * width))


def plot_snapshots(
    traj: Any, params: Any, index: int, times: Sequence[float], path: str | Path, title: str | None = None
) -> Path:
    """Paper-style snapshots of episode ``index``: one panel per time in ``times`` (nearest sample).

    Each panel shows the paths up to that sample, the nominal (blue) / true (red) / initial (dashed
    black) obstacle and the players' look-ahead plans (green) when the trajectory holds them. All
    panels share the axes limits of the whole episode and an equal aspect. Returns the PNG path.
    """
    times = [float(t) for t in times]
    if not times:
        raise ValueError("snapshots: give at least one time")
    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits)
    fig = _new_figure(w * len(times), h + 0.9)
    axes = fig.subplots(1, len(times), squeeze=False)[0]
    for ax, t in zip(axes, times):
        k = int(np.argmin(np.abs(ep["t"] - t)))
        _draw_sample(ax, ep, k, limits)
        ax.set_title(f"t = {ep['t'][k]:.1f}")
    has_la = any(ep[k] is not None for k in ("lookahead_p", "lookahead_e"))
    handles = _legend_handles(has_la, ep["lookahead_pe"] is not None)
    fig.legend(handles=handles, loc="upper center", ncol=len(handles), fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.0))
    if title is None:
        title = f"{_outcome_name(ep['outcome'])} at t = {ep['t'][-1]:.2f}"
    fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path)


def plot_episode(traj: Any, params: Any, index: int, path: str | Path, title: str | None = None) -> Path:
    """The whole episode ``index`` in one panel (final frame): full paths, final obstacles."""
    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits, 5.0)
    fig = _new_figure(w, h + 0.9)
    ax = fig.subplots()
    _draw_sample(ax, ep, ep["n"] - 1, limits)
    has_la = any(ep[k] is not None for k in ("lookahead_p", "lookahead_e"))
    ax.legend(handles=_legend_handles(has_la), fontsize=7, loc="best", framealpha=0.8)
    if title is None:
        title = f"{_outcome_name(ep['outcome'])} at t = {ep['t'][-1]:.2f}"
    ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path)


def episode_gif(
    traj: Any, params: Any, index: int, path: str | Path, fps: int = 10, max_frames: int = 80, dpi: int = 60
) -> Path:
    """Animated GIF of episode ``index`` via matplotlib's ``PillowWriter``.

    Kept small: at most ``max_frames`` evenly spaced samples (always including the last) at ``dpi``.
    """
    from matplotlib.animation import PillowWriter

    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits, 4.0)
    fig = _new_figure(w, h)
    ax = fig.subplots()
    n = ep["n"]
    ks = np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi):
        for k in ks:
            ax.clear()
            _draw_sample(ax, ep, int(k), limits)
            ax.set_title(f"t = {ep['t'][k]:.1f}" + (f"  {_outcome_name(ep['outcome'])}" if k == n - 1 else ""))
            fig.tight_layout()
            writer.grab_frame()
    return path


def render_frame(
    x_p: Any,
    x_e: Any,
    x_w_nom: Any,
    x_w_true: Any,
    r_o: float,
    x_w0: Any = None,
    path_p: Any = None,
    path_e: Any = None,
    extent: Sequence[float] | None = None,
    size: int = 256,
) -> np.ndarray:
    """One RGB frame ``uint8 [size, size, 3]`` of the game (for ``render_mode="rgb_array"``).

    ``x_p, x_e, x_w_nom, x_w_true, x_w0`` are 2-vectors (tensors or arrays; ``x_w_nom``/``x_w_true``
    may be ``None``), ``path_p/path_e`` optional ``[K, 2]`` histories, ``extent`` optional
    ``(x1_min, x1_max, x2_min, x2_max)``; by default a square around all drawn objects.
    """
    pts = [_np(x_p).reshape(1, 2), _np(x_e).reshape(1, 2)]
    pp = _np(path_p).reshape(-1, 2) if path_p is not None else pts[0]
    pe = _np(path_e).reshape(-1, 2) if path_e is not None else pts[1]
    pp = np.concatenate([pp, pts[0]], 0) if path_p is not None else pp
    pe = np.concatenate([pe, pts[1]], 0) if path_e is not None else pe
    nom = _np(x_w_nom).reshape(2) if x_w_nom is not None else None
    tru = _np(x_w_true).reshape(2) if x_w_true is not None else None
    w0 = _np(x_w0).reshape(2) if x_w0 is not None else None
    r_o = float(r_o)
    if extent is None:
        allp = [pp, pe] + [c[None] + s * r_o for c in (nom, tru, w0) if c is not None for s in (-1, 1)]
        allp = np.concatenate(allp, 0)
        c, half = (allp.max(0) + allp.min(0)) / 2, float((allp.max(0) - allp.min(0)).max()) / 2 + 0.3
        extent = (c[0] - half, c[0] + half, c[1] - half, c[1] + half)
    fig = _new_figure(size / 100, size / 100, dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    _draw_scene(ax, pp, pe, nom, tru, r_o, w0, linewidth=1.2, markersize=4)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3]).astype(np.uint8)


# --------------------------------------------------------------------------------------------------
# RCS norm field (Fig. RCS_norm)
# --------------------------------------------------------------------------------------------------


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
        scenario_cfg: a :class:`learngame.config.ScenarioConfig`.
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

    from learngame.config import CARTESIAN, POLAR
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
    labels = ", ".join(_PARAM_LABELS.get(n, n) for n in names)
    return f"{labels} uncertain" if len(names) != 1 else f"only {labels} uncertain"


def compare_models(scenario_cfg: Any) -> list[tuple[str, ...]]:
    """Fig. RCS_norm's two cases in the scenario's parametrisation: both components vs the first one."""
    from learngame.config import CARTESIAN, POLAR

    space = POLAR if scenario_cfg.polar else CARTESIAN
    return [tuple(space), (space[0],)]


def plot_rcs_field(
    scenario_cfg: Any,
    t: float,
    path: str | Path,
    grid: int = 201,
    half_width: float | None = None,
    models: Sequence[Sequence[str]] | None = None,
    compare: bool = False,
    levels: int = 20,
    title: str | None = None,
) -> Path:
    """Contour plot of the RCS norm field (Fig. RCS_norm) around the nominal obstacle at time ``t``.

    One panel per uncertainty model in ``models`` (default: the scenario's; ``compare=True``: both
    components vs the first one alone, Fig. RCS_norm (a) and (b)). The obstacle interior is a white
    disc. Values come from :func:`rcs_norm_field`. Returns the PNG path.
    """
    if compare:
        models = compare_models(scenario_cfg)
    models = [tuple(m) for m in (models or [tuple(scenario_cfg.uncertainty)])]
    fields = [rcs_norm_field(scenario_cfg, t, grid, half_width, m) for m in models]
    vmax = max(float(f["norm"][~f["inside"]].max(initial=0.0)) for f in fields)
    lev = np.linspace(0.0, vmax if vmax > 0 else 1.0, levels + 1)
    fig = _new_figure(4.6 * len(models), 4.2)
    axes = fig.subplots(1, len(models), squeeze=False)[0]
    cs = None
    r_o = float(scenario_cfg.r_o)
    for ax, m, f in zip(axes, models, fields):
        z = np.where(f["inside"], np.nan, f["norm"])
        cs = ax.contourf(f["x1"], f["x2"], z, levels=lev, cmap="jet", extend="neither")
        ax.contour(f["x1"], f["x2"], z, levels=lev[1::2], colors="k", linewidths=0.3, alpha=0.4)
        ax.add_patch(Circle(tuple(f["centre"]), r_o, fc="white", ec="black", lw=1.0, zorder=3))
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel("$x_1$")
        ax.set_ylabel("$x_2$")
        ax.set_title(_model_label(m), fontsize=10)
    from matplotlib.ticker import MaxNLocator

    fig.colorbar(cs, ax=list(axes), label=r"$\|S_\gamma\|$", shrink=0.9, ticks=MaxNLocator(6))
    fig.suptitle(title or rf"RCS norm $\|S_\gamma\|$ around the nominal obstacle at t = {float(t):g}")
    return _save(fig, path)
