"""Event detection: exact in-step crossings against a fine-substep oracle, precedence, referee."""

from __future__ import annotations

import torch

from learngame.game.config import ScenarioConfig
from learngame.game.events import Outcome, detect_events, first_crossing_time
from learngame.game.referee import initial_state, referee_step
from learngame.game.scenario import scenario_params

D = torch.float64


def _oracle_first_time(d0, dd, radius, horizon, substeps=20000):
    tau = torch.linspace(0, 1, substeps + 1, dtype=D) * horizon
    dist = torch.linalg.vector_norm(d0[:, None, :] + tau[None, :, None] * dd[:, None, :], dim=-1)
    inside = dist <= radius
    first = torch.where(inside.any(1), tau[inside.float().argmax(1)], torch.full((d0.shape[0],), float("inf"), dtype=D))
    return first


def test_first_crossing_time_matches_fine_substep_oracle():
    B, h, R = 400, 0.2, 0.75
    d0 = 1.2 * torch.randn(B, 2, dtype=D)
    dd = 8 * torch.randn(B, 2, dtype=D)
    exact = first_crossing_time(d0, dd, R, h)
    oracle = _oracle_first_time(d0, dd, R, h)
    hit = torch.isfinite(oracle)
    assert hit.sum() > 50 and (~hit).sum() > 50, "test set should contain both hits and misses"
    # The oracle sees a crossing only at substeps: agree on hit/miss except within one substep of tangency.
    assert bool((torch.isfinite(exact) == hit).float().mean() > 0.99)
    both = hit & torch.isfinite(exact)
    assert bool(((exact[both] - oracle[both]).abs() <= h / 20000 + 1e-12).all())
    assert bool((oracle[both] >= exact[both] - 1e-12).all()), "exact time is never later than the oracle's"


def test_already_inside_is_time_zero_and_receding_is_a_miss():
    d0 = torch.tensor([[0.1, 0.0], [2.0, 0.0]], dtype=D)
    dd = torch.tensor([[5.0, 0.0], [1.0, 0.0]], dtype=D)
    t = first_crossing_time(d0, dd, 0.5, 1.0)
    assert t[0] == 0 and torch.isinf(t[1])


def _step_inputs(**over):
    base = dict(
        x_p=torch.tensor([[0.0, 0.0]], dtype=D), x_e=torch.tensor([[5.0, 0.0]], dtype=D),
        x_w=torch.tensor([[0.0, 5.0]], dtype=D), u=torch.tensor([[1.0, 0.0]], dtype=D),
        v=torch.tensor([[0.6, 0.0]], dtype=D), rho=torch.tensor([[0.0, 0.0]], dtype=D),
        t=torch.tensor([0.0], dtype=D), dt=torch.tensor([0.1], dtype=D), eps=torch.tensor([0.3], dtype=D),
        r_o=torch.tensor([0.75], dtype=D), t_max=torch.tensor([10.0], dtype=D),
    )
    base.update(over)
    return base


def test_continuous_mode_catches_a_collision_between_samples_that_discrete_misses():
    # Pursuer at speed 10 crosses a tiny obstacle in the middle of the step; both samples are outside.
    kw = _step_inputs(u=torch.tensor([[10.0, 0.0]], dtype=D), x_w=torch.tensor([[0.5, 0.0]], dtype=D),
                      r_o=torch.tensor([0.2], dtype=D), x_e=torch.tensor([[50.0, 0.0]], dtype=D))
    out_d, _ = detect_events(**kw, mode="discrete")
    out_c, t_c = detect_events(**kw, mode="continuous")
    assert out_d.item() == Outcome.running
    assert out_c.item() == Outcome.pursuer_collision
    torch.testing.assert_close(t_c, torch.tensor([0.03], dtype=D))


def test_precedence_when_events_share_an_instant():
    # Capture and pursuer collision at the same sample: capture wins; collisions outrank timeout.
    kw = _step_inputs(x_e=torch.tensor([[0.1, 0.0]], dtype=D), x_w=torch.tensor([[0.1, 0.0]], dtype=D),
                      v=torch.zeros(1, 2, dtype=D), t=torch.tensor([9.9], dtype=D))
    for mode in ("discrete", "continuous"):
        out, _ = detect_events(**kw, mode=mode)
        assert out.item() == Outcome.capture
    kw = _step_inputs(x_w=torch.tensor([[0.6, 0.0]], dtype=D), t=torch.tensor([9.9], dtype=D))
    out, _ = detect_events(**kw, mode="discrete")
    assert out.item() == Outcome.pursuer_collision
    out, t_ev = detect_events(**_step_inputs(t=torch.tensor([9.9], dtype=D)), mode="discrete")
    assert out.item() == Outcome.timeout and abs(t_ev.item() - 10.0) < 1e-12


def test_referee_stops_at_event_time_and_freezes_finished_games():
    cfg = ScenarioConfig(x_p0=(0.0, 0.0), x_e0=(1.0, 0.0), x_w0=(5.0, 5.0), rho=[0.0, 0.0], rho_bar=[0.0, 0.0])
    params = scenario_params(cfg, 1)
    s = initial_state(params)
    u = torch.tensor([[1.0, 0.0]], dtype=D)
    v = torch.tensor([[-0.6, 0.0]], dtype=D)
    for _ in range(5):
        s = referee_step(s, params, u, v, "continuous")
    # closing speed 1.6, initial gap 1.0, capture at gap 0.3: t = 0.7 / 1.6
    assert s["outcome"].item() == Outcome.capture
    torch.testing.assert_close(s["t"], torch.tensor([0.7 / 1.6], dtype=D))
    torch.testing.assert_close(s["x_p"], torch.tensor([[0.7 / 1.6, 0.0]], dtype=D))
    frozen = referee_step(s, params, u, v, "continuous")
    torch.testing.assert_close(frozen["x_p"], s["x_p"])
    assert frozen["step"].item() == s["step"].item()


def test_referee_clearance_is_the_exact_minimum_over_the_segment_in_continuous_mode():
    cfg = ScenarioConfig(x_p0=(-1.0, 1.0), x_e0=(10.0, 0.0), x_w0=(0.0, 0.0), r_o=0.5,
                         rho=[0.0, 0.0], rho_bar=[0.0, 0.0], dt=2.0)
    params = scenario_params(cfg, 1)
    s = referee_step(initial_state(params), params, torch.tensor([[1.0, 0.0]], dtype=D),
                     torch.tensor([[0.6, 0.0]], dtype=D), "continuous")  # the evader runs off
    torch.testing.assert_close(s["clear_p"], torch.tensor([0.5], dtype=D))  # closest approach (0, 1)
    s_d = referee_step(initial_state(params), params, torch.tensor([[1.0, 0.0]], dtype=D),
                       torch.tensor([[0.6, 0.0]], dtype=D), "discrete")
    torch.testing.assert_close(s_d["clear_p"], torch.tensor([2**0.5 - 0.5], dtype=D))  # samples only


def test_touching_the_obstacle_is_not_a_collision_but_touching_the_capture_disc_is_capture():
    # starting exactly on the circle and moving away, and a tangent graze: g = 0 is feasible (g <= 0)
    # (numbers exact in binary, so the tangent's discriminant is exactly 0)
    d0 = torch.tensor([[0.75, 0.0], [-0.5, 0.75]], dtype=D)
    dd = torch.tensor([[1.0, 0.0], [1.0, 0.0]], dtype=D)
    assert bool(torch.isinf(first_crossing_time(d0, dd, 0.75, 1.0, strict=True)).all())
    torch.testing.assert_close(first_crossing_time(d0, dd, 0.75, 1.0), torch.tensor([0.0, 0.5], dtype=D))
    kw = _step_inputs(x_w=torch.tensor([[0.5, -0.75]], dtype=D), x_e=torch.tensor([[50.0, 0.0]], dtype=D),
                      dt=torch.tensor([1.0], dtype=D))
    out, _ = detect_events(**kw, mode="continuous")
    assert out.item() == Outcome.running
