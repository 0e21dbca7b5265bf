"""The game's nominal-constraint and RCS formulas for ONE state, compiled with numba (scalar code).

The batched torch functions of :mod:`learngame.game.dynamics` and :mod:`learngame.game.sensitivity` are the
source of truth. On a CPU a single state costs them microseconds of dispatch per tensor op, tens of ops in
all, while the arithmetic is a few dozen flops; a hot path that decides one state at a time (a deployed
controller, the learned policies' batch-1 path in :mod:`learngame.policies.fast`) calls these scalar twins
instead. Each mirrors its torch function line by line and is checked against it to 1e-12 in
``tests/policies/test_fastpath.py`` (every relevance function, both parametrisations).
"""

from __future__ import annotations

import math

from numba import njit

RELEVANCE_CODES = {"logistic": 0, "gaussian": 1, "hat": 2, "cauchy": 3}
"""Integer code of each name of :data:`learngame.game.sensitivity.RELEVANCE_FUNCTIONS`."""


@njit(cache=True, error_model="numpy")
def obstacle_position(x_w0_1, x_w0_2, rho_1, rho_2, t):
    """``x_w(t) = x_w^0 + rho t`` (:func:`learngame.game.dynamics.obstacle_position`, eq. pegame_dyn)."""
    return x_w0_1 + rho_1 * t, x_w0_2 + rho_2 * t


@njit(cache=True, error_model="numpy")
def constraint_g(x_p_1, x_p_2, x_w_1, x_w_2, r_o):
    """``g = r_o^2 - |x_p - x_w|^2`` (:func:`learngame.game.dynamics.constraint_g`, eq. p_constraint)."""
    d1, d2 = x_p_1 - x_w_1, x_p_2 - x_w_2
    return r_o * r_o - (d1 * d1 + d2 * d2)


@njit(cache=True, error_model="numpy")
def S_g_cartesian(x_p_1, x_p_2, x_w_1, x_w_2, t):
    """``S_g = 2 t (x_p - x_w_nom)`` (:func:`learngame.game.sensitivity.S_g_cartesian`, eq. pe_Sg)."""
    return 2.0 * t * (x_p_1 - x_w_1), 2.0 * t * (x_p_2 - x_w_2)


@njit(cache=True, error_model="numpy")
def S_g_polar(x_p_1, x_p_2, x_w_1, x_w_2, rho_bar_1, rho_bar_2, t):
    """Sensitivity to the obstacle's (speed, heading) (:func:`learngame.game.sensitivity.S_g_polar`, eqs.
    Sg_speed, Sg_heading), at ``|rho_bar|`` and ``(cos psi, sin psi) = rho_bar / |rho_bar|`` (psi = 0 at rest)."""
    d1, d2 = x_p_1 - x_w_1, x_p_2 - x_w_2
    speed = math.sqrt(rho_bar_1 * rho_bar_1 + rho_bar_2 * rho_bar_2)
    if speed > 0.0:
        c, s = rho_bar_1 / speed, rho_bar_2 / speed
    else:
        c, s = 1.0, 0.0
    return 2.0 * t * (d2 * s + d1 * c), 2.0 * speed * t * (d2 * c - d1 * s)


@njit(cache=True, error_model="numpy")
def relevance(z, rid):
    """``gamma(z) = gamma_tilde(min(z, 0))`` (:func:`learngame.game.sensitivity.relevance`); ``rid`` from
    :data:`RELEVANCE_CODES`."""
    zc = min(z, 0.0)
    if rid == 0:
        s = 1.0 / (1.0 + math.exp(-zc))
        return s * (1.0 - s)
    if rid == 1:
        return math.exp(-(zc * zc))
    if rid == 2:
        return max(1.0 - abs(zc), 0.0)
    return 1.0 / (1.0 + zc * zc)


@njit(cache=True, error_model="numpy")
def pursuer_rcs(x_p_1, x_p_2, x_w_1, x_w_2, rho_bar_1, rho_bar_2, t, r_o, polar, rid):
    """``S_gamma = gamma(g_nom) S_g`` at the nominal obstacle ``x_w`` (:func:`learngame.game.sensitivity.pursuer_rcs`)."""
    if polar:
        s1, s2 = S_g_polar(x_p_1, x_p_2, x_w_1, x_w_2, rho_bar_1, rho_bar_2, t)
    else:
        s1, s2 = S_g_cartesian(x_p_1, x_p_2, x_w_1, x_w_2, t)
    gam = relevance(constraint_g(x_p_1, x_p_2, x_w_1, x_w_2, r_o), rid)
    return gam * s1, gam * s2


@njit(cache=True, error_model="numpy")
def risk_rate(S_1, S_2, Q_11, Q_12, Q_21, Q_22):
    """``vec(S_gamma)^T Q vec(S_gamma)`` for q = 1 (:func:`learngame.game.sensitivity.risk_rate`, eq. risk_measure)."""
    return S_1 * (Q_11 * S_1 + Q_12 * S_2) + S_2 * (Q_21 * S_1 + Q_22 * S_2)
