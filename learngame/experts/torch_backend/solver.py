"""Batched constrained optimiser for the tiny heading problems: augmented Lagrangian + modified Newton.

For ``M`` independent problems ``min F(theta)`` s.t. ``c_i(theta) <= 0`` (:class:`HorizonProblem`) we
minimise the Powell-Hestenes-Rockafellar augmented Lagrangian

    L_A(theta; lam, mu) = F(theta) + 1/(2 mu) sum_i [max(0, lam_i + mu c_i)^2 - lam_i^2]

by Newton's method on the exact ``N x N`` Hessian, globalised by a trust region (:func:`_tr_iteration`):
Steihaug-Toint truncated CG for the step (:func:`learngame.experts.linalg.steihaug`), ONE trial point per
iteration accepted by the ratio test, the radius adapted from the ratio; the Gill-Murray-Wright modified
Cholesky pivots certify that no negative curvature is left at a point that meets the inner tolerance and give
the direction that leaves a saddle. ``method: line_search`` (:func:`_iteration`) is the earlier scheme:
modified-Cholesky steps with an Armijo line search over one batched ladder of 10 candidates. It is kept as
an independent second globalisation because neither dominates: on 150 held-out instances per inner game and
N (5, 10; the expert's starts; ``python benchmarks/bench_rhc.py --sections methods --methods 150``) the
trust region was worse by > 1e-3 on 3 of the 300 E_d ones (and the line search 1.1x faster at N = 5), the
line search worse on 1 P_r polar and 1 E_d instance (by 4.8%), both feasible everywhere, and the line search
1.0-1.9x slower on the other games (too few discordant instances for a significant quality difference).
Inner solves are inexact (tolerance 1e-2 -> ``gtol``), the multiplier update first-order,
``lam <- max(0, lam + mu c)`` (penalty ``mu`` x10 when the violation does not drop 4x).

Fixed shapes. One iteration (:func:`_tr_iteration`) is a pure function of tensors: every instance is updated
with masks, finished instances are frozen, nothing synchronises with the host and nothing depends on the
data's values for its shape. It is therefore compiled once per problem kind (``torch.compile``: one
vectorised C++ loop nest on a CPU, fused kernels on a GPU; ``SolverOptions.compile``) and otherwise runs
eagerly. The driver loop (:func:`solve`) looks at the host only every ``check_every`` iterations, to stop when
every instance is done and to compact the batch to the still-active rows when that pays (large batches, most
rows done: gathers cost less than the masked work they save).

Stopping (per instance, recorded honestly in :class:`SolveResult`):

- ``converged``: KKT -- stationarity of ``L_A`` (= of the Lagrangian at the updated multipliers) to ``gtol``,
  feasibility to ``feas_tol``, complementarity -- at a point with no negative curvature left;
- ``stalled``: feasible and complementary but no further descent (the trust radius collapsed or the line search
  failed, or three steps in a row gaining < 1e-7 relative): a non-smooth kink of the payoff (the norm at 0, the pure-pursuit direction), not
  a certified stationary point;
- ``capped``: still running at ``max_iter``.

Multi-start (:func:`solve_multistart`) solves ``K`` starts per instance together and keeps the best feasible
by the EXACT objective; starts that have run into the same point as an earlier start of their instance are
dropped early (``pruned``). :func:`solve_smoothed` adds the continuation in the smoothing of the norms.

The constraint is tightened internally (``SolverOptions.margin``, 1e-7 on ``r^2`` in float64) so that a
solution satisfies the original constraint exactly even when the iteration cap stops the multiplier
updates a little early; the reported violation is against the original constraint. In float32 the default
tolerances are ``feas_tol = 1e-6`` and ``margin = 1e-5`` on ``r^2``: reported violations stay below ~1e-5.

Size (~670 lines): one algorithm with its two globalisations, the multi-start driver and the dispatch of CPU
batches to :mod:`learngame.experts.numba_backend`; the iteration functions are kept together so that each
compiles to one ``torch.compile`` graph and the two backends can be read side by side.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from learngame.experts.linalg import modified_newton, steihaug
from learngame.experts.problems import HorizonProblem, ProblemSpec, constraints, derivs, positions, value
from learngame.experts.spec import LINE_SEARCH, PP_SMOOTHING, SMOOTHING, TR

METHODS = {"line_search": 0, "trust_region": 1}
"""``SolverOptions.method`` -> the code the numba kernels read."""


@dataclass
class SolverOptions:
    """Stopping rules and penalty schedule of :func:`solve`; ``None`` tolerances follow the dtype."""

    max_iter: int = 100
    """Newton iterations (plus multiplier updates) per instance; P_r's risk terms need more than 60 on ~3% of
    held-out instances."""
    gtol: float | None = None
    """Inner stop: ``max |grad L_A| <= gtol`` (default ``10 sqrt(eps)``)."""
    feas_tol: float | None = None
    """Outer stop: internal ``max c_i <= feas_tol`` (default 1e-10 in float64, 1e-6 in float32)."""
    mu0: float = 10.0
    mu_max: float = 1e9
    stage_iter: int = 20
    """Iteration cap of each later smoothing stage (warm, near a kink)."""
    step_cap: float = 1.0
    """``method: line_search``: largest heading change per Newton step (radians, infinity norm)."""
    margin: float | None = None
    """Internal tightening of ``r2`` (default 1e-7 in float64, 1e-5 in float32): a run stopped by ``max_iter``
    with a small internal violation is still feasible for the original constraint."""
    check_every: int = 4
    """Host checks (stop when all done; compaction; start pruning) every this many iterations."""
    compact_min: int = 256
    """Compact the batch to its active rows only when it has at least this many rows ..."""
    compact_frac: float = 0.5
    """... and at most this fraction of them is still active."""
    prune_tol: float = 1e-3
    """Multi-start: a start whose iterate comes within this heading distance (radians, max over the horizon) of
    an earlier live start of the same instance is dropped: it is running into the same point. (Looser values
    cost solution quality: trajectories of starts bound for different optima cross -- 0.02 rad lost 4% of the
    P_r instances.)"""
    warm_omega: float = 1e-4
    """Initial inner tolerance when multipliers are warm-started (``lam0`` given): the schedule
    ``1e-2 -> gtol`` need not be run again for a problem that is close to the one solved before."""
    method: str = "trust_region"
    """Globalisation of the Newton iteration: ``trust_region`` (Steihaug-Toint CG on the exact Hessian, one trial
    point per iteration, ratio test) or ``line_search`` (modified-Cholesky step, batched Armijo ladder)."""
    tr_radius0: float = 1.0
    """Initial trust radius (radians, Euclidean norm over the horizon)."""
    tr_radius_max: float = 3.0
    """Largest trust radius."""
    tr_radius_reset: float = 0.1
    """The radius is raised to at least this after a multiplier update (the subproblem has changed)."""
    tr_shrink: float = 0.25
    """A poor step (``rho < 1/4``) shrinks the radius to this fraction of the step's length."""
    compile: bool | None = None
    """``torch.compile`` the torch iteration; ``None``: :func:`compile_default` (env ``LEARNGAME_COMPILE``)."""
    compile_backend: str = "inductor"
    """``torch.compile`` backend (``inductor``: generated C++/Triton kernels; ``aot_eager`` traces without code
    generation, which the tests use to prove the iteration is one graph)."""
    backend: str = "auto"
    """``torch`` (batched tensor ops, any device), ``numba`` (compiled scalar code, CPU, float64 inside) or
    ``auto``: numba for CPU problems with the built-in pursuer model when numba is installed, else torch."""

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
    """``[M]`` bool: KKT tolerances met (a certified local solution)."""
    stalled: Tensor | None = None
    """``[M]`` bool: stopped feasible without descent at a kink, KKT not certified."""
    capped: Tensor | None = None
    """``[M]`` bool: still running at ``max_iter`` (counts, for multi-start, the starts cut short)."""
    pruned: Tensor | None = None
    """``[M]`` bool (multi-start rows): dropped as a duplicate of an earlier start."""
    mu: Tensor | None = None
    """``[M]`` final penalty parameter (warm-starts the next solve of a similar problem)."""


# ------------------------------------------------------------------------------------------------
# Compilation
# ------------------------------------------------------------------------------------------------


def compile_default(device: torch.device | str | None = None) -> bool:
    """Whether the torch solver compiles its iteration when ``SolverOptions.compile`` is ``None``.

    ``LEARNGAME_COMPILE=0/1`` decides; otherwise compile on CUDA (fused kernels, CUDA graphs) and not on a
    CPU, where the numba backend is the fast path and compiling the torch iteration costs minutes.
    """
    env = os.environ.get("LEARNGAME_COMPILE")
    if env is not None:
        return env.strip().lower() not in ("0", "false", "no", "off", "")
    return torch.device(device).type == "cuda" if device is not None else False


_COMPILED: dict = {}
_COMPILE_FAILED: set = set()


def _iteration_fn(spec: ProblemSpec, use_compile: bool, device: torch.device, backend: str = "inductor",
                  method: str = "trust_region"):
    """The iteration for ``spec`` and ``method``: compiled (cached per spec, device type, backend and method)
    or eager."""
    eager = _tr_iteration if method == "trust_region" else _iteration
    if not use_compile or not spec.builtin_model or spec.lure:
        return eager
    key = (spec.kind, spec.risk, spec.relevance_name, spec.capture, device.type, backend, method)
    if device.type in _COMPILE_FAILED:
        return eager
    fn = _COMPILED.get(key)
    if fn is None:
        mode = "reduce-overhead" if device.type == "cuda" and backend == "inductor" else None
        fn = torch.compile(eager, dynamic=True, fullgraph=True, mode=mode, backend=backend)
        _COMPILED[key] = fn
    return fn


# ------------------------------------------------------------------------------------------------
# One iteration (pure, fixed shape)
# ------------------------------------------------------------------------------------------------


def _al_terms(T: dict[str, Tensor], X: Tensor, lam: Tensor, mu: Tensor, r2: Tensor):
    """AL penalty value and its per-sample position derivatives."""
    d = X - T["w"]
    c = r2.unsqueeze(-1) - (d * d).sum(-1)
    y = torch.clamp(lam + mu.unsqueeze(-1) * c, min=0.0)
    val = ((y * y - lam * lam) / (2 * mu.unsqueeze(-1))).sum(-1)
    GX = (-2 * y).unsqueeze(-1) * d
    eye = torch.eye(2, dtype=X.dtype, device=X.device)
    act = (y > 0).to(X.dtype) * mu.unsqueeze(-1)
    HX = (-2 * y)[..., None, None] * eye + (4 * act)[..., None, None] * (d.unsqueeze(-1) * d.unsqueeze(-2))
    return val, GX, HX, c


def _al_value(spec: ProblemSpec, T: dict[str, Tensor], theta: Tensor, lam: Tensor, mu: Tensor, r2: Tensor) -> Tensor:
    """``L_A`` at candidate headings ``theta [M, K, N]`` (line search; the trust region's trial points: ``K = 1``)."""
    F = value(spec, T, theta)
    c = constraints(T, positions(T, theta), r2)
    y = torch.clamp(lam.unsqueeze(1) + mu[:, None, None] * c, min=0.0)
    return F + ((y * y - lam.unsqueeze(1) ** 2) / (2 * mu[:, None, None])).sum(-1)


def _iteration(
    spec: ProblemSpec, T: dict[str, Tensor], r2: Tensor, S: dict[str, Tensor],
    gtol: float, feas: float, step_cap: float, mu_max: float,
) -> dict[str, Tensor]:
    """One AL/modified-Newton iteration of every row; rows with ``S["active"]`` False are left unchanged."""
    theta, lam, mu, omega, stall = S["theta"], S["lam"], S["mu"], S["omega"], S["stall"]
    N = theta.shape[-1]
    X = positions(T, theta)
    alv, GXa, HXa, c = _al_terms(T, X, lam, mu, r2)
    f, grad, hess = derivs(spec, T, theta, GXa, HXa)
    L0 = f + alv
    sc = 1.0 + L0.abs()
    gmax = grad.abs().amax(-1)
    step, ncv = modified_newton(grad, hess)
    big = step.abs().amax(-1, keepdim=True)
    step = step * torch.clamp(step_cap / big.clamp_min(1e-30), max=1.0)
    # One batched line search: the Newton ladder and the negative-curvature moves.
    alphas = torch.tensor(LINE_SEARCH.alphas, dtype=theta.dtype, device=theta.device)
    ncs = torch.tensor(LINE_SEARCH.nc, dtype=theta.dtype, device=theta.device)
    dirs = torch.cat([alphas[None, :, None] * step.unsqueeze(1),
                      0.1 * step.unsqueeze(1) + (ncs * step_cap)[None, :, None] * ncv.unsqueeze(1)], 1)
    Lc = _al_value(spec, T, theta.unsqueeze(1) + dirs, lam, mu, r2)
    slope = (grad.unsqueeze(1) * dirs).sum(-1)
    L0c = L0.unsqueeze(1)
    has_nc = (ncv != 0).any(-1)
    ok = (Lc <= L0c + 1e-4 * slope) & (Lc < L0c) & torch.isfinite(Lc)
    allow = torch.cat([torch.ones_like(ok[:, : len(LINE_SEARCH.alphas)]), has_nc.unsqueeze(1).expand(-1, len(LINE_SEARCH.nc))], 1)
    ok = ok & allow
    # Backtracking: the longest Newton step on the ladder that satisfies Armijo; with negative curvature
    # present, the best of every acceptable candidate (ladder and curvature moves).
    n_a = len(LINE_SEARCH.alphas)
    first = torch.argmax(ok[:, :n_a].to(torch.int8), -1)
    score = torch.where(ok, Lc, torch.full_like(Lc, float("inf")))
    pick = torch.where(has_nc, score.argmin(-1), first)
    has_ok = ok.any(-1)
    chosen = torch.gather(dirs, 1, pick[:, None, None].expand(-1, 1, N)).squeeze(1)
    L_new = torch.gather(Lc, 1, pick[:, None]).squeeze(1)
    # a saddle (negative curvature left) is not a solution
    convex = ~has_nc
    inner_done = (gmax <= omega * sc) & convex
    tight = (gmax <= gtol * sc) & convex
    tiny = has_ok & (L0 - L_new <= 1e-7 * sc)
    stl_next = torch.where(tiny, stall + 1, torch.zeros_like(stall))
    no_progress = ~has_ok | (stl_next >= 3)
    inner_done = inner_done | no_progress
    th_next = torch.where(inner_done.unsqueeze(-1), theta, theta + chosen)
    out = _al_outer(S, c, stl_next, tight, no_progress, inner_done, gtol, feas, sc, mu_max)
    return _commit(S, out, th_next)


def _al_outer(
    S: dict[str, Tensor], c: Tensor, stall: Tensor, tight: Tensor, no_progress: Tensor, inner_done: Tensor,
    gtol: float, feas: float, sc: Tensor, mu_max: float,
) -> dict[str, Tensor]:
    """The augmented-Lagrangian outer rule shared by both globalisations: KKT / stall stopping tests, and
    for rows whose inner problem is done (but not the whole problem) the multiplier update, the penalty
    growth when the violation did not fall by 4x, and the tighter inner tolerance."""
    lam, mu, omega = S["lam"], S["mu"], S["omega"]
    viol = c.amax(-1).clamp_min(0.0)
    lam_new = torch.clamp(lam + mu.unsqueeze(-1) * c, min=0.0)
    comp = (lam_new * c.abs()).amax(-1)
    kkt_rest = (viol <= feas) & (comp <= 10 * gtol * sc)
    done_kkt = tight & kkt_rest
    done_stall = no_progress & kkt_rest & ~tight
    done = done_kkt | done_stall
    upd = inner_done & ~done
    grow = upd & (viol > 0.25 * S["prev_viol"])
    return {
        "lam": torch.where(upd.unsqueeze(-1), lam_new, lam),
        "mu": torch.where(grow, (mu * 10.0).clamp(max=mu_max), mu),
        "prev_viol": torch.where(upd, viol, S["prev_viol"]),
        "omega": torch.where(upd, (omega * 0.1).clamp_min(gtol), omega),
        "stall": torch.where(upd, torch.zeros_like(stall), stall),
        "converged": done_kkt, "stalled": done_stall, "done": done, "updated": upd,
    }


def _commit(S: dict[str, Tensor], out: dict[str, Tensor], th_next: Tensor, **extra: Tensor) -> dict[str, Tensor]:
    """The next state: the new values for active rows, the old ones for rows already stopped."""
    a = S["active"]
    a1 = a.unsqueeze(-1)
    nxt = {
        "theta": torch.where(a1, th_next, S["theta"]),
        "lam": torch.where(a1, out["lam"], S["lam"]),
        "mu": torch.where(a, out["mu"], S["mu"]),
        "prev_viol": torch.where(a, out["prev_viol"], S["prev_viol"]),
        "omega": torch.where(a, out["omega"], S["omega"]),
        "stall": torch.where(a, out["stall"], S["stall"]),
    }
    nxt.update({k: torch.where(a, v, S[k]) for k, v in extra.items()})
    nxt.update({
        "iters": S["iters"] + a.to(S["iters"].dtype),
        "converged": torch.where(a, out["converged"], S["converged"]),
        "stalled": torch.where(a, out["stalled"], S["stalled"]),
        "active": a & ~out["done"],
        "pruned": S["pruned"],
    })
    return nxt


def _tr_iteration(
    spec: ProblemSpec, T: dict[str, Tensor], r2: Tensor, S: dict[str, Tensor],
    gtol: float, feas: float, radius_max: float, mu_max: float, radius_reset: float, shrink: float = 0.25,
) -> dict[str, Tensor]:
    """One AL/trust-region Newton iteration of every row; rows with ``S["active"]`` False are left unchanged.

    The step minimises the exact quadratic model of ``L_A`` in the ball ``|p|_2 <= radius`` by Steihaug-Toint
    CG (:func:`learngame.experts.linalg.steihaug`); ONE trial point, accepted by the ratio test
    ``rho = (L_A(theta) - L_A(theta + p)) / (m(0) - m(p)) >= eta``, the radius adapted from ``rho``. At a
    point that meets the inner tolerance, the modified Cholesky pivots certify that no negative curvature is
    left; at a saddle the trial point is the CG step or ``radius`` along the negative-curvature direction,
    whichever the model prefers. Stopping and multiplier
    rules: :func:`_al_outer`; a point meeting the inner tolerance updates the multipliers without a trial
    step."""
    eta, low, high, rmin, fmin = TR
    theta, lam, mu, omega, stall, delta = S["theta"], S["lam"], S["mu"], S["omega"], S["stall"], S["radius"]
    X = positions(T, theta)
    alv, GXa, HXa, c = _al_terms(T, X, lam, mu, r2)
    f, grad, hess = derivs(spec, T, theta, GXa, HXa)
    H = 0.5 * (hess + hess.transpose(-1, -2))
    L0 = f + alv
    sc = 1.0 + L0.abs()
    gmax = grad.abs().amax(-1)
    near = gmax <= omega * sc
    _, ncv = modified_newton(grad, H)
    has_nc = near & (ncv != 0).any(-1)
    convex = ~has_nc
    inner_first = near & convex
    p_cg, pHp_cg = steihaug(grad, H, delta)
    p_nc = delta.unsqueeze(-1) * ncv
    pHp_nc = (p_nc * (H @ p_nc.unsqueeze(-1)).squeeze(-1)).sum(-1)
    m_cg = (grad * p_cg).sum(-1) + 0.5 * pHp_cg
    m_nc = (grad * p_nc).sum(-1) + 0.5 * pHp_nc
    use_nc = has_nc & (m_nc < m_cg)  # at a saddle: the negative-curvature move when the model prefers it
    p = torch.where(use_nc.unsqueeze(-1), p_nc, p_cg)
    pn = torch.linalg.vector_norm(p, dim=-1)
    gp = torch.where(use_nc, (grad * p_nc).sum(-1), (grad * p_cg).sum(-1))
    pred = -torch.where(use_nc, m_nc, m_cg)
    Lc = _al_value(spec, T, (theta + p).unsqueeze(1), lam, mu, r2).squeeze(1)
    rho = (L0 - Lc) / pred.clamp_min(1e-300)
    fin = torch.isfinite(Lc)
    ok = ~inner_first & fin & (Lc < L0) & (rho >= eta)
    bad = ~inner_first & ~(fin & (rho >= low))
    grow = ~inner_first & ~bad & (rho > high) & (pn >= 0.99 * delta)
    curv = Lc - L0 - gp
    okc = fin & (curv > 0)
    fac = torch.where(okc, -gp / (2.0 * torch.where(okc, curv, torch.ones_like(curv))), torch.full_like(curv, fmin))
    fac = torch.clamp(torch.clamp(fac, min=fmin), max=shrink)
    d_next = torch.where(bad, fac * pn, torch.where(grow, torch.clamp(2.0 * delta, max=radius_max), delta))
    tight = (gmax <= gtol * sc) & convex
    tiny = ok & (L0 - Lc <= 1e-7 * sc)
    stl_next = torch.where(tiny, stall + 1, torch.zeros_like(stall))
    no_progress = ~inner_first & ((~ok & (d_next < rmin)) | (stl_next >= 3))
    inner_done = inner_first | no_progress
    th_next = torch.where((ok & ~inner_done).unsqueeze(-1), theta + p, theta)
    out = _al_outer(S, c, stl_next, tight, no_progress, inner_done, gtol, feas, sc, mu_max)
    d_next = torch.where(out["updated"], torch.clamp(d_next, min=radius_reset), d_next)
    return _commit(S, out, th_next, radius=d_next)


# ------------------------------------------------------------------------------------------------
# Driver
# ------------------------------------------------------------------------------------------------


def _wrap(a: Tensor) -> Tensor:
    return torch.remainder(a + math.pi, 2 * math.pi) - math.pi


def _prune_duplicates(theta: Tensor, active: Tensor, pruned: Tensor, group: int, tol: float) -> tuple[Tensor, Tensor]:
    """Drop (deactivate, mark ``pruned``) active starts that coincide with an earlier live start of the same
    instance (rows ``m * group .. m * group + group - 1``). Returns ``(active, pruned)``."""
    M, N = theta.shape
    th = theta.reshape(M // group, group, N)
    dist = _wrap(th.unsqueeze(2) - th.unsqueeze(1)).abs().amax(-1)  # [G, K, K]
    live = ~pruned.reshape(M // group, group)
    earlier = torch.ones(group, group, dtype=torch.bool, device=th.device).tril(-1)  # [k, k'] k' < k
    dup = ((dist < tol) & earlier & live.unsqueeze(1)).any(-1).reshape(M)
    drop = dup & active
    return active & ~drop, pruned | drop


def solve(
    prob: HorizonProblem, theta0: Tensor, opts: SolverOptions | None = None, lam0: Tensor | None = None,
    group: int = 1, mu0: Tensor | None = None, skip: Tensor | None = None,
) -> SolveResult:
    """Solve the ``M`` problems of ``prob`` from ``theta0 [M, N]`` (see the module docstring).

    ``lam0, mu0 [M, N], [M]``: warm multipliers and penalties. ``group = K > 1``: rows come in blocks of ``K``
    starts of one instance (duplicate starts are pruned). ``skip [M]``: rows not to solve (absent starts).
    """
    opts = opts or SolverOptions()
    gtol, feas = opts.resolved(theta0.dtype)
    M, N = theta0.shape
    dev, dt = theta0.device, theta0.dtype
    spec = prob.spec
    T = prob.tensors()
    r2_tight = prob.r2 + opts.resolved_margin(dt)
    # warm rows: multipliers (and penalties, where mu0 > 0) from a previous solve; the others start cold
    if lam0 is None:
        warm = torch.zeros(M, dtype=torch.bool, device=dev)
    else:
        warm = torch.ones(M, dtype=torch.bool, device=dev) if mu0 is None else mu0 > 0
    cold_mu = torch.full((M,), opts.mu0, dtype=dt, device=dev)
    S = {
        "theta": theta0.clone(),
        "lam": torch.zeros(M, N, dtype=dt, device=dev) if lam0 is None else torch.where(warm.unsqueeze(-1), lam0, 0.0),
        "mu": cold_mu if mu0 is None else torch.where(warm, mu0.to(dt), cold_mu),
        "prev_viol": torch.full((M,), float("inf"), dtype=dt, device=dev),
        "omega": torch.where(warm, max(opts.warm_omega, gtol), max(1e-2, gtol)).to(dt),
        "stall": torch.zeros(M, dtype=torch.long, device=dev),
        "radius": torch.full((M,), opts.tr_radius0, dtype=dt, device=dev),
        "iters": torch.zeros(M, dtype=torch.long, device=dev),
        "converged": torch.zeros(M, dtype=torch.bool, device=dev),
        "stalled": torch.zeros(M, dtype=torch.bool, device=dev),
        "active": torch.ones(M, dtype=torch.bool, device=dev) if skip is None else ~skip,
        "pruned": torch.zeros(M, dtype=torch.bool, device=dev) if skip is None else skip.clone(),
    }
    use_compile = compile_default(dev) if opts.compile is None else opts.compile
    step = _iteration_fn(spec, use_compile, dev, opts.compile_backend, opts.method)
    eager = _tr_iteration if opts.method == "trust_region" else _iteration
    if opts.method == "trust_region":
        args = (gtol, feas, opts.tr_radius_max, opts.mu_max, opts.tr_radius_reset, opts.tr_shrink)
    else:
        args = (gtol, feas, opts.step_cap, opts.mu_max)
    if group > 1:  # starts that coincide from the outset
        S["active"], S["pruned"] = _prune_duplicates(S["theta"], S["active"], S["pruned"], group, opts.prune_tol)
    rows: Tensor | None = None  # compacted: the full-batch rows of the current ones
    full, Tc, r2c, Sc = S, T, r2_tight, S
    for it in range(opts.max_iter):
        try:
            Sc = step(spec, Tc, r2c, Sc, *args)
        except Exception:  # noqa: BLE001 - a compiler failure must not stop the game: fall back to eager
            if step is eager:
                raise
            _COMPILE_FAILED.add(dev.type)
            step = eager
            Sc = step(spec, Tc, r2c, Sc, *args)
        if (it + 1) % opts.check_every and it + 1 < opts.max_iter:
            continue
        if group > 1:
            if rows is None:
                Sc["active"], Sc["pruned"] = _prune_duplicates(Sc["theta"], Sc["active"], Sc["pruned"], group,
                                                               opts.prune_tol)
            else:  # on the full layout: the compacted rows no longer come in blocks
                th_f = full["theta"].index_copy(0, rows, Sc["theta"])
                act_f = torch.zeros_like(full["active"]).index_copy(0, rows, Sc["active"])
                act_f, full["pruned"] = _prune_duplicates(th_f, act_f, full["pruned"], group, opts.prune_tol)
                Sc["active"], Sc["pruned"] = act_f[rows], full["pruned"][rows]
        n_active = int(Sc["active"].sum())
        if n_active == 0:
            break
        Mc = Sc["theta"].shape[0]
        if Mc >= opts.compact_min and n_active <= opts.compact_frac * Mc:
            keep = Sc["active"].nonzero().squeeze(-1)
            if rows is None:
                full = {k: v.clone() for k, v in Sc.items()}
                rows = keep
            else:
                for k, v in Sc.items():
                    full[k][rows] = v
                rows = rows[keep]
            Sc = {k: v[keep] for k, v in Sc.items()}
            Tc = {k: v[rows] for k, v in T.items()}
            r2c = r2_tight[rows]
    if rows is not None:
        for k, v in Sc.items():
            full[k][rows] = v
        S = full
    else:
        S = Sc
    theta = S["theta"]
    viol = prob.constraints(prob.positions(theta)).amax(-1).clamp_min(0.0)
    return SolveResult(theta, S["lam"], prob.value(theta), viol, S["iters"], S["converged"], S["stalled"],
                       S["active"], S["pruned"], S["mu"])


def solve_smoothed(
    prob: HorizonProblem, theta0: Tensor, opts: SolverOptions | None = None, lam0: Tensor | None = None,
    group: int = 1, mu0: Tensor | None = None, skip: Tensor | None = None,
) -> SolveResult:
    """:func:`solve` with the smoothing continuation :data:`SMOOTHING` (warm multipliers between stages)."""
    opts = opts or SolverOptions()
    dec = prob.kind == "deceptive"
    prob = replace(prob, smooth=torch.full_like(prob.smooth, SMOOTHING[0]),
                   pp_smooth=torch.full_like(prob.pp_smooth, PP_SMOOTHING[0] if dec else 0.0))
    res = solve(prob, theta0, opts, lam0, group, mu0, skip)
    for stage in range(1, len(SMOOTHING)):
        delta, dpp = SMOOTHING[stage], PP_SMOOTHING[stage]
        near = prob.kink_distance(res.theta) < 100 * delta
        if dec:
            near = near | (prob.chase_distance(res.theta) < 30 * PP_SMOOTHING[stage - 1])
        near = near & ~res.pruned
        if not bool(near.any()):
            break
        idx = near.nonzero().squeeze(-1)
        sub = prob.subset(idx)
        sub.smooth = torch.full_like(sub.smooth, delta)
        if dec:
            sub.pp_smooth = torch.full_like(sub.pp_smooth, dpp)
        r = solve(sub, res.theta[idx], replace(opts, max_iter=min(opts.max_iter, opts.stage_iter)), res.lam[idx],
                  mu0=res.mu[idx])
        res.theta[idx], res.lam[idx], res.violation[idx], res.mu[idx] = r.theta, r.lam, r.violation, r.mu
        res.iters[idx] += r.iters
        res.converged[idx] = r.converged
        res.stalled[idx] = r.stalled
        res.capped[idx] = r.capped
        res.objective[idx] = r.objective
        prob.smooth[idx] = delta
        if dec:
            prob.pp_smooth[idx] = dpp
    return res


def solve_multistart(
    prob: HorizonProblem, starts: Tensor, opts: SolverOptions | None = None, viol_tol: float = 1e-6,
    lam0: Tensor | None = None, mu0: Tensor | None = None, start_mask: Tensor | None = None,
) -> tuple[SolveResult, Tensor]:
    """Solve from ``K`` starts ``[M, K, N]`` at once and keep, per instance, the best feasible solution
    (best EXACT objective among violation ``<= viol_tol``; the least violating one if none is feasible).

    ``lam0 [M, N]`` and ``mu0 [M]`` warm-start the multipliers and penalties of the FIRST start (the warm plan;
    the others are new points, whose solves start cold: a stiff warm penalty makes a start from the other side
    of the obstacle crawl along it); ``start_mask [M, K]``
    (False = no such start) lets instances use fewer starts than ``K`` (the first start must be present). Returns the chosen :class:`SolveResult`
    (``[M]`` rows; ``iters`` and ``capped`` summed over the starts, ``pruned`` counts dropped starts) and
    ``feasible [M]``.
    """
    opts = opts or SolverOptions()
    if use_numba(prob, opts):
        return _multistart_numba(prob, starts, opts, viol_tol, lam0, mu0, start_mask)
    M, K, N = starts.shape
    big = prob.repeat(K) if K > 1 else prob
    if lam0 is not None and K > 1:  # warm: the first start (the warm plan) only
        lam0 = lam0.repeat_interleave(K, 0)
        if mu0 is None:
            mu0 = torch.full((M,), opts.mu0, dtype=starts.dtype, device=starts.device)
        first = (torch.arange(M * K, device=starts.device) % K) == 0
        mu0 = torch.where(first, mu0.to(starts.dtype).repeat_interleave(K, 0), torch.zeros((), dtype=starts.dtype))
    skip = None if start_mask is None else ~start_mask.reshape(M * K)
    res = solve_smoothed(big, starts.reshape(M * K, N), opts, lam0, group=K, mu0=mu0, skip=skip)
    exact = big.objective(res.theta)
    F = (-exact if prob.maximise else exact).reshape(M, K)
    V = res.violation.reshape(M, K)
    pruned = res.pruned.reshape(M, K)
    feas = (V <= viol_tol) & ~pruned
    score = torch.where(feas, F, torch.full_like(F, float("inf")))
    best_f = score.argmin(-1)
    best_v = torch.where(pruned, torch.full_like(V, float("inf")), V).argmin(-1)
    any_feas = feas.any(-1)
    pick = torch.where(any_feas, best_f, best_v)
    rows = torch.arange(M, device=starts.device) * K + pick
    out = SolveResult(
        res.theta[rows], res.lam[rows], res.objective[rows], res.violation[rows], res.iters.reshape(M, K).sum(-1),
        res.converged[rows], res.stalled[rows], res.capped.reshape(M, K).sum(-1), pruned.sum(-1), res.mu[rows],
    )
    return out, any_feas


# ------------------------------------------------------------------------------------------------
# CPU backend (numba): the same algorithm, compiled scalar code (learngame.experts.numba_backend.kernels)
# ------------------------------------------------------------------------------------------------


def numba_available() -> bool:
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def use_numba(prob: HorizonProblem, opts: SolverOptions) -> bool:
    """Whether :func:`solve_multistart` runs on the numba backend for ``prob`` (see ``SolverOptions.backend``)."""
    if opts.backend == "torch":
        return False
    ok = prob.x0.device.type == "cpu" and prob.spec.builtin_model and not prob.spec.lure and numba_available()
    if opts.backend == "numba" and not ok:
        raise ValueError("solver backend 'numba' needs CPU tensors, the built-in pursuer model (E_d's payoff) and "
                         "numba installed")
    return ok


def _np(t: Tensor | None, shape: tuple[int, ...]) -> np.ndarray:
    if t is None:
        return np.zeros(shape)
    return np.ascontiguousarray(t.detach().to(torch.float64).numpy())


def numba_rows(prob: HorizonProblem):
    """The problem's per-instance data as float64 arrays for :mod:`learngame.experts.numba_backend.kernels`
    (:class:`~learngame.experts.numba_backend.kernels.Data`)."""
    from learngame.experts.numba_backend.kernels import Data

    M, N = prob.M, prob.N
    cap = np.zeros((M, 3))
    if prob.spec.capture:
        cap = np.ascontiguousarray(torch.stack([prob.eps, prob.c_dt, prob.soft], -1).detach().to(torch.float64).numpy())
    return Data(
        x0=_np(prob.x0, (M, 2)), a=_np(prob.speed * prob.dt, (M,)), w=_np(prob.w, (M, N, 2)), r2=_np(prob.r2, (M,)),
        tgt=_np(prob.target, (M, 2)), path=_np(prob.path if prob.spec.capture else None, (M, N, 2)), cap=cap,
        P=_np(prob.risk_P, (M, N, 2, 2)), r_o=_np(prob.r_o, (M,)), xp0=_np(prob.x_p0, (M, 2)),
        b=_np(None if prob.u_c is None else prob.u_c * prob.dt, (M,)), w_end=_np(prob.w_end, (M, 2)),
        ao=_np(prob.alpha_o, (M,)), ad=_np(prob.alpha_d, (M,)),
    )


def _multistart_numba(
    prob: HorizonProblem, starts: Tensor, opts: SolverOptions, viol_tol: float, lam0: Tensor | None,
    mu0: Tensor | None = None, start_mask: Tensor | None = None,
) -> tuple[SolveResult, Tensor]:
    from learngame.experts.numba_backend import kernels as ck

    M, K, N = starts.shape
    out_dtype, dev = starts.dtype, starts.device
    spec = prob.spec
    data = numba_rows(prob)
    mask = np.ones((M, K), np.bool_) if start_mask is None else np.ascontiguousarray(start_mask.cpu().numpy())
    warm = lam0 is not None
    lam = _np(lam0, (M, N)) if warm else np.zeros((M, N))
    mu = (np.full(M, opts.mu0) if mu0 is None else _np(mu0, (M,))) if warm else np.zeros(M)
    out = ck.multi_out(M, N)
    ck.multistart(ck.KIND_CODES[spec.kind], bool(spec.risk), ck.RELEVANCE_CODES[spec.relevance_name], np.arange(M),
                  data, np.ascontiguousarray(starts.detach().to(torch.float64).numpy()), mask, lam, mu,
                  solver_params(opts, out_dtype, viol_tol), out)
    return _numba_result(out, out_dtype, dev)


def solver_params(opts: SolverOptions, dtype: torch.dtype, viol_tol: float):
    """``opts`` resolved for ``dtype`` as the numba kernels read them (``numba_backend.kernels.SolverParams``)."""
    from learngame.experts.numba_backend.kernels import SolverParams

    gtol, feas = opts.resolved(dtype)
    return SolverParams(
        max_iter=int(opts.max_iter), stage_iter=int(min(opts.max_iter, opts.stage_iter)),
        check_every=int(opts.check_every), gtol=float(gtol), feas=float(feas), mu0=float(opts.mu0),
        mu_max=float(opts.mu_max), prune_tol=float(opts.prune_tol), tr_radius0=float(opts.tr_radius0),
        tr_radius_max=float(opts.tr_radius_max), tr_radius_reset=float(opts.tr_radius_reset),
        tr_shrink=float(opts.tr_shrink), method=METHODS[opts.method], step_cap=float(opts.step_cap),
        margin=float(opts.resolved_margin(dtype)), warm_omega=float(opts.warm_omega),
        viol_tol=float(viol_tol), smoothing=np.array(SMOOTHING), pp_smoothing=np.array(PP_SMOOTHING))


def _numba_result(out, dtype: torch.dtype, dev: torch.device) -> tuple[SolveResult, Tensor]:
    th, lam, mu, smv, viol, iters, conv, stall, capped, pruned, feas = (torch.from_numpy(x) for x in out)
    fl = lambda x: x.to(device=dev, dtype=dtype)  # noqa: E731
    dv = lambda x: x.to(device=dev)  # noqa: E731
    res = SolveResult(fl(th), fl(lam), fl(smv), fl(viol), dv(iters), dv(conv), dv(stall), dv(capped), dv(pruned),
                      fl(mu))
    return res, dv(feas)
