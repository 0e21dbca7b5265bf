"""Batched constrained optimiser for the tiny heading problems: augmented Lagrangian + damped Newton.

For ``M`` independent problems ``min F(theta)`` s.t. ``c_i(theta) <= 0`` (:class:`HorizonProblem`) we
minimise the Powell-Hestenes-Rockafellar augmented Lagrangian

    L_A(theta; lam, mu) = F(theta) + 1/(2 mu) sum_i [max(0, lam_i + mu c_i)^2 - lam_i^2]

with Newton steps on the exact ``N x N`` Hessian (Cholesky where it is positive definite; elsewhere an
eigendecomposition of just those rows, ``|lambda|``-modified, plus a negative-curvature direction to
leave saddles), an Armijo line search (full step first; a ladder of shorter steps and the
negative-curvature candidates in one batched evaluation only for the rows that need them), inexact
inner solves (tolerance 1e-2 -> ``gtol``) and the first-order multiplier update
``lam <- max(0, lam + mu c)`` (penalty ``mu`` x10 when the violation does not drop 4x). Stop: KKT
(stationarity of ``L_A`` = of the Lagrangian at the updated multipliers, feasibility, complementarity)
or no more progress (failed line search / three steps gaining < 1e-7 relative: the kink of the payoff
norm) or ``max_iter``. Every instance has its own ``lam, mu`` and stopping state and only the active
ones are computed (gathered subset), so finished instances cost nothing. :func:`solve_smoothed` adds
a continuation in the smoothing of the payoff norm, :func:`solve_multistart` the multi-start.

The constraint is tightened internally (``SolverOptions.margin``, 1e-7 on ``r^2`` in float64) so that a
solution satisfies the original constraint exactly even when the iteration cap stops the multiplier
updates a little early; the reported violation is against the original constraint.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import torch
from torch import Tensor

from learngame.experts.problems import HorizonProblem

_ALPHAS = (1.0, 0.5, 0.25, 0.1, 0.03, 0.01, 1e-3)
_NC = (0.5, 0.15, 0.05)


@dataclass
class SolverOptions:
    """Stopping rules and penalty schedule of :func:`solve`; ``None`` tolerances follow the dtype."""

    max_iter: int = 40
    """Newton iterations (plus multiplier updates) per instance."""
    gtol: float | None = None
    """Inner stop: ``max |grad L_A| <= gtol`` (default ``10 sqrt(eps)``)."""
    feas_tol: float | None = None
    """Outer stop: internal ``max c_i <= feas_tol`` (default 1e-10 in float64, 1e-6 in float32)."""
    mu0: float = 10.0
    mu_max: float = 1e9
    step_cap: float = 1.0
    """Largest heading change per Newton step (radians, infinity norm)."""

    margin: float | None = None
    """Internal tightening of ``r2`` (default 1e-7 in float64, 1e-5 in float32): a run stopped by ``max_iter``
    with a small internal violation is still feasible for the original constraint."""

    def resolved_margin(self, dtype: torch.dtype) -> float:
        if self.margin is not None:
            return self.margin
        return 1e-7 if dtype == torch.float64 else 1e-5

    def resolved(self, dtype: torch.dtype) -> tuple[float, float]:
        eps = torch.finfo(dtype).eps
        gtol = self.gtol if self.gtol is not None else 10.0 * eps**0.5
        feas = self.feas_tol if self.feas_tol is not None else (1e-10 if dtype == torch.float64 else 1e-6)
        return gtol, feas


@dataclass
class SolveResult:
    theta: Tensor
    """``[M, N]`` solution headings."""
    lam: Tensor
    """``[M, N]`` multipliers of the sample constraints."""
    objective: Tensor
    """``[M]`` smoothed objective ``F`` (minimised sense)."""
    violation: Tensor
    """``[M]`` ``max(0, max_i c_i)`` against the ORIGINAL (untightened) constraint."""
    iters: Tensor
    """``[M]`` iterations spent."""
    converged: Tensor
    """``[M]`` bool: KKT tolerances met within ``max_iter``."""


def _al_terms(prob: HorizonProblem, X: Tensor, lam: Tensor, mu: Tensor, r2: Tensor):
    """AL penalty value and its per-sample position derivatives."""
    d = X - prob.w
    c = r2.unsqueeze(-1) - (d * d).sum(-1)
    y = torch.clamp(lam + mu.unsqueeze(-1) * c, min=0.0)
    val = ((y * y - lam * lam) / (2 * mu.unsqueeze(-1))).sum(-1)
    GX = (-2 * y).unsqueeze(-1) * d
    eye = torch.eye(2, dtype=X.dtype, device=X.device)
    act = (y > 0).to(X.dtype) * mu.unsqueeze(-1)
    HX = (-2 * y)[..., None, None] * eye + (4 * act)[..., None, None] * (d.unsqueeze(-1) * d.unsqueeze(-2))
    return val, GX, HX, c


def _al_value(prob: HorizonProblem, theta: Tensor, lam: Tensor, mu: Tensor, r2: Tensor) -> Tensor:
    """``L_A`` at candidate headings ``theta [M, K, N]`` (line search)."""
    F = prob.value(theta)
    X = prob.positions(theta)
    c = prob.constraints(X, r2)
    y = torch.clamp(lam.unsqueeze(1) + mu[:, None, None] * c, min=0.0)
    return F + ((y * y - lam.unsqueeze(1) ** 2) / (2 * mu[:, None, None])).sum(-1)


def _newton_direction(grad: Tensor, hess: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Modified Newton step and a unit negative-curvature direction.

    Cholesky of ``H + 1e-8 max|H| I`` where that succeeds (positive definite: the plain Newton step).
    Elsewhere an eigendecomposition of only those rows gives ``-V |Lambda|^{-1} V^T grad`` with ``|lambda|``
    floored at ``1e-8 max|H|`` (curvature kept in every direction, so narrow valleys are followed with
    full steps), and the eigenvector of the most negative eigenvalue, oriented downhill, which lets the
    iteration leave saddle points (e.g. straight paths through the target, where the gradient vanishes).
    Returns ``(step, v, indefinite)``; ``v = 0`` where ``H`` is positive definite.
    """
    N = grad.shape[-1]
    eye = torch.eye(N, dtype=grad.dtype, device=grad.device)
    hess = 0.5 * (hess + hess.transpose(-1, -2))
    scale = hess.abs().amax((-1, -2)).clamp_min(1e-12)
    L, info = torch.linalg.cholesky_ex(hess + (1e-8 * scale)[:, None, None] * eye)
    bad = info != 0
    step = -torch.cholesky_solve(grad.unsqueeze(-1), L).squeeze(-1)
    v = torch.zeros_like(grad)
    if bool(bad.any()):
        idx = bad.nonzero().squeeze(-1)
        e, V = torch.linalg.eigh(hess[idx])
        gb = grad[idx]
        floor = (1e-8 * scale[idx]).unsqueeze(-1)
        coef = (V.transpose(-1, -2) @ gb.unsqueeze(-1)).squeeze(-1) / torch.maximum(e.abs(), floor)
        step[idx] = -(V @ coef.unsqueeze(-1)).squeeze(-1)
        w = V[..., :, 0]
        sgn = torch.where((gb * w).sum(-1) > 0, -1.0, 1.0).to(grad.dtype)
        neg = e[:, 0] < -1e-8 * scale[idx]
        v[idx] = torch.where(neg.unsqueeze(-1), sgn.unsqueeze(-1) * w, torch.zeros_like(w))
    return step, v, bad


def solve(prob: HorizonProblem, theta0: Tensor, opts: SolverOptions | None = None, lam0: Tensor | None = None) -> SolveResult:
    """Solve the ``M`` problems of ``prob`` from ``theta0 [M, N]`` (see the module docstring)."""
    opts = opts or SolverOptions()
    gtol, feas = opts.resolved(theta0.dtype)
    M, N = theta0.shape
    dev, dt = theta0.device, theta0.dtype
    theta = theta0.clone()
    lam = torch.zeros(M, N, dtype=dt, device=dev) if lam0 is None else lam0.clone()
    mu = torch.full((M,), opts.mu0, dtype=dt, device=dev)
    prev_viol = torch.full((M,), float("inf"), dtype=dt, device=dev)
    omega = torch.full((M,), max(1e-2, gtol), dtype=dt, device=dev)
    stall = torch.zeros(M, dtype=torch.long, device=dev)
    iters = torch.zeros(M, dtype=torch.long, device=dev)
    converged = torch.zeros(M, dtype=torch.bool, device=dev)
    active = torch.ones(M, dtype=torch.bool, device=dev)
    r2_tight = prob.r2 + opts.resolved_margin(theta0.dtype)
    alphas = torch.tensor(_ALPHAS, dtype=dt, device=dev)
    ncs = torch.tensor(_NC, dtype=dt, device=dev)
    for _ in range(opts.max_iter):
        idx = active.nonzero().squeeze(-1)
        if idx.numel() == 0:
            break
        full = idx.numel() == M
        p = prob if full else prob.subset(idx)
        th, lm, m_, r2, om, stl = (theta, lam, mu, r2_tight, omega, stall) if full else \
            (theta[idx], lam[idx], mu[idx], r2_tight[idx], omega[idx], stall[idx])
        X = p.positions(th)
        alv, GXa, HXa, c = _al_terms(p, X, lm, m_, r2)
        f, grad, hess = p.derivs(th, GXa, HXa)
        L0 = f + alv
        gmax = grad.abs().amax(-1)
        inner_done = gmax <= om * (1.0 + L0.abs())
        tight = gmax <= gtol * (1.0 + L0.abs())
        # Newton step with a batched Armijo ladder for the rows still minimising.
        step, ncv, indef = _newton_direction(grad, hess)
        big = step.abs().amax(-1, keepdim=True)
        step = step * torch.clamp(opts.step_cap / big.clamp_min(1e-30), max=1.0)
        # Line search: the full step first; only rows where it fails Armijo, or with negative curvature,
        # evaluate the ladder of shorter steps and the negative-curvature candidates (one batched call),
        # and take the accepted candidate with the lowest L_A.
        L_full = _al_value(p, (th + step).unsqueeze(1), lm, m_, r2)[:, 0]
        slope = (grad * step).sum(-1)
        ok_full = (L_full <= L0 + 1e-4 * slope) & (L_full < L0) & torch.isfinite(L_full)
        has_nc_row = (ncv != 0).any(-1)
        new_th = th + step
        L_new = L_full
        has_ok = ok_full.clone()
        need = ~ok_full | has_nc_row
        if bool(need.any()):
            ni = need.nonzero().squeeze(-1)
            sp, nv, thn = step[ni], ncv[ni], th[ni]
            dirs = torch.cat([alphas[None, :, None] * sp.unsqueeze(1),
                              0.1 * sp.unsqueeze(1) + ncs[None, :, None] * opts.step_cap * nv.unsqueeze(1)], 1)
            psub = p.subset(ni)
            Lc = _al_value(psub, thn.unsqueeze(1) + dirs, lm[ni], m_[ni], r2[ni])
            sl = (grad[ni].unsqueeze(1) * dirs).sum(-1)
            L0n = L0[ni].unsqueeze(1)
            ok = (Lc <= L0n + 1e-4 * sl) & (Lc < L0n) & torch.isfinite(Lc)
            ok[:, len(_ALPHAS):] &= nv.ne(0).any(-1, keepdim=True)
            score = torch.where(ok, Lc, torch.full_like(Lc, float("inf")))
            pick = score.argmin(-1)
            best = score[torch.arange(ni.numel(), device=dev), pick]
            okn = ok.any(-1)
            better = okn & (~ok_full[ni] | (best < L_full[ni]))
            rows = ni[better]
            new_th[rows] = thn[better] + dirs[torch.arange(ni.numel(), device=dev)[better], pick[better]]
            L_new[rows] = best[better]
            has_ok[ni] = okn | ok_full[ni]
        # a saddle (negative curvature left) is not a solution
        convex = (ncv == 0).all(-1)
        inner_done = inner_done & convex
        tight = tight & convex
        # A failed line search, or three steps in a row that gain < 1e-7 relative (the non-smooth kink of
        # |x^{k+N} - y| at 0), mean no further progress at this (lam, mu): treat as inner-solved.
        tiny = has_ok & (L0 - L_new <= 1e-7 * (1.0 + L0.abs()))
        stl_next = torch.where(tiny, stl + 1, torch.zeros_like(stl))
        stalled = stl_next >= 3
        inner_done = inner_done | ~has_ok | stalled
        th_next = torch.where((inner_done | ~has_ok).unsqueeze(-1), th, new_th)
        # Multiplier update where the inner problem is solved.
        viol = c.amax(-1).clamp_min(0.0)
        lam_new = torch.clamp(lm + m_.unsqueeze(-1) * c, min=0.0)
        # KKT: grad L_A = grad F + sum lam_new grad c (stationarity, ``tight``), feasibility, complementarity.
        comp = (lam_new * c.abs()).amax(-1)
        done = (tight | ~has_ok | stalled) & (viol <= feas) & (comp <= 10 * gtol * (1.0 + L0.abs()))
        upd = inner_done & ~done
        lam_next = torch.where(upd.unsqueeze(-1), lam_new, lm)
        grow = upd & (viol > 0.25 * (prev_viol if full else prev_viol[idx]))
        mu_next = torch.where(grow, (m_ * 10.0).clamp(max=opts.mu_max), m_)
        pv_next = torch.where(upd, viol, prev_viol if full else prev_viol[idx])
        om_next = torch.where(upd, (om * 0.1).clamp_min(gtol), om)
        stl_next = torch.where(upd, torch.zeros_like(stl_next), stl_next)
        if full:
            theta, lam, mu, prev_viol, omega, stall = th_next, lam_next, mu_next, pv_next, om_next, stl_next
            iters = iters + 1
            converged = done
            active = ~done
        else:
            theta[idx], lam[idx], mu[idx], prev_viol[idx], omega[idx] = th_next, lam_next, mu_next, pv_next, om_next
            stall[idx] = stl_next
            iters[idx] += 1
            converged[idx] = done
            active[idx] = ~done
    X = prob.positions(theta)
    viol = prob.constraints(X).amax(-1).clamp_min(0.0)
    return SolveResult(theta, lam, prob.value(theta), viol, iters, converged)


SMOOTHING = (1e-3, 1e-5)
"""Continuation of the payoff-norm smoothing ``delta``: every row is solved with the first value; rows whose
norm argument ends below ``100 delta_next`` (near the kink at 0, e.g. a reachable target) are re-solved,
warm, with the next. Elsewhere the smoothing error ``~delta^2 / (2 |d|)`` is already negligible."""


def solve_smoothed(
    prob: HorizonProblem, theta0: Tensor, opts: SolverOptions | None = None, lam0: Tensor | None = None
) -> SolveResult:
    """:func:`solve` with the smoothing continuation :data:`SMOOTHING` (warm multipliers between stages)."""
    opts = opts or SolverOptions()
    prob = replace(prob, smooth=torch.full_like(prob.smooth, SMOOTHING[0]))
    res = solve(prob, theta0, opts, lam0)
    for delta in SMOOTHING[1:]:
        near = prob.kink_distance(res.theta) < 100 * delta
        if not bool(near.any()):
            break
        idx = near.nonzero().squeeze(-1)
        sub = prob.subset(idx)
        sub.smooth = torch.full_like(sub.smooth, delta)
        r = solve(sub, res.theta[idx], replace(opts, max_iter=min(opts.max_iter, 20)), res.lam[idx])
        res.theta[idx], res.lam[idx], res.violation[idx] = r.theta, r.lam, r.violation
        res.iters[idx] += r.iters
        res.converged[idx] = r.converged
        res.objective[idx] = r.objective
        prob.smooth[idx] = delta
    return res


def solve_multistart(
    prob: HorizonProblem, starts: Tensor, opts: SolverOptions | None = None, viol_tol: float = 1e-6,
    lam0: Tensor | None = None,
) -> tuple[SolveResult, Tensor]:
    """Solve from ``K`` starts ``[M, K, N]`` at once and keep, per instance, the best feasible solution
    (best EXACT objective among violation ``<= viol_tol``; the least violating one if none is feasible).

    ``lam0 [M, N]`` warm-starts the multipliers of every start. Returns the chosen :class:`SolveResult`
    (``[M]`` rows) and ``feasible [M]``.
    """
    M, K, N = starts.shape
    big = prob.repeat(K) if K > 1 else prob
    if lam0 is not None and K > 1:
        lam0 = lam0.repeat_interleave(K, 0)
    res = solve_smoothed(big, starts.reshape(M * K, N), opts, lam0)
    exact = big.objective(res.theta)
    F = (-exact if prob.maximise else exact).reshape(M, K)
    V = res.violation.reshape(M, K)
    feas = V <= viol_tol
    score = torch.where(feas, F, torch.full_like(F, float("inf")))
    best_f = score.argmin(-1)
    best_v = V.argmin(-1)
    any_feas = feas.any(-1)
    pick = torch.where(any_feas, best_f, best_v)
    rows = torch.arange(M, device=starts.device) * K + pick
    out = SolveResult(
        res.theta[rows], res.lam[rows], res.objective[rows], res.violation[rows], res.iters.reshape(M, K).sum(-1),
        res.converged[rows],
    )
    return out, any_feas
