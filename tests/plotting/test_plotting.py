"""learngame.plotting: figures are produced and show what they should; the RCS field equals the sensitivity
module and the paper; the evaluation figures keep their labels inside the panels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image
from tensordict import TensorDict

from learngame.game.config import load_game_config
from learngame.game.dynamics import rollout_positions
from learngame.game.scenario import scenario_params
from learngame.game.sensitivity import pursuer_rcs
from learngame.plotting.rcs import compare_models, plot_rcs_field, rcs_norm_field
from learngame.plotting.scene import episode_gif, plot_episode, plot_snapshots, render_frame
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


class _Plan(PurePursuit):
    """Pure pursuit that exposes a 5-step constant-heading look-ahead (for the green curves)."""

    def act(self, info: TensorDict) -> TensorDict:
        out = super().act(info)
        out["lookahead"] = rollout_positions(info["x_p"], out["action"].unsqueeze(-2).expand(-1, 5, 2), info["dt"])
        return out


class _FleePlan(Flee):
    def act(self, info: TensorDict) -> TensorDict:
        out = super().act(info)
        out["lookahead"] = rollout_positions(info["x_e"], out["action"].unsqueeze(-2).expand(-1, 5, 2), info["dt"])
        return out


@pytest.fixture(scope="module")
def default_cfg():
    return load_game_config(CONFIGS / "default.yaml")


@pytest.fixture(scope="module")
def episodes(default_cfg):
    params = scenario_params(default_cfg.scenario, 2)
    plain = simulate(params, PurePursuit(), Flee())
    planned = simulate(params, _Plan(), _FleePlan())
    return params, plain, planned


def _png(path: Path) -> np.ndarray:
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 1000
    return np.asarray(Image.open(path).convert("RGB"))


def _green_pixels(img: np.ndarray) -> int:
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return int(((g > 100) & (r < 60) & (b < 60)).sum())


def test_snapshots_episode_and_gif(tmp_path, episodes):
    params, plain, planned = episodes
    a = _png(plot_snapshots(plain, params, 0, [0.4, 1.0, 1.6], tmp_path / "plain.png"))
    b = _png(plot_snapshots(planned, params, 1, [0.4, 1.0, 1.6], tmp_path / "planned.png", title="x"))
    assert a.shape[1] > 2 * a.shape[0]  # three panels side by side
    # the look-ahead plans are drawn green only when the trajectory holds them
    assert _green_pixels(a) == 0
    assert _green_pixels(b) > 50
    e = _png(plot_episode(plain, params, 0, tmp_path / "episode.png"))
    assert e.shape[2] == 3 and e.std() > 10
    gif = episode_gif(plain, params, 0, tmp_path / "ep.gif", fps=5)
    im = Image.open(gif)
    n_valid = int(plain["step"][0, -1]) + 1
    assert im.format == "GIF" and im.n_frames == n_valid  # short episode: one frame per sample
    with pytest.raises(ValueError, match="snapshots"):
        plot_snapshots(plain, params, 0, [], tmp_path / "none.png")
    with pytest.raises(ValueError, match="index"):
        plot_episode(plain, params, 5, tmp_path / "none.png")


def test_render_frame_places_players(default_cfg):
    extent = (-1.0, 5.0, -2.0, 4.0)
    x_p, x_e = np.array([0.0, 0.0]), np.array([3.0, 0.0])
    img = render_frame(x_p, x_e, torch.tensor([2.0, 1.15]), torch.tensor([2.0, 0.9]), 0.75, x_w0=[2.0, 1.15],
                       extent=extent, size=200)
    assert img.shape == (200, 200, 3) and img.dtype == np.uint8

    def pixel(x):  # data -> (row, col) of the image
        col = (x[0] - extent[0]) / (extent[1] - extent[0]) * 200
        row = (extent[3] - x[1]) / (extent[3] - extent[2]) * 200
        return img[int(row) - 2: int(row) + 3, int(col) - 2: int(col) + 3].reshape(-1, 3).astype(int)

    p, e = pixel(x_p), pixel(x_e)
    assert ((p[:, 2] > 150) & (p[:, 0] < 80)).any(), "pursuer marker is blue"
    assert ((e[:, 0] > 150) & (e[:, 2] < 80)).any(), "evader marker is red"
    far = pixel([-0.5, 3.5])
    assert (far > 240).all(), "empty space is white"
    auto = render_frame(x_p, x_e, None, None, 0.75)
    assert auto.shape == (256, 256, 3)


def _logistic_gamma(g: np.ndarray) -> np.ndarray:
    s = 1.0 / (1.0 + np.exp(-np.minimum(g, 0.0)))
    return s * (1.0 - s)


@pytest.mark.parametrize("model", [("rho_1", "rho_2"), ("rho_1",), ("rho_2",)])
def test_rcs_field_equals_sensitivity_and_paper(default_cfg, model):
    sc = default_cfg.scenario
    t = 10.0
    f = rcs_norm_field(sc, t, grid=41, uncertainty=model)
    centre = np.array(sc.x_w0) + t * np.array(sc.rho_bar.cartesian())
    np.testing.assert_allclose(f["centre"], centre, atol=1e-12)
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 41, size=(25, 2))
    mask = torch.tensor([n in model for n in ("rho_1", "rho_2")], dtype=torch.float64)
    for i, j in idx:
        x = torch.tensor([f["x1"][j], f["x2"][i]], dtype=torch.float64)
        # (a) the sensitivity module called point by point
        S = pursuer_rcs(x, torch.tensor(centre), torch.tensor(sc.rho_bar.cartesian()), t, sc.r_o)
        assert f["norm"][i, j] == pytest.approx(float(torch.linalg.vector_norm(S[0] * mask)), rel=1e-12, abs=1e-15)
        # (b) independent reference: autograd of g(rho) = r_o^2 - |x - (x_w0 + rho t)|^2, logistic relevance
        rho = torch.tensor(sc.rho_bar.cartesian(), dtype=torch.float64, requires_grad=True)
        g = sc.r_o**2 - ((x - (torch.tensor(sc.x_w0, dtype=torch.float64) + rho * t)) ** 2).sum()
        (dg,) = torch.autograd.grad(g, rho)
        ref = _logistic_gamma(g.detach().numpy()) * np.linalg.norm(dg.numpy() * mask.numpy())
        assert f["norm"][i, j] == pytest.approx(float(ref), rel=1e-10, abs=1e-15)
        assert f["inside"][i, j] == (np.linalg.norm(x.numpy() - centre) < sc.r_o)


def test_rcs_field_shapes_as_in_paper(default_cfg):
    """Fig. RCS_norm: concentric contours when both components are uncertain; with rho_1 only, zero on the
    x_2-axis through the centre, two poles on the x_1-axis, symmetric; rho_2 only is its transpose."""
    sc = default_cfg.scenario
    G, c = 61, 30
    both = rcs_norm_field(sc, 10.0, G, uncertainty=("rho_1", "rho_2"))["norm"]
    one = rcs_norm_field(sc, 10.0, G, uncertainty=("rho_1",))
    two = rcs_norm_field(sc, 10.0, G, uncertainty=("rho_2",))["norm"]
    n1 = one["norm"]
    assert np.abs(one["x1"][c] - one["centre"][0]) < 1e-12
    assert np.all(n1[:, c] == 0.0)  # no penalty on the axis of no uncertainty
    np.testing.assert_allclose(n1, n1[:, ::-1], rtol=1e-9, atol=1e-12)  # symmetric about the x_2-axis
    np.testing.assert_allclose(n1, n1[::-1, :], rtol=1e-9, atol=1e-12)  # and about the x_1-axis
    pole = np.unravel_index(np.argmax(np.where(one["inside"], -1, n1)), n1.shape)
    assert pole[0] == c and pole[1] != c  # poles on the x_1-axis through the centre
    np.testing.assert_allclose(two, n1.T, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(both, both.T, rtol=1e-9, atol=1e-12)  # radial: depends on the radius only
    np.testing.assert_allclose(both, both[::-1, ::-1], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(both**2, n1**2 + two**2, rtol=1e-9, atol=1e-12)
    assert n1.max() > 1.0 and np.all(both >= n1 - 1e-12)
    # far from the obstacle the relevance (and the field) fades
    assert both[0, 0] < 1e-3 * both.max()


def test_rcs_field_polar_poles(default_cfg):
    """Eqs. Sg_speed / Sg_heading: speed-only poles along rho_bar, heading-only poles orthogonal to it."""
    sc = default_cfg.scenario  # rho_bar = [0, -0.25]: heading -90 deg, along the x_2-axis
    G, c = 41, 20
    speed = rcs_norm_field(sc, 10.0, G, uncertainty=("speed",))["norm"]
    heading = rcs_norm_field(sc, 10.0, G, uncertainty=("heading",))["norm"]
    assert np.abs(speed[c, :]).max() < 1e-12  # vanishes across the velocity (x_1-line through the centre)
    assert np.abs(heading[:, c]).max() < 1e-12  # vanishes along the velocity
    np.testing.assert_allclose(heading, 0.25 * speed.T, rtol=1e-6, atol=1e-12)  # |rho| = 0.25 scales dg/dpsi


def test_plot_rcs_field_png(tmp_path, default_cfg):
    sc = default_cfg.scenario
    img = _png(plot_rcs_field(sc, 10.0, tmp_path / "rcs.png", grid=61, compare=True))
    assert img.shape[1] > 1.5 * img.shape[0]  # two panels
    assert compare_models(sc) == [("rho_1", "rho_2"), ("rho_1",)]
    single = _png(plot_rcs_field(sc, 0.0, tmp_path / "zero.png", grid=21))  # t = 0: the field is zero
    assert single.size > 0
    with pytest.raises(ValueError, match="t:"):
        rcs_norm_field(sc, -1.0)
    with pytest.raises(ValueError, match="uncertainty"):
        rcs_norm_field(sc, 1.0, uncertainty=("rho_1", "speed"))


# ------------------------------------------------------------------------------------- figure elements


def _legend_labels(fig) -> list[str]:
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()] + [
        t.get_text() for ax in fig.axes if ax.get_legend() is not None for t in ax.get_legend().get_texts()]


def _by_gid(ax, gid):
    return [a for a in [*ax.patches, *ax.lines, *ax.images] if a.get_gid() == gid]


@pytest.fixture(scope="module")
def risky(default_cfg):
    """Fig. Desensi_NoDecept_1's scenario (Q = 1 on rho_2) with pure pursuit vs flee: the pursuer collides."""
    from dataclasses import replace

    sc = replace(default_cfg.scenario, Q=1.0)
    params = scenario_params(sc, 1)
    return params, simulate(params, _Plan(), Flee())


def test_snapshot_figure_draws_uncertainty_capture_radius_and_event(risky):
    from learngame.plotting.scene import game_label, snapshots_figure

    params, traj = risky
    title = game_label("rhc", "rhc", params, 0, tex=True) + ": pursuer_collision"
    fig = snapshots_figure(traj, params, 0, [0.4, 1.0, 1.6], title=title)
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(panels) == 3
    eps = float(params["eps"][0])
    for i, ax in enumerate(panels):
        assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel() and ax.get_title().endswith(" s")
        (disc,) = _by_gid(ax, "capture_radius")  # the capture disc around the evader's current position
        assert disc.radius == pytest.approx(eps)
        k = int(np.argmin(np.abs(traj["t"][0].numpy() - [0.4, 1.0, 1.6][i])))
        np.testing.assert_allclose(disc.center, traj["x_e"][0, k].numpy())
        (under,) = _by_gid(ax, "risk_underlay")  # Q = 1: the pursuer's risk rate around the nominal obstacle
        assert under.get_cmap().name == "Greys" and np.nanmax(under.get_array()) > 0
        events = _by_gid(ax, "event_point")
        assert len(events) == (1 if i == 2 else 0)  # the collision, in the panel of the last sample only
    np.testing.assert_allclose(np.c_[events[0].get_data()].ravel(), traj["x_p"][0, -1].numpy())
    # the colour scale is shared and covers the latest (largest) field
    vmaxes = {_by_gid(ax, "risk_underlay")[0].get_clim()[1] for ax in panels}
    assert len(vmaxes) == 1
    assert any(ax.get_label() == "<colorbar>" for ax in fig.axes)
    labels = _legend_labels(fig)
    assert labels == ["pursuer", "evader", r"capture radius $\varepsilon$", "nominal obstacle", "true obstacle",
                      "initial obstacle", "look-ahead", r"pursuer's risk rate $\|\mathrm{vec}\, S_\gamma\|_Q^2$",
                      "pursuer_collision at t = 1.60 s"]
    assert fig._suptitle.get_text() == r"$\mathcal{P}_r$ ($Q=1$, $\rho_2$) vs $\mathcal{E}_o$: pursuer_collision"


def test_legend_lists_only_what_is_drawn(episodes, default_cfg):
    """Q = 0 (P_o): no underlay, no colour bar; no look-ahead in the trajectory: no look-ahead entry;
    a timeout has no event point."""
    from dataclasses import replace

    from learngame.plotting.scene import episode_figure, snapshots_figure

    params, plain, _ = episodes
    fig = snapshots_figure(plain, params, 0, [0.4, 1.6])
    labels = _legend_labels(fig)
    assert not any("risk" in s or "look-ahead" in s or "prediction" in s for s in labels)
    assert not any(ax.get_label() == "<colorbar>" for ax in fig.axes)
    assert all(not _by_gid(ax, "risk_underlay") for ax in fig.axes)
    sc = replace(default_cfg.scenario, t_max=0.5)
    p = scenario_params(sc, 1)
    short = simulate(p, PurePursuit(), Flee())
    fig = episode_figure(short, p, 0)
    assert all(not _by_gid(ax, "event_point") for ax in fig.axes)
    labels = _legend_labels(fig)
    assert not any(" at t = " in s for s in labels) and "timeout at t = 0.50 s" in fig._suptitle.get_text()


def test_gif_is_legible_with_a_legend(tmp_path, risky):
    params, traj = risky
    gif = episode_gif(traj, params, 0, tmp_path / "ep.gif", max_frames=4)
    with Image.open(gif) as im:
        assert im.n_frames == 4 and im.size[0] >= 400 and im.size[1] >= 300  # >= 100 dpi
        im.seek(im.n_frames - 1)
        frame = np.asarray(im.convert("RGB"))
    # the legend sits below the panel: dark text pixels in the bottom rows
    assert (frame[-60:].min(-1) < 100).sum() > 100
    with pytest.raises(ValueError, match="dpi"):
        episode_gif(traj, params, 0, tmp_path / "small.gif", dpi=60)


def test_rcs_figure_uses_a_perceptual_map_and_an_unclipped_colour_bar(default_cfg):
    from learngame.plotting.rcs import rcs_figure

    sc = default_cfg.scenario
    fig = rcs_figure(sc, 10.0, grid=61, compare=True)
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    meshes = [c for ax in panels for c in ax.collections if hasattr(c, "get_cmap") and c.get_array() is not None
              and c.get_cmap().name == "viridis"]
    assert len(meshes) == 2 and not any(c.get_cmap().name == "jet" for ax in fig.axes for c in ax.collections)
    data_max = max(rcs_norm_field(sc, 10.0, 61, uncertainty=m)["norm"][
        ~rcs_norm_field(sc, 10.0, 61, uncertainty=m)["inside"]].max() for m in compare_models(sc))
    for c in meshes:
        lo, hi = c.get_clim()
        assert lo == 0.0 and hi == pytest.approx(data_max)  # the colour bar spans every value drawn
    (cbar,) = [ax for ax in fig.axes if ax.get_label() == "<colorbar>"]
    assert cbar.get_ylim()[1] == pytest.approx(data_max)
    assert all("[m]" in ax.get_xlabel() for ax in panels)


@pytest.mark.parametrize(
    "pursuer, evader, Q, unc, expect",
    [("rhc", "rhc", 1.0, ("rho_2",), "P_r (Q=1, rho_2) vs E_o"),
     ("rhc", "deceptive", 0.0, ("rho_2",), "P_o vs E_d"),
     ("rhc", "rhc", 2.5, ("heading",), "P_r (Q=2.5, heading) vs E_o"),
     ("rhc", "deceptive", 0.5, ("rho_1", "rho_2"), "P_r (Q=0.5, rho_1, rho_2) vs E_d"),
     ("pure_pursuit", "flee", 1.0, ("rho_2",), "pure pursuit vs flee"),
     ("checkpoint:checkpoints/pursuer_risk_dagger.pt", "rhc", 1.0, ("rho_1",),
      "learned (pursuer_risk_dagger) (Q=1, rho_1) vs E_o")],
)
def test_game_label_names_the_games(default_cfg, pursuer, evader, Q, unc, expect):
    from dataclasses import replace

    from learngame.plotting.scene import game_label

    params = scenario_params(replace(default_cfg.scenario, Q=Q, uncertainty=unc), 1)
    assert game_label(pursuer, evader, params) == expect


def test_tradeoff_labels_stay_inside_their_panel(tmp_path):
    from types import SimpleNamespace

    from learngame.evaluation.config import EntryConfig
    from learngame.plotting import evaluation as F

    qs = [0.0, 1.0, 2.0]
    entries = {"pursuer": {f"rhc (Q={q})": SimpleNamespace(config=EntryConfig(strategy="rhc", Q=q), spec="rhc")
                           for q in qs}, "evader": {"flee": None, "rhc": None}}

    def metric(lb, e):  # Q=2 sits at the top right corner of the panel
        q = float(lb.split("=")[1].rstrip(")"))
        r, c = 0.02 + 0.14 * q, 0.6 + 0.2 * q
        return {"pursuer_collision_rate": r, "pursuer_collision_lo": r - 0.01, "pursuer_collision_hi": r + 0.01,
                "capture_rate": c, "capture_lo": c - 0.02, "capture_hi": min(1.0, c + 0.02)}

    result = SimpleNamespace(entries=entries, metric=metric, index=lambda lb, e: 0)
    figs = []
    real = F.save
    F.save = lambda fig, path: figs.append(fig) or real(fig, path)
    try:
        assert F.tradeoff(result, tmp_path / "t.png") is not None
    finally:
        F.save = real
    fig = figs[0]
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        box = ax.get_window_extent(renderer)
        for t in ax.texts:
            tb = t.get_window_extent(renderer)
            assert box.x0 - 1 <= tb.x0 and tb.x1 <= box.x1 + 1 and box.y0 - 1 <= tb.y0 and tb.y1 <= box.y1 + 1, \
                (t.get_text(), tb, box)


def test_exploitability_bars_colour_each_kind_alike_in_both_panels(tmp_path, monkeypatch):
    """The win-rate panel has 'best fixed' first; the gap panel has not: a kind keeps its colour across the two."""
    import matplotlib.figure

    from learngame.plotting import exploit as plot_exploit

    row = {"player": "pursuer", "target": "T", "win": 0.5, "win_lo": 0.4, "win_hi": 0.6, "best_fixed_win": 0.4,
           "gap": 0.1, "gap_lo": -0.1, "gap_hi": 0.3}
    rows = [dict(row, kind=k) for k in ("learned", "planned", "best")]
    seen = {}
    real_save = plot_exploit.save

    def keep(fig: matplotlib.figure.Figure, path, **kw):
        for i, ax in enumerate(fig.axes):
            for c in ax.containers:
                if hasattr(c, "patches"):  # a BarContainer (the error bars are containers too)
                    seen[(i, c.get_label())] = tuple(c.patches[0].get_facecolor())
        return real_save(fig, path, **kw)

    monkeypatch.setattr(plot_exploit, "save", keep)
    assert plot_exploit.exploitability_bars(rows, tmp_path / "e.png").stat().st_size > 1000
    for k in ("learned", "planned", "best"):
        assert seen[(0, k)] == seen[(1, k)]
    assert len({seen[(0, k)] for k in ("best fixed", "learned", "planned", "best")}) == 4
