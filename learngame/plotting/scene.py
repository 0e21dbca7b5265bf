"""The game's scene: paper-style episode figures (matplotlib, Agg canvas; pyplot is never imported).

Colour code of the paper's figures (Fig. DOC_colli caption): pursuer blue (path, initial marker hollow,
current marker filled), evader red, nominal obstacle blue solid circle, true obstacle red solid circle,
initial obstacle black dashed circle, RHC look-ahead paths green (the pursuer's prediction of the
evader, when a strategy exposes it, green dotted). On top of the paper's figures, each panel shows

- the uncertainty the pursuer hedges against: for a desensitized pursuer (``Q != 0``) a grey underlay of
  his risk rate ``||vec S_gamma||_Q^2`` (eq. risk_measure's integrand, :func:`risk_rate_field`) around the
  nominal obstacle at the panel's time, with a colour bar; the title names the game, ``Q`` and the
  uncertain parameters (:func:`game_label`, e.g. ``P_r (Q=1, rho_2) vs E_o``);
- the capture radius ``eps`` as a dotted disc around the evader, and the event point (capture or
  collision) as a black star in the panel of the last sample;
- units on the axes: the paper states none; we read positions in m and time in s (``u_c = 1`` m/s).

The legend lists only what was drawn. Functions:

- :func:`snapshots_figure` / :func:`plot_snapshots`: one panel per requested time (Figs. DOC_colli ...).
- :func:`episode_figure` / :func:`plot_episode`: the whole episode in one panel, final frame.
- :func:`episode_gif`: an animated GIF of an episode (matplotlib ``PillowWriter``, >= 100 dpi, legend).
- :func:`render_frame`: a single RGB frame as ``uint8 [H, W, 3]`` (gymnasium ``rgb_array`` renderer).
- :func:`game_label`: which games the players solve, e.g. ``P_r (Q=1, rho_2) vs E_o`` (titles, tables).

The RCS-norm field of Fig. RCS_norm is :mod:`learngame.plotting.rcs`.

The ``*_figure`` functions return the :class:`~matplotlib.figure.Figure` (tests inspect its artists); the
``plot_*`` functions save it and return the path. Figures read the trajectory TensorDict of
:func:`learngame.simulate.simulate` (batch ``[B, T + 1]``) and the params TensorDict of :mod:`learngame.game.scenario`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Circle, Patch

from learngame.game.events import Outcome
from learngame.plotting.style import new_figure, save, to_numpy

PURSUER_COLOR = "blue"
EVADER_COLOR = "red"
NOMINAL_COLOR = "blue"
TRUE_COLOR = "red"
INITIAL_COLOR = "black"
LOOKAHEAD_COLOR = "green"
EVENT_COLOR = "black"
RISK_CMAP = "Greys"
"""Sequential, white at zero: the risk underlay stays behind the coloured paths (and prints in grey)."""
GIF_DPI = 100
LENGTH_UNIT = "m"
TIME_UNIT = "s"

PARAM_LABELS = {"rho_1": r"$\rho_1$", "rho_2": r"$\rho_2$", "speed": r"$\|\rho\|_2$", "heading": r"$\psi_\rho$"}


# --------------------------------------------------------------------------------------------------
# Labels: the games, Q and the uncertain parameters
# --------------------------------------------------------------------------------------------------


def risk_setting(params: Any, index: int = 0) -> tuple[np.ndarray, tuple[str, ...]]:
    """The pursuer's ``Q`` restricted to his uncertain parameters, and their names, for episode ``index``.

    ``params["Q"]`` is the ``2 x 2`` matrix over ``(rho_1, rho_2)`` or ``(speed, heading)`` with zero rows
    for certain parameters (:meth:`learngame.game.config.ScenarioConfig.Q_matrix`); ``Q = 0`` gives ``((), ())``.
    """
    from learngame.game.config import CARTESIAN, POLAR

    Q = to_numpy(params["Q"][index])
    space = POLAR if bool(params["polar"][index]) else CARTESIAN
    idx = [i for i in range(2) if Q[i, i] != 0]
    return Q[np.ix_(idx, idx)], tuple(space[i] for i in idx)


def _q_text(q: np.ndarray) -> str:
    if q.size and np.allclose(q, q[0, 0] * np.eye(len(q))):
        return f"{q[0, 0]:g}"
    return "[" + ", ".join("[" + ", ".join(f"{v:g}" for v in row) + "]" for row in q) + "]"


def game_label(pursuer: str, evader: str, params: Any = None, index: int = 0, tex: bool = False) -> str:
    """Which games the players solve, e.g. ``P_r (Q=1, rho_2) vs E_o`` (``tex=True``: matplotlib mathtext).

    Strategy specs map to the paper's games: pursuer ``rhc`` -> ``P_o`` (``Q = 0``) or ``P_r`` (with ``Q`` and
    the uncertain parameters of episode ``index``), evader ``rhc`` -> ``E_o``, ``deceptive`` -> ``E_d``; the
    baselines keep their names and ``checkpoint:PATH`` reads ``learned (<file stem>)``.
    """
    q, names = risk_setting(params, index) if params is not None else (np.zeros((0, 0)), ())
    if tex:
        risk = f"$Q={_q_text(q)}$, " + ", ".join(PARAM_LABELS.get(n, n) for n in names) if names else ""
    else:
        risk = f"Q={_q_text(q)}, " + ", ".join(names) if names else ""

    def game(letter: str, sub: str) -> str:
        return rf"$\mathcal{{{letter}}}_{sub}$" if tex else f"{letter}_{sub}"

    def learned(spec: str) -> str:
        return f"learned ({Path(spec.split(':', 1)[1]).stem.replace('_', ' ' if tex else '_')})"

    if pursuer == "rhc":
        p = f"{game('P', 'r')} ({risk})" if risk else game("P", "o")
    elif pursuer.startswith("checkpoint:"):
        p = learned(pursuer) + (f" ({risk})" if risk else "")
    else:
        p = pursuer.replace("_", " ")
    e = {"rhc": game("E", "o"), "deceptive": game("E", "d")}.get(evader)
    if e is None:
        e = learned(evader) if evader.startswith("checkpoint:") else evader.replace("_", " ")
    return f"{p} vs {e}"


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
    ep: dict[str, Any] = {k: to_numpy(tr[k][:n]) for k in ("x_p", "x_e", "x_w", "x_w_nom", "t")}
    for k in ("lookahead_p", "lookahead_e", "lookahead_pe"):
        ep[k] = to_numpy(tr[k][:n]) if k in tr.keys() else None
    ep["n"] = n
    ep["outcome"] = int(tr["outcome"][-1])
    ep["r_o"] = float(params["r_o"][index])
    ep["eps"] = float(params["eps"][index])
    ep["x_w0"] = to_numpy(params["x_w0"][index])
    ep["params"] = params[index : index + 1]
    return ep


def _episode_limits(ep: dict[str, Any], margin: float = 0.3) -> tuple[float, float, float, float]:
    r = ep["r_o"]
    pts = [ep["x_p"], ep["x_e"], ep["x_e"] - ep["eps"], ep["x_e"] + ep["eps"]]
    for k in ("x_w", "x_w_nom"):
        pts += [ep[k] - r, ep[k] + r]
    pts += [ep["x_w0"][None] - r, ep["x_w0"][None] + r]
    for k in ("lookahead_p", "lookahead_e"):
        if ep[k] is not None:
            pts.append(ep[k].reshape(-1, 2))
    allp = np.concatenate(pts, 0)
    allp = allp[np.isfinite(allp).all(-1)]
    lo, hi = allp.min(0) - margin, allp.max(0) + margin
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def risk_rate_field(
    params: Any, t: float, limits: Sequence[float], grid: int = 121, relevance: str = "logistic"
) -> dict[str, np.ndarray] | None:
    """The pursuer's risk rate ``||vec S_gamma||_Q^2`` (eq. risk_measure's integrand) on a grid, at time ``t``.

    ``params`` holds one scenario (batch ``[1]``); ``S_gamma`` comes from
    :func:`learngame.game.sensitivity.pursuer_rcs` at every grid point as the pursuer's position, around the
    NOMINAL obstacle ``x_w0 + rho_bar t`` (what he knows), and is weighted by his ``Q``
    (:func:`learngame.game.sensitivity.risk_rate`). Returns ``None`` when ``Q = 0`` (game P_o: no risk term);
    otherwise ``x1 [G]``, ``x2 [G]``, ``rate [G, G]`` (row = x2 index; NaN inside the nominal obstacle).
    """
    import torch

    from learngame.game.dynamics import constraint_g, nominal_obstacle
    from learngame.game.sensitivity import pursuer_rcs, risk_rate

    p = params.to("cpu")
    Q = p["Q"][0].to(torch.float64)
    if not bool((Q != 0).any()):
        return None
    kw = dict(dtype=torch.float64)
    x1 = torch.linspace(limits[0], limits[1], grid, **kw)
    x2 = torch.linspace(limits[2], limits[3], grid, **kw)
    X2, X1 = torch.meshgrid(x2, x1, indexing="ij")
    x_p = torch.stack([X1, X2], -1)
    rho_bar = p["rho_bar"][0].to(torch.float64)
    centre = nominal_obstacle(p["x_w0"][0].to(torch.float64), rho_bar, float(t))
    x_w = centre.expand_as(x_p)
    r_o = float(p["r_o"][0])
    S = pursuer_rcs(x_p, x_w, rho_bar.expand_as(x_p), torch.full(X1.shape, float(t), **kw), r_o,
                    torch.full(X1.shape, bool(p["polar"][0])), relevance)
    rate = risk_rate(S, Q.expand(*X1.shape, 2, 2))
    rate = torch.where(constraint_g(x_p, x_w, r_o) > 0, torch.nan, rate)
    return {"x1": x1.numpy(), "x2": x2.numpy(), "rate": rate.numpy()}


# --------------------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------------------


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
    eps: float | None = None,
) -> set[str]:
    """Draw one frame: paths ``[K, 2]`` up to the current sample (last row), obstacles, look-aheads.

    ``eps`` draws the capture disc around the evader. Returns the names of the legend entries drawn.
    """
    drawn = {"pursuer", "evader"}
    if x_w0 is not None:
        ax.add_patch(Circle(tuple(x_w0), r_o, fill=False, ls="--", lw=1.2, ec=INITIAL_COLOR, zorder=1))
        drawn.add("initial")
    if x_w_nom is not None:
        ax.add_patch(Circle(tuple(x_w_nom), r_o, fill=False, ls="-", lw=1.6, ec=NOMINAL_COLOR, zorder=2))
        drawn.add("nominal")
    if x_w_true is not None:
        ax.add_patch(Circle(tuple(x_w_true), r_o, fill=False, ls="-", lw=1.6, ec=TRUE_COLOR, zorder=2))
        drawn.add("true")
    if eps is not None:
        ax.add_patch(Circle(tuple(path_e[-1]), eps, fill=True, fc=EVADER_COLOR, alpha=0.12, ec=EVADER_COLOR,
                            ls=":", lw=1.0, zorder=2, gid="capture_radius"))
        drawn.add("capture_radius")
    for path, la, color in ((path_p, lookahead_p, PURSUER_COLOR), (path_e, lookahead_e, EVADER_COLOR)):
        if la is not None:
            la = np.concatenate([path[-1:], la], 0)
            ax.plot(la[:, 0], la[:, 1], "-", color=LOOKAHEAD_COLOR, lw=1.3, marker=".", ms=3, zorder=3)
            drawn.add("lookahead")
        ax.plot(path[:, 0], path[:, 1], "-", color=color, lw=linewidth, zorder=4)
        ax.plot(*path[0], "o", mfc="none", mec=color, ms=markersize, zorder=5)
        ax.plot(*path[-1], "o", color=color, ms=markersize, zorder=5)
    if lookahead_pe is not None:
        la = np.concatenate([path_e[-1:], lookahead_pe], 0)
        ax.plot(la[:, 0], la[:, 1], ":", color=LOOKAHEAD_COLOR, lw=1.0, zorder=3)
        drawn.add("prediction")
    return drawn


def _event_point(ep: dict[str, Any]) -> np.ndarray | None:
    """Where the game's event happened (the pursuer for capture and his collision, the evader for hers)."""
    name = Outcome.name_of(ep["outcome"])
    if name in ("capture", "pursuer_collision"):
        return ep["x_p"][-1]
    if name == "evader_collision":
        return ep["x_e"][-1]
    return None


def _legend_handles(drawn: set[str], ep: dict[str, Any] | None = None) -> list[Any]:
    """Legend entries for exactly the elements in ``drawn``, in a fixed order."""
    entries = [
        ("pursuer", Line2D([], [], color=PURSUER_COLOR, marker="o", label="pursuer")),
        ("evader", Line2D([], [], color=EVADER_COLOR, marker="o", label="evader")),
        ("capture_radius", Line2D([], [], color=EVADER_COLOR, ls=":", marker="o", mfc=(1, 0, 0, 0.12), ms=10,
                                  lw=0, label=r"capture radius $\varepsilon$")),
        ("nominal", Line2D([], [], color=NOMINAL_COLOR, lw=1.6, label="nominal obstacle")),
        ("true", Line2D([], [], color=TRUE_COLOR, lw=1.6, label="true obstacle")),
        ("initial", Line2D([], [], color=INITIAL_COLOR, lw=1.2, ls="--", label="initial obstacle")),
        ("lookahead", Line2D([], [], color=LOOKAHEAD_COLOR, lw=1.3, label="look-ahead")),
        ("prediction", Line2D([], [], color=LOOKAHEAD_COLOR, lw=1.0, ls=":", label="pursuer's evader prediction")),
        ("risk", Patch(fc="0.6", ec="none", label=r"pursuer's risk rate $\|\mathrm{vec}\, S_\gamma\|_Q^2$")),
    ]
    handles = [h for name, h in entries if name in drawn]
    if "event" in drawn and ep is not None:
        label = f"{Outcome.name_of(ep['outcome'])} at t = {ep['t'][-1]:.2f} {TIME_UNIT}"
        handles.append(Line2D([], [], color=EVENT_COLOR, marker="*", ms=11, lw=0, label=label))
    return handles


def label_axes(ax: Any) -> None:
    ax.set_xlabel(f"$x_1$ [{LENGTH_UNIT}]")
    ax.set_ylabel(f"$x_2$ [{LENGTH_UNIT}]")


def _draw_sample(
    ax: Any, ep: dict[str, Any], k: int, limits: tuple[float, float, float, float],
    risk: dict[str, np.ndarray] | None = None, vmax: float | None = None,
) -> tuple[set[str], Any]:
    """Panel at sample ``k``; no look-ahead at a terminal sample (the strategies did not act there).

    Returns the legend entries drawn and the risk underlay's image (``None`` when not drawn).
    """
    terminal = k == ep["n"] - 1 and ep["outcome"] != 0
    la = {name: (None if terminal or ep[name] is None else ep[name][k]) for name in ("lookahead_p", "lookahead_e",
                                                                                       "lookahead_pe")}
    image = None
    if risk is not None:
        image = ax.imshow(risk["rate"], extent=(risk["x1"][0], risk["x1"][-1], risk["x2"][0], risk["x2"][-1]),
                          origin="lower", cmap=RISK_CMAP, vmin=0.0, vmax=vmax or None, alpha=0.6, zorder=0,
                          interpolation="bilinear", gid="risk_underlay")
    drawn = _draw_scene(
        ax, ep["x_p"][: k + 1], ep["x_e"][: k + 1], ep["x_w_nom"][k], ep["x_w"][k], ep["r_o"], ep["x_w0"],
        la["lookahead_p"], la["lookahead_e"], la["lookahead_pe"], eps=ep["eps"],
    )
    if risk is not None:
        drawn.add("risk")
    point = _event_point(ep) if terminal else None
    if point is not None:
        ax.plot(*point, "*", color=EVENT_COLOR, ms=13, mec="white", mew=0.8, zorder=6, gid="event_point")
        drawn.add("event")
    ax.set_xlim(limits[0], limits[1])
    ax.set_ylim(limits[2], limits[3])
    ax.set_aspect("equal", adjustable="box")
    label_axes(ax)
    ax.grid(True, lw=0.3, alpha=0.5)
    return drawn, image


def _panel_size(limits: tuple[float, float, float, float], width: float = 4.0) -> tuple[float, float]:
    dx, dy = limits[1] - limits[0], limits[3] - limits[2]
    return width, float(np.clip(width * dy / max(dx, 1e-9), 1.2, 1.6 * width))


def _risk_fields(ep: dict[str, Any], ks: Sequence[int], limits: Sequence[float], relevance: str,
                 grid: int = 121) -> tuple[list[dict[str, np.ndarray] | None], float]:
    """Risk underlays at samples ``ks`` and their common colour scale (max over the panels)."""
    fields = [risk_rate_field(ep["params"], float(ep["t"][k]), limits, grid, relevance) for k in ks]
    vmax = max((float(np.nanmax(f["rate"], initial=0.0)) for f in fields if f is not None), default=0.0)
    return fields, vmax


def _default_title(ep: dict[str, Any]) -> str:
    return f"{Outcome.name_of(ep['outcome'])} at t = {ep['t'][-1]:.2f} {TIME_UNIT}"


def _risk_colorbar(fig: Figure, image: Any, axes: Any) -> None:
    if image is not None:
        fig.colorbar(image, ax=axes, label=r"risk rate $\|\mathrm{vec}\, S_\gamma\|_Q^2$", shrink=0.85, pad=0.02)


def snapshots_figure(
    traj: Any, params: Any, index: int, times: Sequence[float], title: str | None = None,
    relevance: str = "logistic", risk: bool = True,
) -> Figure:
    """Paper-style snapshots of episode ``index``: one panel per time in ``times`` (nearest sample).

    Each panel shows the paths up to that sample, the nominal (blue) / true (red) / initial (dashed
    black) obstacle, the capture disc around the evader, the players' look-ahead plans (green) when the
    trajectory holds them, the event point in the last sample's panel and, for a desensitized pursuer,
    his risk-rate underlay at the panel's time (``risk=False`` leaves it out; colour scale shared by the
    panels). All panels share the axes limits of the whole episode and an equal aspect.
    """
    times = [float(t) for t in times]
    if not times:
        raise ValueError("snapshots: give at least one time")
    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits)
    ks = [int(np.argmin(np.abs(ep["t"] - t))) for t in times]
    fields, vmax = _risk_fields(ep, ks, limits, relevance) if risk else ([None] * len(ks), 0.0)
    fig = new_figure(w * len(times) + 0.8, h + 1.3, layout="constrained")
    axes = fig.subplots(1, len(times), squeeze=False)[0]
    drawn: set[str] = set()
    image = None
    for ax, k, field in zip(axes, ks, fields):
        d, im = _draw_sample(ax, ep, k, limits, field, vmax)
        drawn |= d
        image = image or im
        ax.set_title(f"t = {ep['t'][k]:.1f} {TIME_UNIT}")
    _risk_colorbar(fig, image, list(axes))
    handles = _legend_handles(drawn, ep)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), 5), fontsize=8, frameon=False)
    fig.suptitle(title if title is not None else _default_title(ep))
    return fig


def plot_snapshots(
    traj: Any, params: Any, index: int, times: Sequence[float], path: str | Path, title: str | None = None,
    relevance: str = "logistic", risk: bool = True,
) -> Path:
    """:func:`snapshots_figure` saved as a PNG; returns the path."""
    return save(snapshots_figure(traj, params, index, times, title, relevance, risk), path)


def episode_figure(
    traj: Any, params: Any, index: int, title: str | None = None, relevance: str = "logistic", risk: bool = True
) -> Figure:
    """The whole episode ``index`` in one panel (final frame): full paths, final obstacles, event point."""
    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits, 5.0)
    k = ep["n"] - 1
    fields, vmax = _risk_fields(ep, [k], limits, relevance) if risk else ([None], 0.0)
    fig = new_figure(w + 0.8, h + 1.6, layout="constrained")
    ax = fig.subplots()
    drawn, image = _draw_sample(ax, ep, k, limits, fields[0], vmax)
    _risk_colorbar(fig, image, ax)
    handles = _legend_handles(drawn, ep)
    fig.legend(handles=handles, loc="outside lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(title if title is not None else _default_title(ep), fontsize=10)
    ax.set_title(f"t = {ep['t'][k]:.2f} {TIME_UNIT}", fontsize=9)
    return fig


def plot_episode(
    traj: Any, params: Any, index: int, path: str | Path, title: str | None = None, relevance: str = "logistic",
    risk: bool = True,
) -> Path:
    """:func:`episode_figure` saved as a PNG; returns the path."""
    return save(episode_figure(traj, params, index, title, relevance, risk), path)


def episode_gif(
    traj: Any, params: Any, index: int, path: str | Path, fps: int = 10, max_frames: int = 80, dpi: int = GIF_DPI,
    title: str | None = None, relevance: str = "logistic", risk: bool = True,
) -> Path:
    """Animated GIF of episode ``index`` via matplotlib's ``PillowWriter``, with the legend below the panel.

    At most ``max_frames`` evenly spaced samples (always including the last) at ``dpi`` (at least 100, so
    the text stays legible); the risk underlay follows the frame's time on a fixed colour scale.
    """
    from matplotlib.animation import PillowWriter

    if dpi < GIF_DPI:
        raise ValueError(f"dpi: a GIF needs at least {GIF_DPI} dpi to stay legible, got {dpi}")
    ep = _episode(traj, params, index)
    limits = _episode_limits(ep)
    w, h = _panel_size(limits, 5.0)
    n = ep["n"]
    ks = [int(k) for k in np.unique(np.linspace(0, n - 1, min(n, max_frames)).round().astype(int))]
    fields, vmax = _risk_fields(ep, ks, limits, relevance, grid=81) if risk else ([None] * len(ks), 0.0)
    # One legend for the whole animation (fixed, so the layout does not jump): what any frame draws.
    drawn_all = {"pursuer", "evader", "capture_radius", "nominal", "true", "initial"}
    drawn_all |= {"lookahead"} if any(ep[k] is not None for k in ("lookahead_p", "lookahead_e")) else set()
    drawn_all |= {"prediction"} if ep["lookahead_pe"] is not None else set()
    drawn_all |= {"risk"} if any(f is not None for f in fields) else set()
    drawn_all |= {"event"} if _event_point(ep) is not None and ep["outcome"] != 0 else set()
    fig = new_figure(w, h + 1.5, layout="constrained")
    ax = fig.subplots()
    fig.legend(handles=_legend_handles(drawn_all, ep), loc="outside lower center", ncol=3, fontsize=7, frameon=False)
    fig.suptitle(title if title is not None else _default_title(ep), fontsize=9)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = PillowWriter(fps=fps)
    with writer.saving(fig, str(path), dpi):
        for k, field in zip(ks, fields):
            ax.clear()
            _draw_sample(ax, ep, k, limits, field, vmax)
            ax.set_title(f"t = {ep['t'][k]:.1f} {TIME_UNIT}" + (f"  {Outcome.name_of(ep['outcome'])}" if k == n - 1
                                                                else ""), fontsize=9)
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
    label: str | None = None,
) -> np.ndarray:
    """One RGB frame ``uint8 [size, size, 3]`` of the game (the gymnasium views' ``render_mode="rgb_array"``).

    ``x_p, x_e, x_w_nom, x_w_true, x_w0`` are 2-vectors (tensors or arrays; ``x_w_nom``/``x_w_true``
    may be ``None``), ``path_p/path_e`` optional ``[K, 2]`` histories, ``extent`` optional
    ``(x1_min, x1_max, x2_min, x2_max)``; by default a square around all drawn objects. ``label``: a line of
    text at the top of the frame (e.g. the time and the outcome).
    """
    pts = [to_numpy(x_p).reshape(1, 2), to_numpy(x_e).reshape(1, 2)]
    pp = to_numpy(path_p).reshape(-1, 2) if path_p is not None else pts[0]
    pe = to_numpy(path_e).reshape(-1, 2) if path_e is not None else pts[1]
    pp = np.concatenate([pp, pts[0]], 0) if path_p is not None else pp
    pe = np.concatenate([pe, pts[1]], 0) if path_e is not None else pe
    nom = to_numpy(x_w_nom).reshape(2) if x_w_nom is not None else None
    tru = to_numpy(x_w_true).reshape(2) if x_w_true is not None else None
    w0 = to_numpy(x_w0).reshape(2) if x_w0 is not None else None
    r_o = float(r_o)
    if extent is None:
        allp = [pp, pe] + [c[None] + s * r_o for c in (nom, tru, w0) if c is not None for s in (-1, 1)]
        allp = np.concatenate(allp, 0)
        c, half = (allp.max(0) + allp.min(0)) / 2, float((allp.max(0) - allp.min(0)).max()) / 2 + 0.3
        extent = (c[0] - half, c[0] + half, c[1] - half, c[1] + half)
    fig = new_figure(size / 100, size / 100, dpi=100)
    ax = fig.add_axes((0, 0, 1, 1))
    _draw_scene(ax, pp, pe, nom, tru, r_o, w0, linewidth=1.2, markersize=4)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()
    if label:
        ax.text(0.5, 0.98, label, transform=ax.transAxes, ha="center", va="top", fontsize=8)
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3]).astype(np.uint8)
