"""Sensitivities, relevance, RCS and risk against autograd, finite differences and hand-written loops."""

from __future__ import annotations

import math

import pytest
import torch

from learngame.game.dynamics import constraint_g, obstacle_position
from learngame.game.sensitivity import (
    RELEVANCE_FUNCTIONS,
    S_g_cartesian,
    S_g_polar,
    constant_velocity_world,
    constant_velocity_world_polar,
    constraint_sensitivity,
    constraint_sensitivity_generic,
    integrate_sensitivity,
    polar_to_cartesian,
    pursuer_rcs,
    rcs,
    relevance,
    rhc_risk,
    risk_integral,
    risk_rate,
)

D = torch.float64


def _instances(B=64):
    x_p = 3 * torch.randn(B, 2, dtype=D)
    x_w0 = torch.randn(B, 2, dtype=D)
    rho = 0.5 * torch.randn(B, 2, dtype=D)
    t = 10 * torch.rand(B, dtype=D)
    r_o = 0.5 + torch.rand(B, dtype=D)
    return x_p, x_w0, rho, t, r_o


def _g_of_rho(x_p, x_w0, t, r_o):
    return lambda rho: constraint_g(x_p, obstacle_position(x_w0, rho, t), r_o)


def test_cartesian_closed_form_matches_autograd_and_finite_differences():
    x_p, x_w0, rho, t, r_o = _instances()
    closed = S_g_cartesian(x_p, obstacle_position(x_w0, rho, t), t)[:, 0, :]
    g = _g_of_rho(x_p, x_w0, t, r_o)
    rho_req = rho.clone().requires_grad_(True)
    (auto,) = torch.autograd.grad(g(rho_req).sum(), rho_req)
    h = 1e-6
    fd = torch.stack(
        [(g(rho + h * e) - g(rho - h * e)) / (2 * h) for e in torch.eye(2, dtype=D)], dim=-1
    )
    torch.testing.assert_close(closed, auto, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(closed, fd, rtol=1e-6, atol=1e-6)


def test_polar_closed_form_matches_autograd_and_finite_differences():
    x_p, x_w0, rho, t, r_o = _instances()
    speed = torch.linalg.vector_norm(rho, dim=-1)
    psi = torch.atan2(rho[:, 1], rho[:, 0])
    closed = S_g_polar(x_p, obstacle_position(x_w0, rho, t), rho, t)[:, 0, :]

    def g(sp, ps):
        return constraint_g(x_p, obstacle_position(x_w0, polar_to_cartesian(sp, ps), t), r_o)

    sp, ps = speed.clone().requires_grad_(True), psi.clone().requires_grad_(True)
    auto = torch.stack(torch.autograd.grad(g(sp, ps).sum(), (sp, ps)), dim=-1)
    h = 1e-6
    fd = torch.stack(
        [(g(speed + h, psi) - g(speed - h, psi)) / (2 * h), (g(speed, psi + h) - g(speed, psi - h)) / (2 * h)], -1
    )
    torch.testing.assert_close(closed, auto, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(closed, fd, rtol=1e-6, atol=1e-6)


def test_constraint_sensitivity_selects_parametrisation_per_instance():
    x_p, x_w0, rho, t, _ = _instances(8)
    x_w = obstacle_position(x_w0, rho, t)
    polar = torch.tensor([True, False] * 4)
    mixed = constraint_sensitivity(x_p, x_w, rho, t, polar)
    torch.testing.assert_close(mixed[polar], S_g_polar(x_p, x_w, rho, t)[polar])
    torch.testing.assert_close(mixed[~polar], S_g_cartesian(x_p, x_w, t)[~polar])


@pytest.mark.parametrize("polar", [False, True])
def test_generic_sensitivity_equation_equals_closed_form_for_constant_velocity(polar):
    B, steps, dt = 16, 25, 0.2
    x_w0 = torch.randn(B, 2, dtype=D)
    rho_cart = 0.4 * torch.randn(B, 2, dtype=D)
    if polar:
        params = torch.stack([torch.linalg.vector_norm(rho_cart, dim=-1), torch.atan2(rho_cart[:, 1], rho_cart[:, 0])], -1)
        f_w = constant_velocity_world_polar
    else:
        params, f_w = rho_cart, constant_velocity_world
    x_w, S_w = integrate_sensitivity(f_w, x_w0, params, 0.0, dt, steps)
    times = dt * torch.arange(steps + 1, dtype=D)
    torch.testing.assert_close(x_w, x_w0[:, None] + rho_cart[:, None] * times[None, :, None], rtol=1e-10, atol=1e-10)
    x_p = 3 * torch.randn(B, steps + 1, 2, dtype=D)
    generic = constraint_sensitivity_generic(x_p, x_w, S_w, 0.75)
    tt = times.expand(B, -1)
    closed = S_g_polar(x_p, x_w, rho_cart[:, None], tt) if polar else S_g_cartesian(x_p, x_w, tt)
    torch.testing.assert_close(generic, closed, rtol=1e-8, atol=1e-8)


def test_generic_sensitivity_equation_on_a_nonlinear_world_model():
    """x_w' = -a x_w + rho has S(t) = (1 - e^{-a t}) / a * I: checks A(t) S + B, not only B."""
    a = 0.7

    def f_w(x_w, rho, t):
        return -a * x_w + rho

    B, steps, dt = 4, 50, 0.05
    _, S_w = integrate_sensitivity(f_w, torch.randn(B, 2, dtype=D), torch.randn(B, 2, dtype=D), 0.0, dt, steps)
    t = dt * steps
    expected = (1 - math.exp(-a * t)) / a * torch.eye(2, dtype=D).expand(B, 2, 2)
    torch.testing.assert_close(S_w[:, -1], expected, rtol=1e-7, atol=1e-7)


@pytest.mark.parametrize("name", sorted(RELEVANCE_FUNCTIONS))
def test_relevance_is_monotone_on_negative_axis_and_clamped_above(name):
    z = torch.linspace(-6, 0, 601, dtype=D)
    g = relevance(z, name)
    assert bool((g >= 0).all())
    assert bool((g[1:] >= g[:-1] - 1e-15).all()), "must be non-decreasing on z <= 0"
    above = relevance(torch.tensor([0.1, 1.0, 50.0], dtype=D), name)
    torch.testing.assert_close(above, relevance(torch.zeros(3, dtype=D), name))


def test_relevance_values():
    z = torch.tensor([-1.0, 0.0], dtype=D)
    s = 1 / (1 + math.e)
    torch.testing.assert_close(relevance(z, "logistic"), torch.tensor([s * (1 - s), 0.25], dtype=D))
    torch.testing.assert_close(relevance(z, "gaussian"), torch.tensor([math.exp(-1), 1.0], dtype=D))
    torch.testing.assert_close(relevance(torch.tensor([-0.25, -3.0], dtype=D), "hat"), torch.tensor([0.75, 0.0], dtype=D))
    torch.testing.assert_close(relevance(z, "cauchy"), torch.tensor([0.5, 1.0], dtype=D))
    with pytest.raises(ValueError, match="unknown relevance"):
        relevance(z, "nope")


def test_rcs_scales_rows_by_relevance_of_nominal_constraint():
    S = torch.randn(5, 1, 2, dtype=D)
    g = torch.randn(5, dtype=D)
    torch.testing.assert_close(rcs(S, g, "gaussian"), torch.exp(-torch.clamp(g, max=0) ** 2)[:, None, None] * S)


def test_risk_rate_with_q_masks():
    S_gam = torch.randn(10, 1, 2, dtype=D)
    v = S_gam[:, 0, :]
    torch.testing.assert_close(risk_rate(S_gam, torch.diag(torch.tensor([1.0, 0.0], dtype=D))), v[:, 0] ** 2)
    torch.testing.assert_close(risk_rate(S_gam, torch.diag(torch.tensor([0.0, 2.5], dtype=D))), 2.5 * v[:, 1] ** 2)
    Q = torch.tensor([[2.0, 0.5], [0.5, 1.0]], dtype=D)
    torch.testing.assert_close(risk_rate(S_gam, Q), torch.einsum("bi,ij,bj->b", v, Q, v))
    assert bool((risk_rate(S_gam, torch.zeros(2, 2, dtype=D)) == 0).all())


def test_rhc_risk_equals_explicit_loop_and_is_differentiable():
    B, N, dt = 6, 10, 0.1
    x_p = 2 * torch.randn(B, N, 2, dtype=D, requires_grad=True)
    x_w0 = torch.randn(B, 2, dtype=D)
    rho_bar = 0.3 * torch.randn(B, 2, dtype=D)
    t_k = 3 * torch.rand(B, dtype=D)
    t_h = t_k[:, None] + dt * torch.arange(1, N + 1, dtype=D)
    x_w_nom = obstacle_position(x_w0[:, None], rho_bar[:, None], t_h)
    r_o = torch.full((B,), 0.75, dtype=D)
    Q = torch.diag_embed(torch.rand(B, 2, dtype=D))
    polar = torch.tensor([False, True] * 3)
    risk = rhc_risk(x_p, x_w_nom, rho_bar, t_h, r_o, Q, polar, "logistic")
    expected = torch.zeros(B, dtype=D)
    for b in range(B):  # independent reference: the formulas written out per sample
        for i in range(N):
            d = x_p.detach()[b, i] - x_w_nom[b, i]
            t = t_h[b, i]
            if polar[b]:
                sp, ps = torch.linalg.vector_norm(rho_bar[b]), torch.atan2(rho_bar[b, 1], rho_bar[b, 0])
                sg = torch.stack([2 * t * (d[1] * torch.sin(ps) + d[0] * torch.cos(ps)),
                                  2 * sp * t * (d[1] * torch.cos(ps) - d[0] * torch.sin(ps))])
            else:
                sg = 2 * t * d
            z = min(float(0.75**2 - d @ d), 0.0)
            gam = (1 / (1 + math.exp(-z))) * (1 - 1 / (1 + math.exp(-z)))
            w = gam * sg
            expected[b] = expected[b] + w @ Q[b] @ w
    torch.testing.assert_close(risk, expected, rtol=1e-10, atol=1e-12)
    (grad,) = torch.autograd.grad(risk.sum(), x_p)
    assert torch.isfinite(grad).all() and grad.abs().sum() > 0
    assert torch.autograd.gradcheck(
        lambda xp: rhc_risk(xp, x_w_nom, rho_bar, t_h, r_o, Q, polar), (x_p.detach().clone().requires_grad_(True),)
    )


def test_one_component_uncertainty_field_vanishes_on_axis_of_no_uncertainty():
    """Fig. RCS_norm(b): with only rho_1 uncertain there is no penalty on the x_2 axis."""
    x2 = torch.linspace(-3, 3, 31, dtype=D)
    x_p = torch.stack([torch.zeros_like(x2), x2], -1)
    x_w = torch.zeros_like(x_p)
    rho_bar = torch.tensor([0.0, -0.25], dtype=D).expand_as(x_p)
    S_gam = pursuer_rcs(x_p, x_w, rho_bar, 10.0, 0.75)
    risk = risk_rate(S_gam, torch.diag(torch.tensor([1.0, 0.0], dtype=D)))
    assert bool((risk.abs() < 1e-20).all())
    both = risk_rate(S_gam, torch.eye(2, dtype=D))
    assert bool((both[x2.abs() > 0.75] > 0).all())


def test_risk_integral_trapezoid():
    t = torch.linspace(0, 2, 2001, dtype=D)
    torch.testing.assert_close(risk_integral(t**2, 0.001), torch.tensor(8 / 3, dtype=D), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("name", sorted(RELEVANCE_FUNCTIONS))
def test_relevance_derivatives_match_autograd(name):
    """The closed-form gamma', gamma'' the RHC solvers use == autograd of ``relevance`` (the clamp included)."""
    from learngame.game.sensitivity import relevance_derivatives

    z = torch.linspace(-4.0, 2.0, 301, dtype=torch.float64)
    z = z[(z.abs() > 1e-9) & ((z + 1).abs() > 1e-9)]  # away from the kinks of the hat function
    zz = z.clone().requires_grad_(True)
    g0 = relevance(zz, name)
    (g1,) = torch.autograd.grad(g0.sum(), zz, create_graph=True)
    g2 = torch.autograd.grad(g1.sum(), zz, allow_unused=True)[0] if g1.requires_grad else torch.zeros_like(z)
    c0, c1, c2 = relevance_derivatives(z, name)
    torch.testing.assert_close(c0, g0.detach(), rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(c1, g1.detach(), rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(c2, torch.zeros_like(z) if g2 is None else g2.detach(), rtol=1e-10, atol=1e-12)
