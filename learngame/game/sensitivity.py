"""Sensitivity functions, relevance functions, RCS and the RCS risk (paper Sec. 4 and 5.2).

Uncertain-parameter models. The obstacle velocity ``rho`` is parametrised either in Cartesian form
``(rho_1, rho_2)`` or in polar form ``(speed, heading)``; both give ``k = 2`` parameters. Which of them
the pursuer treats as uncertain is expressed by the weight matrix ``Q [..., 2, 2]`` (zero rows/columns
for a certain parameter), so one batched code path covers every model of the paper.

With a single obstacle the pursuer has ``q = 1`` constraint, so ``S_g`` and ``S_gamma`` are ``[..., 1, 2]``
and ``vec(S_gamma)`` is ``[..., 2]``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from learngame.game.dynamics import constraint_g

# --------------------------------------------------------------------------------------------------
# Constraint sensitivity S_g = dg/drho at the nominal trajectory
# --------------------------------------------------------------------------------------------------


def S_g_cartesian(x_p: Tensor, x_w_nom: Tensor, t: Tensor | float) -> Tensor:
    """``S_g = 2 t [x_p1 - x_w1, x_p2 - x_w2]`` (eq. pe_Sg), evaluated at the nominal obstacle.

    Returns ``[..., 1, 2]`` (q = 1 constraint, k = 2 parameters ``rho_1, rho_2``).
    """
    t = torch.as_tensor(t, dtype=x_p.dtype, device=x_p.device)
    return (2.0 * t.unsqueeze(-1) * (x_p - x_w_nom)).unsqueeze(-2)


def S_g_polar(x_p: Tensor, x_w_nom: Tensor, rho_bar: Tensor, t: Tensor | float) -> Tensor:
    """Sensitivity to obstacle ``(speed, heading)`` (eqs. Sg_speed, Sg_heading), heading in radians.

    ``dg/d|rho| = 2t[(x_p2-x_w2) sin psi + (x_p1-x_w1) cos psi]`` and
    ``dg/dpsi = 2|rho| t[(x_p2-x_w2) cos psi - (x_p1-x_w1) sin psi]``, with ``|rho|, psi`` of ``rho_bar``.
    Returns ``[..., 1, 2]``.
    """
    t = torch.as_tensor(t, dtype=x_p.dtype, device=x_p.device)
    d = x_p - x_w_nom
    speed = torch.linalg.vector_norm(rho_bar, dim=-1)
    # cos psi, sin psi of psi = atan2(rho_bar_2, rho_bar_1) as rho_bar / |rho_bar| (psi = 0 at rho_bar = 0): no
    # transcendental functions, and exportable (ONNX Runtime has no float64 Atan)
    moving = speed > 0
    safe = torch.where(moving, speed, torch.ones_like(speed))
    c = torch.where(moving, rho_bar[..., 0] / safe, torch.ones_like(speed))
    s = torch.where(moving, rho_bar[..., 1] / safe, torch.zeros_like(speed))
    ds = 2.0 * t * (d[..., 1] * s + d[..., 0] * c)
    dpsi = 2.0 * speed * t * (d[..., 1] * c - d[..., 0] * s)
    return torch.stack([ds, dpsi], dim=-1).unsqueeze(-2)


def constraint_sensitivity(
    x_p: Tensor, x_w_nom: Tensor, rho_bar: Tensor, t: Tensor | float, polar: Tensor | bool
) -> Tensor:
    """``S_g`` in the parametrisation selected per instance by ``polar [...]`` (bool).

    Eager calls skip the polar formulas when no instance is polar; traced, compiled and exported programs
    (TorchScript, ``torch.export``, ONNX) always evaluate both, since a data-dependent branch would be frozen
    into them."""
    polar = torch.as_tensor(polar, device=x_p.device)
    cart = S_g_cartesian(x_p, x_w_nom, t)
    if not (torch.jit.is_tracing() or torch.compiler.is_compiling()) and not bool(polar.any()):
        return cart
    pol = S_g_polar(x_p, x_w_nom, rho_bar, t)
    return torch.where(polar[..., None, None], pol, cart)


def polar_to_cartesian(speed: Tensor, heading: Tensor) -> Tensor:
    """``rho = |rho| [cos psi, sin psi]``; heading in radians."""
    return torch.stack([speed * torch.cos(heading), speed * torch.sin(heading)], dim=-1)


def cartesian_to_polar(rho: Tensor) -> Tensor:
    """``[|rho|, psi]`` with ``psi = atan2(rho_2, rho_1)``."""
    return torch.stack([torch.linalg.vector_norm(rho, dim=-1), torch.atan2(rho[..., 1], rho[..., 0])], -1)


WorldModel = Callable[[Tensor, Tensor, Tensor], Tensor]
"""``f_w(x_w [n_w], rho [k], t []) -> x_w' [n_w]`` for one instance (batched with ``torch.func.vmap``)."""


def constant_velocity_world(x_w: Tensor, rho: Tensor, t: Tensor) -> Tensor:
    """The paper's obstacle model ``x_w' = rho`` (eq. pegame_dyn), Cartesian parameters."""
    return rho + 0.0 * x_w


def constant_velocity_world_polar(x_w: Tensor, rho: Tensor, t: Tensor) -> Tensor:
    """``x_w' = |rho| [cos psi, sin psi]`` with ``rho = (speed, heading)``."""
    return polar_to_cartesian(rho[..., 0], rho[..., 1]) + 0.0 * x_w


def integrate_sensitivity(
    f_w: WorldModel, x_w0: Tensor, rho_bar: Tensor, t0: float, dt: float, steps: int
) -> tuple[Tensor, Tensor]:
    """Integrate the nominal world state and its sensitivity equation ``S' = A S + B`` (eq. sensi_eq).

    ``A = df_w/dx_w`` and ``B = df_w/drho`` come from autograd (``torch.func.jacrev``) at the nominal
    state, so any smooth user world model is covered, not only constant velocity. Integration is RK4
    on the joint system ``(x_w, S)`` with ``S(t0) = 0``.

    Args:
        x_w0: ``[B, n_w]`` initial world state. rho_bar: ``[B, k]`` nominal parameters.
    Returns:
        ``x_w [B, steps + 1, n_w]`` and ``S [B, steps + 1, n_w, k]`` at ``t0 + j dt``.
    """
    jac_x = torch.func.vmap(torch.func.jacrev(f_w, argnums=0))
    jac_r = torch.func.vmap(torch.func.jacrev(f_w, argnums=1))
    f_b = torch.func.vmap(f_w)
    B_, n_w = x_w0.shape
    k = rho_bar.shape[-1]

    def rhs(x: Tensor, S: Tensor, t: float) -> tuple[Tensor, Tensor]:
        tt = torch.full((B_,), t, dtype=x.dtype, device=x.device)
        return f_b(x, rho_bar, tt), jac_x(x, rho_bar, tt) @ S + jac_r(x, rho_bar, tt)

    x = x_w0
    S = torch.zeros(B_, n_w, k, dtype=x_w0.dtype, device=x_w0.device)
    xs, Ss = [x], [S]
    for j in range(steps):
        t = t0 + j * dt
        k1x, k1s = rhs(x, S, t)
        k2x, k2s = rhs(x + 0.5 * dt * k1x, S + 0.5 * dt * k1s, t + 0.5 * dt)
        k3x, k3s = rhs(x + 0.5 * dt * k2x, S + 0.5 * dt * k2s, t + 0.5 * dt)
        k4x, k4s = rhs(x + dt * k3x, S + dt * k3s, t + dt)
        x = x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        S = S + dt / 6.0 * (k1s + 2 * k2s + 2 * k3s + k4s)
        xs.append(x)
        Ss.append(S)
    return torch.stack(xs, 1), torch.stack(Ss, 1)


def constraint_sensitivity_generic(x_p: Tensor, x_w: Tensor, S_w: Tensor, r_o: Tensor | float) -> Tensor:
    """``S_g = (dg/dx_w) S_w`` with ``dg/dx_w`` from autograd of :func:`constraint_g` (Sec. 4.2).

    ``x_p, x_w [..., 2]``, ``S_w [..., 2, k]``; returns ``[..., 1, k]``. ``g`` depends on ``rho`` only
    through the world state, since the pursuer's open-loop positions do not depend on ``rho``.
    """
    x_w = x_w.detach().requires_grad_(True) if not x_w.requires_grad else x_w
    with torch.enable_grad():
        g = constraint_g(x_p, x_w, r_o)
        (dg_dxw,) = torch.autograd.grad(g.sum(), x_w, create_graph=torch.is_grad_enabled())
    return (dg_dxw.unsqueeze(-2) @ S_w)


# --------------------------------------------------------------------------------------------------
# Relevance functions gamma(z) (Sec. 4.2): gamma_tilde on z <= 0, clamped to gamma_tilde(0) for z > 0
# --------------------------------------------------------------------------------------------------


def _logistic_derivative(z: Tensor) -> Tensor:
    s = torch.sigmoid(z)
    return s * (1.0 - s)


def _gaussian(z: Tensor) -> Tensor:
    return torch.exp(-(z**2))


def _hat(z: Tensor) -> Tensor:
    return torch.clamp(1.0 - z.abs(), min=0.0)


def _cauchy(z: Tensor) -> Tensor:
    return 1.0 / (1.0 + z**2)


RELEVANCE_FUNCTIONS: dict[str, Callable[[Tensor], Tensor]] = {
    "logistic": _logistic_derivative,
    "gaussian": _gaussian,
    "hat": _hat,
    "cauchy": _cauchy,
}
"""``gamma_tilde`` by name; ``logistic`` is the paper's choice ``s(z)(1 - s(z))``."""


def relevance(z: Tensor, name: str = "logistic") -> Tensor:
    """``gamma(z) = gamma_tilde(min(z, 0))``: monotone on ``z <= 0`` and constant ``gamma_tilde(0)`` above."""
    try:
        fn = RELEVANCE_FUNCTIONS[name]
    except KeyError:
        raise ValueError(f"unknown relevance function {name!r}; choose from {sorted(RELEVANCE_FUNCTIONS)}") from None
    return fn(torch.clamp(z, max=0.0))


def relevance_derivatives(z: Tensor, name: str = "logistic") -> tuple[Tensor, Tensor, Tensor]:
    """``(gamma, gamma', gamma'')`` of :func:`relevance` at ``z`` in closed form (no autograd, so the RHC
    solvers' risk Hessians can be compiled and batched without double backward).

    The derivatives are those of ``gamma_tilde`` on ``z < 0`` and 0 on ``z > 0`` (the clamp); at ``z = 0``
    the left derivative is taken, as autograd of ``clamp(max=0)`` does. Logistic ``s(1-s)``:
    ``gamma' = s(1-s)(1-2s)``, ``gamma'' = s(1-s)(1-6s+6s^2)``; Gaussian ``e^{-z^2}``: ``-2z gamma``,
    ``(4z^2-2) gamma``; hat ``max(0, 1-|z|)``: ``sign`` on ``|z| < 1``, 0; Cauchy ``1/(1+z^2)``:
    ``-2z gamma^2``, ``(6z^2-2) gamma^3``. ``tests/game/test_sensitivity.py`` checks them against autograd.
    """
    if name not in RELEVANCE_FUNCTIONS:
        raise ValueError(f"unknown relevance function {name!r}; choose from {sorted(RELEVANCE_FUNCTIONS)}")
    zc = torch.clamp(z, max=0.0)
    neg = (z <= 0).to(z.dtype)
    if name == "logistic":
        s = torch.sigmoid(zc)
        g0 = s * (1.0 - s)
        g1 = g0 * (1.0 - 2.0 * s)
        g2 = g0 * (1.0 - 6.0 * s + 6.0 * s * s)
    elif name == "gaussian":
        g0 = torch.exp(-(zc * zc))
        g1 = -2.0 * zc * g0
        g2 = (4.0 * zc * zc - 2.0) * g0
    elif name == "hat":
        g0 = torch.clamp(1.0 + zc, min=0.0)
        g1 = (zc > -1.0).to(z.dtype)
        g2 = torch.zeros_like(z)
    else:  # cauchy
        g0 = 1.0 / (1.0 + zc * zc)
        g1 = -2.0 * zc * g0 * g0
        g2 = (6.0 * zc * zc - 2.0) * g0 * g0 * g0
    return g0, g1 * neg, g2 * neg


# --------------------------------------------------------------------------------------------------
# RCS and risk
# --------------------------------------------------------------------------------------------------


def rcs(S_g: Tensor, g_nom: Tensor, name: str = "logistic") -> Tensor:
    """Relevant constraint sensitivity ``S_gamma = R S_g`` with ``R = diag(gamma(g_nom_i))`` (Sec. 4.2).

    ``S_g [..., q, k]``, ``g_nom [..., q]`` (or ``[...]`` for q = 1); returns ``[..., q, k]``.
    """
    if g_nom.dim() == S_g.dim() - 2:
        g_nom = g_nom.unsqueeze(-1)
    return relevance(g_nom, name).unsqueeze(-1) * S_g


def risk_rate(S_gamma: Tensor, Q: Tensor) -> Tensor:
    """Integrand of eq. risk_measure: ``vec(S_gamma)^T Q vec(S_gamma)``; ``Q [..., qk, qk]``.

    ``vec`` stacks columns (the standard operator), which for q = 1 is just the row.
    """
    v = S_gamma.transpose(-1, -2).flatten(-2)
    return (v.unsqueeze(-2) @ Q @ v.unsqueeze(-1)).squeeze(-1).squeeze(-1)


def pursuer_rcs(
    x_p: Tensor,
    x_w_nom: Tensor,
    rho_bar: Tensor,
    t: Tensor | float,
    r_o: Tensor | float,
    polar: Tensor | bool = False,
    relevance_name: str = "logistic",
) -> Tensor:
    """``S_gamma`` of the pursuer at positions ``x_p`` and times ``t`` (nominal model only)."""
    S = constraint_sensitivity(x_p, x_w_nom, rho_bar, t, polar)
    return rcs(S, constraint_g(x_p, x_w_nom, r_o), relevance_name)


def rhc_risk(
    x_p_horizon: Tensor,
    x_w_nom_horizon: Tensor,
    rho_bar: Tensor,
    t_horizon: Tensor,
    r_o: Tensor | float,
    Q: Tensor,
    polar: Tensor | bool = False,
    relevance_name: str = "logistic",
) -> Tensor:
    """RHC risk ``sum_{i=1}^N ||vec S_gamma^{k+i}||_Q^2`` (Sec. 5.1) over horizon samples ``[..., N, 2]``.

    ``rho_bar [..., 2]``, ``Q [..., 2, 2]``, ``polar [...]`` and ``r_o [...]`` are per instance and are
    broadcast along the horizon axis; ``t_horizon [..., N]`` are absolute times since ``t_0``.
    """
    r = torch.as_tensor(r_o, dtype=x_p_horizon.dtype, device=x_p_horizon.device)
    r = r.unsqueeze(-1) if r.dim() > 0 else r
    pol = torch.as_tensor(polar, device=x_p_horizon.device)
    pol = pol.unsqueeze(-1) if pol.dim() > 0 else pol
    S_gam = pursuer_rcs(
        x_p_horizon, x_w_nom_horizon, rho_bar.unsqueeze(-2), t_horizon, r, pol, relevance_name
    )
    return risk_rate(S_gam, Q.unsqueeze(-3)).sum(-1)


def risk_integral(rate: Tensor, dt: Tensor | float) -> Tensor:
    """Trapezoidal ``int ||vec S_gamma||_Q^2 dt`` (eq. risk_measure) from rates sampled ``[..., T]``."""
    dt = torch.as_tensor(dt, dtype=rate.dtype, device=rate.device)
    dt = dt.unsqueeze(-1) if dt.dim() > 0 else dt
    return (0.5 * (rate[..., 1:] + rate[..., :-1]) * dt).sum(-1)
