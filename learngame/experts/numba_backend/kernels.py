"""The inner solver compiled for the CPU with numba: one instance at a time, scalar code, no per-op overhead.

The torch solver (:mod:`learngame.experts.torch_backend.solver`) runs every instance of a batch in lockstep with tensor
ops; on a CPU each op costs microseconds of dispatch on ``[M, 10]``-sized tensors, so a batch-1 decision
spends almost all its time in overhead, and large batches are memory-bound on ``[M, N, N]`` temporaries.
This module is the SAME algorithm -- augmented Lagrangian, trust-region Newton (Steihaug-Toint CG on the
exact Hessian, the Gill-Murray-Wright modified Cholesky certifying that no negative curvature is left) or the
line-search variant (modified Newton step, the batched ladder evaluated lazily), inexact inner solves, multiplier/penalty schedule, duplicate-start pruning, the smoothing continuation and
the multi-start choice by the exact objective -- written as scalar loops over one instance and compiled
by numba (``cache=True``: compiled once per machine, then loaded in ~1 s). It serves CPU tensors in
float64 through :func:`learngame.experts.torch_backend.solver.solve_multistart`; ``tests/experts/test_experts.py`` checks it
against the torch solver (same objective values and derivatives to 1e-12, same solutions).

The formulas mirror :mod:`learngame.experts.problems` line by line (which cites the paper and is checked
against autograd of :mod:`learngame.game`): the payoff norms, the RCS risk ``gamma(g)^2 d^T P d`` with
``P = K^T Q K`` from ``risk_matrices``, the relevance functions of ``learngame.game.sensitivity``, the
pure-pursuit model of ``learngame.game.dynamics``. Kernels receive NamedTuples: the problem data
(:class:`Data`), the solver's settings (:class:`SolverParams`), the outputs (:class:`MultiOut`) and per-row
scratch buffers (:class:`Scratch`), not positional vectors.

Size (~1100 lines, over the project's ~500): it is ONE compiled call tree (data, value and derivatives per
kind, both globalisations, the outer loop, multi-start) kept in one file because numba keys a cached kernel on
its own file only; a caller compiled against a callee in another file would silently load a stale binary after
that callee changed. One file plus the explicit guard (:func:`drop_stale_cache`, watching ``spec.py``) keeps
the cache honest.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from learngame.experts import spec
from learngame.experts.spec import LINE_SEARCH, TR


def drop_stale_cache(module_file: str, sources: tuple[str, ...]) -> None:
    """numba's on-disk cache of a module's functions is keyed on that module's file only, yet they inline
    constants and functions of ``sources`` (``spec.TR``, ``spec.LEAN_CLEARANCE``, these kernels): after an edit (or
    a pull) of one of them the cache would still run the old code. Drop the module's cache entries older than
    the newest of ``sources``."""
    cache = Path(module_file).with_name("__pycache__")
    try:
        newest = max(os.stat(f).st_mtime for f in sources)
        for f in cache.glob(f"{Path(module_file).stem}.*.nb[ic]"):
            if f.stat().st_mtime < newest:
                f.unlink()
    except (OSError, ValueError):  # read-only install or a concurrent cleanup: numba recompiles or uses what is there
        pass


drop_stale_cache(__file__, (spec.__file__,))

PURSUER, EVADER, DECEPTIVE = 0, 1, 2
KIND_CODES = {"pursuer": PURSUER, "evader": EVADER, "deceptive": DECEPTIVE}
RELEVANCE_CODES = {"logistic": 0, "gaussian": 1, "hat": 2, "cauchy": 3}

class Data(NamedTuple):
    """The per-instance arrays of ``M`` inner problems (instance ``q`` is row ``q`` of each field); fields a kind
    does not use hold zeros. Built by :func:`learngame.experts.torch_backend.solver.numba_rows`."""

    x0: np.ndarray
    """``[M, 2]`` the deciding player's position."""
    a: np.ndarray
    """``[M]`` its step ``s dt``."""
    w: np.ndarray
    """``[M, N, 2]`` model obstacle centres at the samples."""
    r2: np.ndarray
    """``[M]`` squared clearance the samples must keep (untightened)."""
    tgt: np.ndarray
    """``[M, 2]`` the opponent's planned endpoint (the paper's payoff)."""
    path: np.ndarray
    """``[M, N, 2]`` the opponent's planned positions (the capture payoff)."""
    cap: np.ndarray
    """``[M, 3]`` ``(eps, (u_c - v_c) dt, s)`` of the capture payoff; ``s = 0``: the paper's payoff."""
    P: np.ndarray
    """``[M, N, 2, 2]`` risk matrices ``K^T Q K``."""
    r_o: np.ndarray
    """``[M]`` obstacle radius in the relevance argument."""
    xp0: np.ndarray
    """``[M, 2]`` E_d: the pursuer's position."""
    b: np.ndarray
    """``[M]`` E_d: the pursuer's step ``u_c dt``."""
    w_end: np.ndarray
    """``[M, 2]`` E_d: the true obstacle at ``k + N``."""
    ao: np.ndarray
    """``[M]`` E_d: weight of ``J``."""
    ad: np.ndarray
    """``[M]`` E_d: weight of ``D``."""


_ALPHAS = np.array(LINE_SEARCH.alphas)
_NCS = np.array(LINE_SEARCH.nc)


class SolverParams(NamedTuple):
    """The inner solver's settings as the kernels read them (``solver.solver_params``: ``SolverOptions`` resolved
    for a dtype, plus the call's feasibility tolerance)."""

    max_iter: int
    stage_iter: int
    """Iteration cap of the later smoothing stages."""
    check_every: int
    gtol: float
    feas: float
    mu0: float
    mu_max: float
    prune_tol: float
    tr_radius0: float
    tr_radius_max: float
    tr_radius_reset: float
    tr_shrink: float
    method: int
    """``solver.METHODS``: 1 trust region, 0 line search."""
    step_cap: float
    margin: float
    """Internal tightening of ``r2``."""
    warm_omega: float
    viol_tol: float
    """A start's solution counts as feasible when its violation is ``<= viol_tol``."""
    smoothing: np.ndarray
    """``spec.SMOOTHING``."""
    pp_smoothing: np.ndarray
    """``spec.PP_SMOOTHING``."""


class MultiOut(NamedTuple):
    """:func:`multistart`'s results, one row per instance."""

    theta: np.ndarray
    lam: np.ndarray
    mu: np.ndarray
    smooth: np.ndarray
    """Smoothed ``F`` at the chosen plan."""
    viol: np.ndarray
    iters: np.ndarray
    """Iterations summed over the starts."""
    conv: np.ndarray
    stall: np.ndarray
    capped: np.ndarray
    """Starts cut by the iteration cap."""
    pruned: np.ndarray
    """Starts dropped as duplicates."""
    feas: np.ndarray


def multi_out(M: int, N: int) -> MultiOut:
    """Zeroed :class:`MultiOut` arrays for ``M`` instances of ``N`` steps."""
    i, b = np.int64, np.bool_
    return MultiOut(np.zeros((M, N)), np.zeros((M, N)), np.zeros(M), np.zeros(M), np.zeros(M), np.zeros(M, i),
                    np.zeros(M, b), np.zeros(M, b), np.zeros(M, i), np.zeros(M, i), np.zeros(M, b))


class Scratch(NamedTuple):
    """Per-row work buffers of the kernels for ``N`` steps (:func:`scratch`)."""

    X: np.ndarray
    xh: np.ndarray
    GX: np.ndarray
    HX: np.ndarray
    Grev: np.ndarray
    Hrev: np.ndarray
    c: np.ndarray
    cp: np.ndarray
    W: tuple
    """The pure-pursuit model's derivative buffers (:func:`_derivs_work`)."""
    cvec: np.ndarray
    step: np.ndarray
    ncv: np.ndarray
    Lm: np.ndarray
    Cw: np.ndarray
    dpiv: np.ndarray
    craw: np.ndarray
    sw: np.ndarray
    cand: np.ndarray
    best: np.ndarray
    lam_new: np.ndarray
    grad: np.ndarray
    hess: np.ndarray


@njit(cache=True, error_model="numpy")
def _relevance(z, rid):
    """``(gamma, gamma', gamma'')`` (``learngame.game.sensitivity.relevance_derivatives``)."""
    zc = min(z, 0.0)
    neg = 1.0 if z <= 0.0 else 0.0
    if rid == 0:
        s = 1.0 / (1.0 + math.exp(-zc))
        g0 = s * (1.0 - s)
        g1 = g0 * (1.0 - 2.0 * s)
        g2 = g0 * (1.0 - 6.0 * s + 6.0 * s * s)
    elif rid == 1:
        g0 = math.exp(-(zc * zc))
        g1 = -2.0 * zc * g0
        g2 = (4.0 * zc * zc - 2.0) * g0
    elif rid == 2:
        g0 = max(1.0 + zc, 0.0)
        g1 = 1.0 if zc > -1.0 else 0.0
        g2 = 0.0
    else:
        g0 = 1.0 / (1.0 + zc * zc)
        g1 = -2.0 * zc * g0 * g0
        g2 = (6.0 * zc * zc - 2.0) * g0 * g0 * g0
    return g0, g1 * neg, g2 * neg


@njit(cache=True, error_model="numpy")
def _positions(x0, a, th, X):
    px, py = x0[0], x0[1]
    for i in range(th.shape[0]):
        px += a * math.cos(th[i])
        py += a * math.sin(th[i])
        X[i, 0] = px
        X[i, 1] = py


@njit(cache=True, error_model="numpy")
def _positions_cs(x0, a, th, X, c, cp):
    """:func:`_positions`, keeping ``(cos, sin)`` of the headings in ``c`` and ``(-sin, cos)`` in ``cp``."""
    px, py = x0[0], x0[1]
    for i in range(th.shape[0]):
        cs, sn = math.cos(th[i]), math.sin(th[i])
        c[i, 0], c[i, 1] = cs, sn
        cp[i, 0], cp[i, 1] = -sn, cs
        px += a * cs
        py += a * sn
        X[i, 0] = px
        X[i, 1] = py


@njit(cache=True, error_model="numpy")
def _pursuit(xp0, x0, X, b, pps, xh):
    """Pure-pursuit model path ``xh [N, 2]`` against the evader samples ``X`` (smoothing ``pps``)."""
    hx, hy = xp0[0], xp0[1]
    ex, ey = x0[0], x0[1]
    for i in range(X.shape[0]):
        dx, dy = ex - hx, ey - hy
        r = max(math.sqrt(dx * dx + dy * dy + pps * pps), 1e-12)
        hx += b * dx / r
        hy += b * dy / r
        xh[i, 0] = hx
        xh[i, 1] = hy
        ex, ey = X[i, 0], X[i, 1]


@njit(cache=True, error_model="numpy")
def _sigmoid(z):
    return 1.0 / (1.0 + math.exp(-z))


@njit(cache=True, error_model="numpy")
def _softplus(z):
    """``log(1 + e^z)``, ``z`` itself above 20 (torch's threshold)."""
    return z if z > 20.0 else math.log1p(math.exp(z))


@njit(cache=True, error_model="numpy")
def _capture(X, path, cap, sm):
    """The capture payoff ``C`` of positions ``X`` against ``path`` (``problems.capture_payoff``, smoothed norms)."""
    N = X.shape[0]
    eps, cdt, s = cap[0], cap[1], cap[2]
    C = 0.0
    for i in range(N):
        jx, jy = X[i, 0] - path[i, 0], X[i, 1] - path[i, 1]
        z = (math.sqrt(jx * jx + jy * jy + sm * sm) - eps) / s
        C += cdt * _sigmoid(z)
        if i == N - 1:
            C += s * _softplus(z)
    return C


@njit(cache=True, error_model="numpy")
def _value(kind, risk, rid, D, q, sm, pps, th, X, xh):
    """Objective ``F`` of instance ``q`` of ``D`` to minimise at ``th`` (positions left in ``X``)."""
    N = th.shape[0]
    x0 = D.x0[q]
    _positions(x0, D.a[q], th, X)
    if kind == DECEPTIVE:
        _pursuit(D.xp0[q], x0, X, D.b[q], pps, xh)
        jx, jy = xh[N - 1, 0] - X[N - 1, 0], xh[N - 1, 1] - X[N - 1, 1]
        dx, dy = xh[N - 1, 0] - D.w_end[q, 0], xh[N - 1, 1] - D.w_end[q, 1]
        J = math.sqrt(jx * jx + jy * jy + sm * sm)
        Dv = -math.sqrt(dx * dx + dy * dy + sm * sm)
        return -(D.ao[q] * J + D.ad[q] * Dv)
    if D.cap[q, 2] > 0.0:
        J = _capture(X, D.path[q], D.cap[q], sm)
    else:
        jx, jy = X[N - 1, 0] - D.tgt[q, 0], X[N - 1, 1] - D.tgt[q, 1]
        J = math.sqrt(jx * jx + jy * jy + sm * sm)
    if kind == EVADER:
        return -J
    if risk:
        w, P = D.w[q], D.P[q]
        ro2 = D.r_o[q] * D.r_o[q]
        for i in range(N):
            d0, d1 = X[i, 0] - w[i, 0], X[i, 1] - w[i, 1]
            qq = d0 * (P[i, 0, 0] * d0 + P[i, 0, 1] * d1) + d1 * (P[i, 1, 0] * d0 + P[i, 1, 1] * d1)
            g0, _, _ = _relevance(ro2 - d0 * d0 - d1 * d1, rid)
            J += g0 * g0 * qq
    return J


@njit(cache=True, error_model="numpy")
def _al_value(kind, risk, rid, D, q, sm, pps, r2, lam, mu, th, X, xh):
    F = _value(kind, risk, rid, D, q, sm, pps, th, X, xh)
    w = D.w[q]
    for i in range(th.shape[0]):
        d0, d1 = X[i, 0] - w[i, 0], X[i, 1] - w[i, 1]
        c = r2 - d0 * d0 - d1 * d1
        y = max(lam[i] + mu * c, 0.0)
        F += (y * y - lam[i] * lam[i]) / (2.0 * mu)
    return F


@njit(cache=True, error_model="numpy")
def _norm_derivs(dx, dy, sm, g, H):
    n = math.sqrt(dx * dx + dy * dy + sm * sm)
    ux, uy = dx / n, dy / n
    g[0], g[1] = ux, uy
    H[0, 0] = (1.0 - ux * ux) / n
    H[0, 1] = -ux * uy / n
    H[1, 0] = H[0, 1]
    H[1, 1] = (1.0 - uy * uy) / n
    return n


@njit(cache=True, error_model="numpy")
def _capture_derivs(X, path, cap, sm, sign, GX, HX, g, H):
    """Adds ``sign`` x the position derivatives of the capture payoff (``problems._capture_terms``) to ``GX, HX``;
    returns ``C``. ``g, H``: scratch for the norm's gradient and Hessian."""
    N = X.shape[0]
    eps, cdt, s = cap[0], cap[1], cap[2]
    C = 0.0
    for i in range(N):
        n = _norm_derivs(X[i, 0] - path[i, 0], X[i, 1] - path[i, 1], sm, g, H)
        z = (n - eps) / s
        sg = _sigmoid(z)
        s1 = sg * (1.0 - sg)
        s2 = s1 * (1.0 - 2.0 * sg)
        f1 = cdt * s1 / s
        f2 = cdt * s2 / (s * s)
        C += cdt * sg
        if i == N - 1:
            f1 += sg
            f2 += s1 / s
            C += s * _softplus(z)
        GX[i, 0] += sign * f1 * g[0]
        GX[i, 1] += sign * f1 * g[1]
        for u in range(2):
            for v in range(2):
                HX[i, u, v] += sign * (f2 * g[u] * g[v] + f1 * H[u, v])
    return C


@njit(cache=True, error_model="numpy")
def _chain(th, a, GX, HX, grad, hess, Grev, Hrev, c, cp):
    """``grad, hess`` of ``sum_i f_i(x^{k+i})`` from position derivatives (``problems.chain_to_headings``);
    ``c, cp`` hold the headings' ``(cos, sin)`` and ``(-sin, cos)`` (:func:`_positions_cs`)."""
    N = th.shape[0]
    gx, gy = 0.0, 0.0
    h00, h01, h10, h11 = 0.0, 0.0, 0.0, 0.0
    for i in range(N - 1, -1, -1):
        gx += GX[i, 0]
        gy += GX[i, 1]
        h00 += HX[i, 0, 0]
        h01 += HX[i, 0, 1]
        h10 += HX[i, 1, 0]
        h11 += HX[i, 1, 1]
        Grev[i, 0], Grev[i, 1] = gx, gy
        Hrev[i, 0, 0], Hrev[i, 0, 1], Hrev[i, 1, 0], Hrev[i, 1, 1] = h00, h01, h10, h11
    for j in range(N):
        grad[j] += a * (cp[j, 0] * Grev[j, 0] + cp[j, 1] * Grev[j, 1])
        for k in range(N):
            m = j if j > k else k
            v0 = Hrev[m, 0, 0] * cp[k, 0] + Hrev[m, 0, 1] * cp[k, 1]
            v1 = Hrev[m, 1, 0] * cp[k, 0] + Hrev[m, 1, 1] * cp[k, 1]
            hess[j, k] += a * a * (cp[j, 0] * v0 + cp[j, 1] * v1)
        hess[j, j] -= a * (c[j, 0] * Grev[j, 0] + c[j, 1] * Grev[j, 1])


@njit(cache=True, error_model="numpy")
def _pursuit_derivs(x0, a, X, th, xp0, b, w_end, ao, ad, sm, pps, grad, hess, W, c, cp):
    """E_d objective against (smoothed) pure pursuit and its heading gradient/Hessian, ADDED to ``grad, hess``
    (``problems._pure_pursuit_derivs``). ``W`` holds scratch arrays; ``c, cp`` as in :func:`_chain`."""
    N = th.shape[0]
    Emat, Tg, nn, rr, Jn, Dm, q, tmp = W[2], W[3], W[4], W[5], W[6], W[7], W[8], W[9]
    for i in range(N + 1):
        for j in range(N):
            if j < i:
                Emat[i, 0, j] = a * cp[j, 0]
                Emat[i, 1, j] = a * cp[j, 1]
            else:
                Emat[i, 0, j] = 0.0
                Emat[i, 1, j] = 0.0
    hx, hy = xp0[0], xp0[1]
    Tg[:, :] = 0.0
    for i in range(1, N + 1):
        ex = x0[0] if i == 1 else X[i - 2, 0]
        ey = x0[1] if i == 1 else X[i - 2, 1]
        dx, dy = ex - hx, ey - hy
        r = max(math.sqrt(dx * dx + dy * dy + pps * pps), 1e-12)
        n0, n1 = dx / r, dy / r
        nn[i - 1, 0], nn[i - 1, 1] = n0, n1
        rr[i - 1] = r
        J00, J01, J11 = (1.0 - n0 * n0) / r, -n0 * n1 / r, (1.0 - n1 * n1) / r
        Jn[i - 1, 0, 0], Jn[i - 1, 0, 1], Jn[i - 1, 1, 0], Jn[i - 1, 1, 1] = J00, J01, J01, J11
        for j in range(N):
            D0 = Emat[i - 1, 0, j] - Tg[0, j]
            D1 = Emat[i - 1, 1, j] - Tg[1, j]
            Dm[i - 1, 0, j], Dm[i - 1, 1, j] = D0, D1
            Tg[0, j] += b * (J00 * D0 + J01 * D1)
            Tg[1, j] += b * (J01 * D0 + J11 * D1)
        hx += b * n0
        hy += b * n1
    g1, g2, H1, H2 = W[10], W[12], W[11], W[13]
    s1 = _norm_derivs(hx - X[N - 1, 0], hy - X[N - 1, 1], sm, g1, H1)
    s2 = _norm_derivs(hx - w_end[0], hy - w_end[1], sm, g2, H2)
    f = -ao * s1 + ad * s2
    # outer curvature: T^T Hxx T + T^T Hxe E + E^T Hxe T - E^T (ao H1) E, Hxx = -ao H1 + ad H2, Hxe = ao H1
    for j in range(N):
        tj0, tj1 = Tg[0, j], Tg[1, j]
        ej0, ej1 = Emat[N, 0, j], Emat[N, 1, j]
        for k in range(N):
            tk0, tk1 = Tg[0, k], Tg[1, k]
            ek0, ek1 = Emat[N, 0, k], Emat[N, 1, k]
            hxx_tk0 = (-ao * H1[0, 0] + ad * H2[0, 0]) * tk0 + (-ao * H1[0, 1] + ad * H2[0, 1]) * tk1
            hxx_tk1 = (-ao * H1[1, 0] + ad * H2[1, 0]) * tk0 + (-ao * H1[1, 1] + ad * H2[1, 1]) * tk1
            h1_ek0 = H1[0, 0] * ek0 + H1[0, 1] * ek1
            h1_ek1 = H1[1, 0] * ek0 + H1[1, 1] * ek1
            h1_tk0 = H1[0, 0] * tk0 + H1[0, 1] * tk1
            h1_tk1 = H1[1, 0] * tk0 + H1[1, 1] * tk1
            hess[j, k] += (tj0 * hxx_tk0 + tj1 * hxx_tk1 + ao * (tj0 * h1_ek0 + tj1 * h1_ek1)
                           + ao * (ej0 * h1_tk0 + ej1 * h1_tk1) - ao * (ej0 * h1_ek0 + ej1 * h1_ek1))
    p0 = -ao * g1[0] + ad * g2[0]
    p1 = -ao * g1[1] + ad * g2[1]
    q[:, :] = 0.0  # q[i] for i = 0..N (index = sample)
    q[N, 0], q[N, 1] = ao * g1[0], ao * g1[1]
    for i in range(N, 0, -1):
        n0, n1 = nn[i - 1, 0], nn[i - 1, 1]
        r = rr[i - 1]
        J00, J01, J11 = Jn[i - 1, 0, 0], Jn[i - 1, 0, 1], Jn[i - 1, 1, 1]
        Jp0, Jp1 = J00 * p0 + J01 * p1, J01 * p0 + J11 * p1
        if i - 1 >= 1:
            q[i - 1, 0] += b * Jp0
            q[i - 1, 1] += b * Jp1
        pn = p0 * n0 + p1 * n1
        r2i = 1.0 / (r * r)
        S00 = -(2 * p0 * n0 + pn - 3 * pn * n0 * n0) * r2i
        S01 = -(p0 * n1 + n0 * p1 - 3 * pn * n0 * n1) * r2i
        S11 = -(2 * p1 * n1 + pn - 3 * pn * n1 * n1) * r2i
        for k in range(N):
            D0k, D1k = Dm[i - 1, 0, k], Dm[i - 1, 1, k]
            tmp[0, k] = S00 * D0k + S01 * D1k
            tmp[1, k] = S01 * D0k + S11 * D1k
        for j in range(N):
            D0j, D1j = Dm[i - 1, 0, j], Dm[i - 1, 1, j]
            for k in range(N):
                hess[j, k] += b * (D0j * tmp[0, k] + D1j * tmp[1, k])
        p0 -= b * Jp0
        p1 -= b * Jp1
    qx, qy = 0.0, 0.0
    for j in range(N - 1, -1, -1):
        qx += q[j + 1, 0]
        qy += q[j + 1, 1]
        grad[j] += a * (cp[j, 0] * qx + cp[j, 1] * qy)
        hess[j, j] -= a * (c[j, 0] * qx + c[j, 1] * qy)
    return f


@njit(cache=True, error_model="numpy")
def _derivs_work(N):
    """The scratch arrays ``W`` of :func:`_derivs` (its pure-pursuit model's derivative buffers) for ``N`` steps."""
    return (np.empty((N, 2)), np.empty((N, 2)), np.empty((N + 1, 2, N)), np.empty((2, N)), np.empty((N, 2)),
            np.empty(N), np.empty((N, 2, 2)), np.empty((N, 2, N)), np.empty((N + 1, 2)), np.empty((2, N)),
            np.empty(2), np.empty((2, 2)), np.empty(2), np.empty((2, 2)))


@njit(cache=True, error_model="numpy")
def scratch(N):
    """:class:`Scratch` buffers for ``N`` steps."""
    return Scratch(np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 2, 2)), np.empty((N, 2)),
                   np.empty((N, 2, 2)), np.empty((N, 2)), np.empty((N, 2)), _derivs_work(N), np.empty(N), np.empty(N),
                   np.empty(N), np.empty((N, N)), np.empty((N, N)), np.empty(N), np.empty(N), np.empty(N), np.empty(N),
                   np.empty(N), np.empty(N), np.empty(N), np.empty((N, N)))


@njit(cache=True, error_model="numpy")
def _derivs(kind, risk, rid, D, q, sm, pps, r2, lam, mu, th, grad, hess, Z):
    """``L_A`` of instance ``q`` of ``D``: value, gradient ``grad`` and Hessian ``hess`` at ``th``; positions and
    constraint values left in ``Z.X`` and ``Z.cvec``."""
    N = th.shape[0]
    X, GX, HX, Grev, Hrev, c, cp, W, cvec = Z.X, Z.GX, Z.HX, Z.Grev, Z.Hrev, Z.c, Z.cp, Z.W, Z.cvec
    x0, a, w = D.x0[q], D.a[q], D.w[q]
    _positions_cs(x0, a, th, X, c, cp)
    alv = 0.0
    for i in range(N):
        d0, d1 = X[i, 0] - w[i, 0], X[i, 1] - w[i, 1]
        ci = r2 - d0 * d0 - d1 * d1
        cvec[i] = ci
        y = max(lam[i] + mu * ci, 0.0)
        alv += (y * y - lam[i] * lam[i]) / (2.0 * mu)
        GX[i, 0] = -2.0 * y * d0
        GX[i, 1] = -2.0 * y * d1
        act = 4.0 * mu if y > 0.0 else 0.0
        HX[i, 0, 0] = -2.0 * y + act * d0 * d0
        HX[i, 0, 1] = act * d0 * d1
        HX[i, 1, 0] = act * d0 * d1
        HX[i, 1, 1] = -2.0 * y + act * d1 * d1
    grad[:] = 0.0
    hess[:, :] = 0.0
    if kind == DECEPTIVE:
        f = _pursuit_derivs(x0, a, X, th, D.xp0[q], D.b[q], D.w_end[q], D.ao[q], D.ad[q], sm, pps, grad, hess, W, c,
                            cp)
    else:
        g, H = W[10], W[11]
        sign = -1.0 if kind == EVADER else 1.0
        if D.cap[q, 2] > 0.0:
            f = sign * _capture_derivs(X, D.path[q], D.cap[q], sm, sign, GX, HX, g, H)
        else:
            n = _norm_derivs(X[N - 1, 0] - D.tgt[q, 0], X[N - 1, 1] - D.tgt[q, 1], sm, g, H)
            f = sign * n
            GX[N - 1, 0] += sign * g[0]
            GX[N - 1, 1] += sign * g[1]
            for u in range(2):
                for v in range(2):
                    HX[N - 1, u, v] += sign * H[u, v]
        if kind == PURSUER and risk:
            P = D.P[q]
            ro2 = D.r_o[q] * D.r_o[q]
            for i in range(N):
                d0, d1 = X[i, 0] - w[i, 0], X[i, 1] - w[i, 1]
                Pd0 = P[i, 0, 0] * d0 + P[i, 0, 1] * d1
                Pd1 = P[i, 1, 0] * d0 + P[i, 1, 1] * d1
                qq = d0 * Pd0 + d1 * Pd1
                gam, gd1, gd2 = _relevance(ro2 - d0 * d0 - d1 * d1, rid)
                a0 = gam * gam
                a1 = 2.0 * gam * gd1
                a2 = 2.0 * (gd1 * gd1 + gam * gd2)
                f += a0 * qq
                GX[i, 0] += -2.0 * a1 * qq * d0 + 2.0 * a0 * Pd0
                GX[i, 1] += -2.0 * a1 * qq * d1 + 2.0 * a0 * Pd1
                HX[i, 0, 0] += 4 * a2 * qq * d0 * d0 - 2 * a1 * qq - 4 * a1 * 2 * d0 * Pd0 + 2 * a0 * P[i, 0, 0]
                HX[i, 0, 1] += 4 * a2 * qq * d0 * d1 - 4 * a1 * (d0 * Pd1 + d1 * Pd0) + 2 * a0 * P[i, 0, 1]
                HX[i, 1, 0] += 4 * a2 * qq * d1 * d0 - 4 * a1 * (d1 * Pd0 + d0 * Pd1) + 2 * a0 * P[i, 1, 0]
                HX[i, 1, 1] += 4 * a2 * qq * d1 * d1 - 2 * a1 * qq - 4 * a1 * 2 * d1 * Pd1 + 2 * a0 * P[i, 1, 1]
    _chain(th, a, GX, HX, grad, hess, Grev, Hrev, c, cp)
    return f + alv


@njit(cache=True, error_model="numpy")
def _modified_newton(grad, hess, step, ncv, Lm, d, craw, s, s_work):
    """GMW modified Cholesky step and negative-curvature direction (``learngame.experts.linalg``)."""
    N = grad.shape[0]
    gamma, xi = 0.0, 0.0
    for i in range(N):
        gamma = max(gamma, abs(hess[i, i]))
        for j in range(i):
            h = 0.5 * (hess[i, j] + hess[j, i])
            xi = max(xi, abs(h))
    scale = max(gamma, xi)
    delta = 1e-8 * max(scale, 1.0)
    nu = max(1.0, math.sqrt(N * N - 1.0))
    beta2 = max(max(gamma, xi / nu), delta)
    # C[i, j] (i > j): the un-scaled column entries; Lm[i, j] = C[i, j] / d[j] (unit lower triangular L)
    C = s_work
    for j in range(N):
        cjj = hess[j, j]
        for t in range(j):
            cjj -= Lm[j, t] * C[j, t]
        theta = 0.0
        for i in range(j + 1, N):
            cij = 0.5 * (hess[i, j] + hess[j, i])
            for t in range(j):
                cij -= Lm[i, t] * C[j, t]
            C[i, j] = cij
            theta = max(theta, abs(cij))
        dj = cjj if cjj > delta else max(max(abs(cjj), theta * theta / beta2), delta)
        d[j] = dj
        craw[j] = cjj
        inv = 1.0 / dj
        for i in range(j + 1, N):
            Lm[i, j] = C[i, j] * inv
    for i in range(N):
        v = -grad[i]
        for k in range(i):
            v -= Lm[i, k] * step[k]
        step[i] = v
    for i in range(N):
        step[i] = step[i] / d[i]
    for i in range(N - 1, -1, -1):
        v = step[i]
        for k in range(i + 1, N):
            v -= Lm[k, i] * step[k]
        step[i] = v
    kmin = 0
    for j in range(1, N):
        if craw[j] < craw[kmin]:
            kmin = j
    ncv[:] = 0.0
    if craw[kmin] < -delta:
        for i in range(N - 1, -1, -1):
            v = 1.0 if i == kmin else 0.0
            for k in range(i + 1, N):
                v -= Lm[k, i] * s[k]
            s[i] = v
        curv, nrm2, gs = 0.0, 0.0, 0.0
        for i in range(N):
            nrm2 += s[i] * s[i]
            gs += grad[i] * s[i]
            for j in range(N):
                curv += s[i] * 0.5 * (hess[i, j] + hess[j, i]) * s[j]
        if curv < -delta * nrm2:
            nrm = max(math.sqrt(nrm2), 1e-300)
            sg = -1.0 if gs > 0 else 1.0
            for i in range(N):
                ncv[i] = sg * s[i] / nrm


@njit(cache=True, error_model="numpy")
def _to_boundary(p, d, delta):
    """``tau >= 0`` with ``|p + tau d| = delta`` (``|p| <= delta``)."""
    pd, dd, pp = 0.0, 0.0, 0.0
    for i in range(p.shape[0]):
        pd += p[i] * d[i]
        dd += d[i] * d[i]
        pp += p[i] * p[i]
    if dd <= 0.0:
        return 0.0
    return (-pd + math.sqrt(max(pd * pd + dd * (delta * delta - pp), 0.0))) / dd


@njit(cache=True, error_model="numpy")
def _steihaug(grad, hess, delta, p, r, d, Bd):
    """Steihaug-Toint truncated CG for ``min g^T p + p^T H p / 2``, ``|p|_2 <= delta`` (Nocedal & Wright,
    Alg. 7.2; ``learngame.experts.linalg.steihaug``): ``p`` in place; returns ``p^T H p``."""
    N = grad.shape[0]
    rr = 0.0
    for i in range(N):
        p[i] = 0.0
        r[i] = grad[i]
        d[i] = -grad[i]
        rr += grad[i] * grad[i]
    gn = math.sqrt(rr)
    eps = gn * min(0.5, math.sqrt(gn))
    if gn <= 0.0:
        return 0.0
    for _ in range(N):
        dBd = 0.0
        for i in range(N):
            v = 0.0
            for j in range(N):
                v += hess[i, j] * d[j]
            Bd[i] = v
            dBd += d[i] * v
        if dBd <= 0.0:
            tau = _to_boundary(p, d, delta)
            for i in range(N):
                p[i] += tau * d[i]
            break
        alpha = rr / dBd
        pn2 = 0.0
        for i in range(N):
            pn2 += (p[i] + alpha * d[i]) ** 2
        if pn2 >= delta * delta:
            tau = _to_boundary(p, d, delta)
            for i in range(N):
                p[i] += tau * d[i]
            break
        rn = 0.0
        for i in range(N):
            p[i] += alpha * d[i]
            r[i] += alpha * Bd[i]
            rn += r[i] * r[i]
        if math.sqrt(rn) < eps:
            break
        beta = rn / rr
        rr = rn
        for i in range(N):
            d[i] = -r[i] + beta * d[i]
    pHp = 0.0
    for i in range(N):
        v = 0.0
        for j in range(N):
            v += hess[i, j] * p[j]
        pHp += p[i] * v
    return pHp


@njit(cache=True, error_model="numpy")
def _wrapdist(t1, t2):
    m = 0.0
    for i in range(t1.shape[0]):
        x = (t1[i] - t2[i] + math.pi) % (2 * math.pi) - math.pi
        m = max(m, abs(x))
    return m


@njit(cache=True, error_model="numpy")
def _solve_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, group, max_iter, sp, out_iters, out_conv,
                out_stall, out_active, out_pruned):
    """Solve rows ``theta [R, N]`` in place (at most ``max_iter`` iterations; settings ``sp``: :class:`SolverParams`),
    from multipliers ``lam``, penalties ``mu`` and inner tolerances ``omega`` (updated in place); blocks of
    ``group`` starts of one instance (pruning); rows already marked ``out_pruned`` are absent starts and are
    skipped."""
    check_every = sp.check_every
    R, N = theta.shape
    prev_viol = np.full(R, np.inf)
    stall = np.zeros(R, np.int64)
    radius = np.full(R, sp.tr_radius0)
    Z = scratch(N)
    for r in range(R):
        out_iters[r] = 0
        out_conv[r] = False
        out_stall[r] = False
        out_active[r] = not out_pruned[r]
    for it in range(-1, max_iter):
        if it >= 0 and sp.method == 1:
            if (it + 1) % check_every != 0 and it + 1 < max_iter:
                continue
            # rows are independent between checks: each runs the iterations since the last check at once
            n_it = (it + 1) - ((it + 1 - 1) // check_every) * check_every if (it + 1) % check_every else check_every
            _tr_iterate_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, prev_viol, stall, radius,
                             sp, n_it, out_iters, out_conv, out_stall, out_active, Z)
        elif it >= 0:
            _iterate_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, prev_viol, stall, sp, out_iters,
                          out_conv, out_stall, out_active, Z)
            if (it + 1) % check_every != 0 and it + 1 < max_iter:
                continue
        if group > 1:
            for g0 in range(0, R, group):
                drop = np.zeros(group, np.bool_)
                for k in range(1, group):
                    if not out_active[g0 + k]:
                        continue
                    for k2 in range(k):
                        if not out_pruned[g0 + k2] and _wrapdist(theta[g0 + k], theta[g0 + k2]) < sp.prune_tol:
                            drop[k] = True
                            break
                for k in range(group):
                    if drop[k]:
                        out_active[g0 + k] = False
                        out_pruned[g0 + k] = True
        any_active = False
        for r in range(R):
            if out_active[r]:
                any_active = True
                break
        if not any_active:
            break


@njit(cache=True, error_model="numpy")
def _al_outer_row(r, cvec, lm, lam_new, mu, omega, prev_viol, stall, gtol, feas, mu_max, sc, tight, no_progress,
                  inner_done):
    """Row ``r``'s augmented-Lagrangian outer rule, shared by both globalisations (``solver._al_outer``):
    KKT / stall stopping tests; where the inner problem is done but not the whole problem, the multiplier
    update, the penalty growth when the violation did not fall by 4x, the tighter inner tolerance.
    Returns ``(converged, stalled, done, updated)``."""
    viol = 0.0
    comp = 0.0
    for i in range(cvec.shape[0]):
        viol = max(viol, cvec[i])
        lam_new[i] = max(lm[i] + mu[r] * cvec[i], 0.0)
        comp = max(comp, lam_new[i] * abs(cvec[i]))
    kkt_rest = (viol <= feas) and (comp <= 10 * gtol * sc)
    done_kkt = tight and kkt_rest
    done_stall = no_progress and kkt_rest and not tight
    done = done_kkt or done_stall
    updated = inner_done and not done
    if updated:
        for i in range(cvec.shape[0]):
            lm[i] = lam_new[i]
        if viol > 0.25 * prev_viol[r]:
            mu[r] = min(mu[r] * 10.0, mu_max)
        prev_viol[r] = viol
        omega[r] = max(omega[r] * 0.1, gtol)
        stall[r] = 0
    return done_kkt, done_stall, done, updated


@njit(cache=True, error_model="numpy")
def _iterate_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, prev_viol, stall, sp, out_iters,
                  out_conv, out_stall, out_active, Z):
    """One line-search iteration of every active row (see ``learngame.experts.torch_backend.solver._iteration``)."""
    R, N = theta.shape
    gtol, feas, mu_max, step_cap = sp.gtol, sp.feas, sp.mu_max, sp.step_cap
    X, xh, grad, hess, step, ncv, Lm, Cw = Z.X, Z.xh, Z.grad, Z.hess, Z.step, Z.ncv, Z.Lm, Z.Cw
    dpiv, craw, sw, cand, best, lam_new, cvec = Z.dpiv, Z.craw, Z.sw, Z.cand, Z.best, Z.lam_new, Z.cvec
    n_alpha = _ALPHAS.shape[0]
    n_cand = n_alpha + _NCS.shape[0]
    for r in range(R):
        if not out_active[r]:
            continue
        q = inst[r]
        th = theta[r]
        lm = lam[r]
        L0 = _derivs(kind, risk, rid, D, q, sm[r], pps[r], r2t[q], lm, mu[r], th, grad, hess, Z)
        sc = 1.0 + abs(L0)
        gmax = 0.0
        for j in range(N):
            gmax = max(gmax, abs(grad[j]))
        _modified_newton(grad, hess, step, ncv, Lm, dpiv, craw, sw, Cw)
        big = 0.0
        for j in range(N):
            big = max(big, abs(step[j]))
        fac = min(step_cap / max(big, 1e-30), 1.0)
        has_nc = False
        for j in range(N):
            step[j] *= fac
            if ncv[j] != 0.0:
                has_nc = True
        # backtracking: the longest ladder step satisfying Armijo; with negative curvature present, the best
        # of every acceptable candidate (ladder and curvature moves)
        L_new = np.inf
        has_ok = False
        for k in range(n_cand):
            if k >= n_alpha and not has_nc:
                break
            if has_ok and not has_nc:
                break
            slope = 0.0
            for j in range(N):
                if k < n_alpha:
                    dj = _ALPHAS[k] * step[j]
                else:
                    dj = 0.1 * step[j] + _NCS[k - n_alpha] * step_cap * ncv[j]
                cand[j] = th[j] + dj
                slope += grad[j] * dj
            Lc = _al_value(kind, risk, rid, D, q, sm[r], pps[r], r2t[q], lm, mu[r], cand, X, xh)
            ok = (Lc <= L0 + 1e-4 * slope) and (Lc < L0) and math.isfinite(Lc)
            if ok and Lc < L_new:
                L_new = Lc
                has_ok = True
                for j in range(N):
                    best[j] = cand[j]
        convex = not has_nc
        inner_done = (gmax <= omega[r] * sc) and convex
        tight = (gmax <= gtol * sc) and convex
        tiny = has_ok and (L0 - L_new <= 1e-7 * sc)
        stall[r] = stall[r] + 1 if tiny else 0
        no_progress = (not has_ok) or stall[r] >= 3
        inner_done = inner_done or no_progress
        if not inner_done:
            for j in range(N):
                th[j] = best[j]
        done_kkt, done_stall, done, _ = _al_outer_row(r, cvec, lm, lam_new, mu, omega, prev_viol, stall, gtol,
                                                      feas, mu_max, sc, tight, no_progress, inner_done)
        out_iters[r] += 1
        out_conv[r] = done_kkt
        out_stall[r] = done_stall
        out_active[r] = not done


TR_ETA, TR_LOW, TR_HIGH, TR_MIN, TR_FMIN = TR  # spec.TR, as plain floats for numba


@njit(cache=True, error_model="numpy")
def _tr_iterate_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, prev_viol, stall, radius, sp, n_it,
                     out_iters, out_conv, out_stall, out_active, Z):
    """``n_it`` trust-region iterations of every active row (``learngame.experts.torch_backend.solver._tr_iteration``); a
    rejected step leaves the point and multipliers unchanged, so its derivatives are reused."""
    R, N = theta.shape
    gtol, feas, mu_max, delta_max, delta_reset, shrink = (sp.gtol, sp.feas, sp.mu_max, sp.tr_radius_max,
                                                          sp.tr_radius_reset, sp.tr_shrink)
    X, xh, grad, hess, cvec, step, ncv, Lm, Cw = Z.X, Z.xh, Z.grad, Z.hess, Z.cvec, Z.step, Z.ncv, Z.Lm, Z.Cw
    dpiv, craw, sw, cand, best, lam_new = Z.dpiv, Z.craw, Z.sw, Z.cand, Z.best, Z.lam_new
    for r in range(R):
        q = inst[r]
        th = theta[r]
        lm = lam[r]
        fresh = False
        L0, sc, gmax, near, has_nc = 0.0, 1.0, 0.0, False, False
        for _ in range(n_it):
            if not out_active[r]:
                break
            if not fresh:
                L0 = _derivs(kind, risk, rid, D, q, sm[r], pps[r], r2t[q], lm, mu[r], th, grad, hess, Z)
                for i in range(N):
                    for j in range(i):
                        h = 0.5 * (hess[i, j] + hess[j, i])
                        hess[i, j] = h
                        hess[j, i] = h
                sc = 1.0 + abs(L0)
                gmax = 0.0
                for j in range(N):
                    gmax = max(gmax, abs(grad[j]))
                near = gmax <= omega[r] * sc
                has_nc = False
                if near:  # certify: no negative curvature left (else leave the saddle along it)
                    _modified_newton(grad, hess, step, ncv, Lm, dpiv, craw, sw, Cw)
                    for j in range(N):
                        if ncv[j] != 0.0:
                            has_nc = True
                fresh = True
            delta = radius[r]
            convex = not has_nc
            inner_first = near and convex
            ok = False
            Lc = L0
            if not inner_first:
                pHp = _steihaug(grad, hess, delta, best, step, cand, sw)
                gp = 0.0
                for j in range(N):
                    gp += grad[j] * best[j]
                if has_nc:  # at a saddle: the negative-curvature move when the model prefers it
                    gq, qHq = 0.0, 0.0
                    for j in range(N):
                        gq += grad[j] * delta * ncv[j]
                    for i in range(N):
                        v = 0.0
                        for j in range(N):
                            v += hess[i, j] * ncv[j]
                        qHq += ncv[i] * v
                    qHq *= delta * delta
                    if gq + 0.5 * qHq < gp + 0.5 * pHp:
                        gp, pHp = gq, qHq
                        for j in range(N):
                            best[j] = delta * ncv[j]
                pn = 0.0
                for j in range(N):
                    cand[j] = th[j] + best[j]
                    pn += best[j] * best[j]
                pn = math.sqrt(pn)
                pred = -(gp + 0.5 * pHp)
                Lc = _al_value(kind, risk, rid, D, q, sm[r], pps[r], r2t[q], lm, mu[r], cand, X, xh)
                rho = (L0 - Lc) / max(pred, 1e-300)
                ok = math.isfinite(Lc) and Lc < L0 and rho >= TR_ETA
                if not (math.isfinite(Lc) and rho >= TR_LOW):
                    # the minimiser of the quadratic through L0, the slope gp and Lc, in [1/16, shrink]
                    curv = Lc - L0 - gp
                    fac = -gp / (2.0 * curv) if (math.isfinite(Lc) and curv > 0.0) else TR_FMIN
                    delta = min(max(fac, TR_FMIN), shrink) * pn
                elif rho > TR_HIGH and pn >= 0.99 * delta:
                    delta = min(2.0 * delta, delta_max)
            tight = (gmax <= gtol * sc) and convex
            tiny = ok and (L0 - Lc <= 1e-7 * sc)
            stall[r] = stall[r] + 1 if tiny else 0
            no_progress = (not inner_first) and ((not ok and delta < TR_MIN) or stall[r] >= 3)
            inner_done = inner_first or no_progress
            if ok and not inner_done:
                for j in range(N):
                    th[j] = cand[j]
                fresh = False
            done_kkt, done_stall, done, updated = _al_outer_row(r, cvec, lm, lam_new, mu, omega, prev_viol, stall,
                                                                gtol, feas, mu_max, sc, tight, no_progress,
                                                                inner_done)
            if updated:
                delta = max(delta, delta_reset)
                fresh = False
            radius[r] = delta
            out_iters[r] += 1
            out_conv[r] = done_kkt
            out_stall[r] = done_stall
            out_active[r] = not done


@njit(cache=True, error_model="numpy")
def _evaluate_rows(kind, risk, rid, inst, D, sm, pps, theta, out_exact, out_smooth, out_viol, out_kink, out_chase):
    """Per row: the EXACT game objective (own sense), the smoothed ``F``, the violation against ``D.r2``, the
    payoff-norm kink distance and (E_d) the model pursuer's closest approach to the sample he chases."""
    R, N = theta.shape
    X = np.empty((N, 2))
    xh = np.empty((N, 2))
    x0, w, r2, tgt, xp0, b, w_end = D.x0, D.w, D.r2, D.tgt, D.xp0, D.b, D.w_end
    for r in range(R):
        q = inst[r]
        th = theta[r]
        out_smooth[r] = _value(kind, risk, rid, D, q, sm[r], pps[r], th, X, xh)
        F = _value(kind, risk, rid, D, q, 0.0, 0.0, th, X, xh)
        out_exact[r] = F if kind == PURSUER else -F
        v = 0.0
        for i in range(N):
            d0, d1 = X[i, 0] - w[q, i, 0], X[i, 1] - w[q, i, 1]
            v = max(v, r2[q] - d0 * d0 - d1 * d1)
        out_viol[r] = v
        if kind == DECEPTIVE:
            _pursuit(xp0[q], x0[q], X, b[q], 0.0, xh)
            jx, jy = xh[N - 1, 0] - X[N - 1, 0], xh[N - 1, 1] - X[N - 1, 1]
            dx, dy = xh[N - 1, 0] - w_end[q, 0], xh[N - 1, 1] - w_end[q, 1]
            out_kink[r] = min(math.sqrt(jx * jx + jy * jy), math.sqrt(dx * dx + dy * dy))
            ch = np.inf
            hx, hy = xp0[q, 0], xp0[q, 1]
            ex, ey = x0[q, 0], x0[q, 1]
            for i in range(N):
                ch = min(ch, math.sqrt((ex - hx) ** 2 + (ey - hy) ** 2))
                hx, hy = xh[i, 0], xh[i, 1]
                ex, ey = X[i, 0], X[i, 1]
            out_chase[r] = ch
        elif D.cap[q, 2] > 0.0:  # the capture payoff: the norms at every sample
            k = np.inf
            for i in range(N):
                k = min(k, math.sqrt((X[i, 0] - D.path[q, i, 0]) ** 2 + (X[i, 1] - D.path[q, i, 1]) ** 2))
            out_kink[r] = k
            out_chase[r] = np.inf
        else:
            jx, jy = X[N - 1, 0] - tgt[q, 0], X[N - 1, 1] - tgt[q, 1]
            out_kink[r] = math.sqrt(jx * jx + jy * jy)
            out_chase[r] = np.inf


@njit(cache=True, error_model="numpy")
def derivs_rows(kind, risk, rid, D, sm, pps, r2, lam, mu, theta, out_L, out_grad, out_hess, out_step, out_ncv):
    """``L_A``, its heading gradient and Hessian, and the modified Newton step / negative-curvature direction
    of every row (for tests against the torch solver)."""
    R, N = theta.shape
    Z = scratch(N)
    for r in range(R):
        out_L[r] = _derivs(kind, risk, rid, D, r, sm[r], pps[r], r2[r], lam[r], mu[r], theta[r], out_grad[r],
                           out_hess[r], Z)
        _modified_newton(out_grad[r], out_hess[r], out_step[r], out_ncv[r], Z.Lm, Z.dpiv, Z.craw, Z.sw, Z.Cw)


@njit(cache=True, error_model="numpy")
def multistart(kind, risk, rid, idx, D, starts, mask, lam0, mu0, sp, out):
    """``learngame.experts.torch_backend.solver.solve_multistart`` for the instances ``idx`` (rows of ``D``): ``starts [M, K, N]``
    with ``mask [M, K]`` (absent starts), warm ``lam0 [M, N]`` / ``mu0 [M]`` for the first start (``mu0 <= 0``:
    cold; the other starts are always cold); the smoothing continuation (``sp.smoothing``, ``sp.pp_smoothing``),
    then per instance the best feasible start by the EXACT objective. Results go to ``out`` (:class:`MultiOut`,
    one row per instance)."""
    SMOOTH_STAGES, PP_STAGES, margin, warm_omega, viol_tol = sp.smoothing, sp.pp_smoothing, sp.margin, \
        sp.warm_omega, sp.viol_tol
    M, K, N = starts.shape
    R = M * K
    inst = np.empty(R, np.int64)
    theta = np.empty((R, N))
    lam = np.empty((R, N))
    mu = np.empty(R)
    omega = np.empty(R)
    sm = np.full(R, SMOOTH_STAGES[0])
    dec = kind == DECEPTIVE
    pps = np.full(R, PP_STAGES[0] if dec else 0.0)
    pruned = np.zeros(R, np.bool_)
    gtol = sp.gtol
    for m in range(M):
        for k in range(K):
            warm = mu0[m] > 0 and k == 0  # the warm plan; the other starts are new and start cold
            r = m * K + k
            inst[r] = idx[m]
            pruned[r] = not mask[m, k]
            mu[r] = mu0[m] if warm else sp.mu0
            omega[r] = max(warm_omega if warm else 1e-2, gtol)
            for j in range(N):
                theta[r, j] = starts[m, k, j]
                lam[r, j] = lam0[m, j] if warm else 0.0
    r2t = D.r2 + margin
    iters = np.zeros(R, np.int64)
    conv = np.zeros(R, np.bool_)
    stall = np.zeros(R, np.bool_)
    active = np.zeros(R, np.bool_)
    _solve_rows(kind, risk, rid, inst, D, sm, pps, r2t, theta, lam, mu, omega, K, sp.max_iter, sp, iters, conv, stall,
                active, pruned)
    exact, smv, viol, kink, chase = np.empty(R), np.empty(R), np.empty(R), np.empty(R), np.empty(R)
    for stage in range(1, SMOOTH_STAGES.shape[0]):
        _evaluate_rows(kind, risk, rid, inst, D, sm, pps, theta, exact, smv, viol, kink, chase)
        near = np.zeros(R, np.bool_)
        n_near = 0
        for r in range(R):
            nr = kink[r] < 100 * SMOOTH_STAGES[stage]
            if dec:
                nr = nr or chase[r] < 30 * PP_STAGES[stage - 1]
            near[r] = nr and not pruned[r]
            if near[r]:
                n_near += 1
        if n_near == 0:
            break
        sel = np.nonzero(near)[0]
        n = sel.shape[0]
        th_s, lam_s = np.empty((n, N)), np.empty((n, N))
        mu_s, om_s, sm_s, pp_s = np.empty(n), np.full(n, max(warm_omega, gtol)), np.full(n, SMOOTH_STAGES[stage]), \
            np.full(n, PP_STAGES[stage] if dec else 0.0)
        inst_s = np.empty(n, np.int64)
        for i in range(n):
            r = sel[i]
            inst_s[i] = inst[r]
            mu_s[i] = mu[r]
            for j in range(N):
                th_s[i, j] = theta[r, j]
                lam_s[i, j] = lam[r, j]
        it_s, cv_s, st_s, ac_s, pr_s = np.zeros(n, np.int64), np.zeros(n, np.bool_), np.zeros(n, np.bool_), \
            np.zeros(n, np.bool_), np.zeros(n, np.bool_)
        _solve_rows(kind, risk, rid, inst_s, D, sm_s, pp_s, r2t, th_s, lam_s, mu_s, om_s, np.int64(1), sp.stage_iter, sp, it_s, cv_s,
                    st_s, ac_s, pr_s)
        for i in range(n):
            r = sel[i]
            sm[r], pps[r], mu[r] = sm_s[i], pp_s[i], mu_s[i]
            iters[r] += it_s[i]
            conv[r], stall[r], active[r] = cv_s[i], st_s[i], ac_s[i]
            for j in range(N):
                theta[r, j] = th_s[i, j]
                lam[r, j] = lam_s[i, j]
    _evaluate_rows(kind, risk, rid, inst, D, sm, pps, theta, exact, smv, viol, kink, chase)
    for m in range(M):
        best, best_v = -1, -1
        sc, sv = np.inf, np.inf
        it_sum, cap, npr = 0, 0, 0
        for k in range(K):
            r = m * K + k
            it_sum += iters[r]
            if active[r]:
                cap += 1
            if pruned[r]:
                npr += 1
                continue
            F = exact[r] if kind == PURSUER else -exact[r]
            if viol[r] <= viol_tol and F < sc:
                sc, best = F, k
            if viol[r] < sv:
                sv, best_v = viol[r], k
        feas = best >= 0
        pick = best if feas else best_v
        r = m * K + pick
        for j in range(N):
            out.theta[m, j] = theta[r, j]
            out.lam[m, j] = lam[r, j]
        out.mu[m], out.smooth[m], out.viol[m] = mu[r], smv[r], max(viol[r], 0.0)
        out.iters[m], out.conv[m], out.stall[m] = it_sum, conv[r], stall[r]
        out.capped[m], out.pruned[m], out.feas[m] = cap, npr, feas
