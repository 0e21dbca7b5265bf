"""Batched modified-Newton linear algebra for the solver's tiny ``N x N`` Hessians (``N`` = horizon, 5-20).

LAPACK's batched routines cost about a microsecond per 10x10 matrix on a CPU core plus a per-call overhead,
and an eigendecomposition ~15 us; the solver needs one factorisation per instance and iteration, with a
descent direction also where the Hessian is indefinite. :func:`modified_newton` therefore works on the
entries as ``[M]`` vectors ("structure of arrays"), with the loops over the matrix indices unrolled in
Python: every operation is elementwise over the batch, there is no data-dependent control flow and no
host synchronisation, so the whole computation compiles into one vectorised loop (``torch.compile``) on a
CPU and into one kernel on a GPU, and it runs as plain (slower) eager torch anywhere.

Algorithm: the Gill-Murray-Wright modified Cholesky factorisation ``L D L^T = H + E`` (Gill, Murray & Wright,
*Practical Optimization*, 1981, Sec. 4.4.2.2), ``E >= 0`` diagonal, with bounded element growth -- applied
only at the pivots that are not positive: positive pivots are kept as they are, so on a positive definite
``H`` (however ill-conditioned: the payoff norm near a reachable target) the step is the exact Newton step
(GMW's growth bound alone would modify such matrices and slow Newton to a crawl there). The step solves
``(H + E) p = -g``. Where a pivot was
negative, the direction of negative curvature ``L^T s = e_k`` (``k`` the most negative pivot) is returned
as well (unit length, downhill), used by the line search to leave saddle points.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor


def modified_newton(grad: Tensor, hess: Tensor, rel_floor: float = 1e-8) -> tuple[Tensor, Tensor]:
    """Modified Newton step ``-(H + E)^{-1} g`` and a unit negative-curvature direction (zeros where none).

    ``grad [M, N]``, ``hess [M, N, N]`` (symmetrised here). ``rel_floor`` scales the smallest pivot
    ``delta = rel_floor * max(1, max|H|)``. Returns ``(step [M, N], ncv [M, N])``.
    """
    N = grad.shape[-1]
    H = 0.5 * (hess + hess.transpose(-1, -2))
    a = [[H[:, i, j] for j in range(N)] for i in range(N)]
    g = [grad[:, i] for i in range(N)]
    zero = torch.zeros_like(g[0])
    absdiag = torch.stack([a[i][i].abs() for i in range(N)], -1)
    gamma = absdiag.amax(-1)
    if N > 1:
        off = torch.stack([a[i][j].abs() for i in range(N) for j in range(i)], -1)
        xi = off.amax(-1)
    else:
        xi = zero
    scale = torch.maximum(gamma, xi)
    delta = rel_floor * torch.clamp(scale, min=1.0)
    nu = max(1.0, math.sqrt(N * N - 1.0))
    beta2 = torch.maximum(torch.maximum(gamma, xi / nu), delta)
    # L (unit lower triangular) as L[i][j], i > j; pivots d[j]; raw pivots c[j] (before modification)
    L: list[list[Tensor | None]] = [[None] * N for _ in range(N)]
    d: list[Tensor] = []
    craw: list[Tensor] = []
    # C[i][j] = L[i][j] * d[j] (the un-scaled column entries), kept for the recurrences
    C: list[list[Tensor | None]] = [[None] * N for _ in range(N)]
    for j in range(N):
        cjj = a[j][j]
        for s in range(j):
            cjj = cjj - L[j][s] * C[j][s]
        col = []
        for i in range(j + 1, N):
            cij = a[i][j]
            for s in range(j):
                cij = cij - L[i][s] * C[j][s]
            col.append(cij)
        if col:
            theta = torch.stack([c.abs() for c in col], -1).amax(-1)
            mod = torch.maximum(torch.maximum(cjj.abs(), theta * theta / beta2), delta)
        else:
            mod = torch.maximum(cjj.abs(), delta)
        dj = torch.where(cjj > delta, cjj, mod)  # a positive pivot is kept: exact Newton where H is PD
        d.append(dj)
        craw.append(cjj)
        inv = 1.0 / dj
        for off_i, i in enumerate(range(j + 1, N)):
            C[i][j] = col[off_i]
            L[i][j] = col[off_i] * inv
    # Solve L D L^T p = -g
    y: list[Tensor] = []
    for i in range(N):
        v = -g[i]
        for k in range(i):
            v = v - L[i][k] * y[k]
        y.append(v)
    z = [y[i] / d[i] for i in range(N)]
    step = _back_substitute(L, z)
    # Negative curvature: k = most negative raw pivot; solve L^T s = e_k.
    cr = torch.stack(craw, -1)
    kmin = cr.argmin(-1)
    neg = cr.amin(-1) < -delta
    sv = _back_substitute(L, [(kmin == i).to(grad.dtype) for i in range(N)])
    curv = (sv.unsqueeze(-2) @ H @ sv.unsqueeze(-1)).squeeze(-1).squeeze(-1)
    nrm = torch.linalg.vector_norm(sv, dim=-1).clamp_min(1e-300)
    sv = sv / nrm.unsqueeze(-1)
    downhill = torch.where((grad * sv).sum(-1) > 0, -1.0, 1.0).to(grad.dtype)
    use = neg & (curv < -delta * nrm * nrm)
    ncv = torch.where(use.unsqueeze(-1), downhill.unsqueeze(-1) * sv, torch.zeros_like(sv))
    return step, ncv


def _back_substitute(L: list[list[Tensor | None]], rhs: list[Tensor]) -> Tensor:
    """``x`` with ``L^T x = rhs`` for the unit lower-triangular ``L`` (row lists, batched entries), stacked ``[..., N]``."""
    N = len(rhs)
    x: list[Tensor | None] = [None] * N
    for i in reversed(range(N)):
        v = rhs[i]
        for k in range(i + 1, N):
            v = v - L[k][i] * x[k]
        x[i] = v
    return torch.stack(x, -1)


def _to_boundary(p: Tensor, d: Tensor, delta: Tensor) -> Tensor:
    """``tau >= 0`` with ``|p + tau d| = delta`` for ``|p| <= delta`` (zero where ``d = 0``)."""
    pd, dd, pp = (p * d).sum(-1), (d * d).sum(-1), (p * p).sum(-1)
    root = torch.sqrt(torch.clamp(pd * pd + dd * (delta * delta - pp), min=0.0))
    return torch.where(dd > 0, (root - pd) / torch.where(dd > 0, dd, torch.ones_like(dd)), torch.zeros_like(dd))


def steihaug(grad: Tensor, hess: Tensor, delta: Tensor) -> tuple[Tensor, Tensor]:
    """Steihaug-Toint truncated conjugate gradients for the trust-region subproblem
    ``min g^T p + p^T H p / 2`` s.t. ``|p|_2 <= delta`` (Nocedal & Wright, *Numerical Optimization*, 2nd ed.,
    Alg. 7.2), batched with masks: at most ``N`` CG steps, stopping at the boundary, on negative curvature
    (followed to the boundary) or at the residual ``|r| < |g| min(1/2, sqrt|g|)`` (superlinear near a
    solution). ``hess`` must be symmetric. Returns ``(p [M, N], p^T H p [M])``."""
    N = grad.shape[-1]
    p = torch.zeros_like(grad)
    r = grad.clone()
    d = -grad
    rr = (grad * grad).sum(-1)
    gn = torch.sqrt(rr)
    eps = gn * torch.clamp(torch.sqrt(gn), max=0.5)
    live = gn > 0
    d2 = delta * delta
    for _ in range(N):
        Bd = (hess @ d.unsqueeze(-1)).squeeze(-1)
        dBd = (d * Bd).sum(-1)
        negc = dBd <= 0
        alpha = rr / torch.where(negc, torch.ones_like(dBd), dBd)
        pn = p + alpha.unsqueeze(-1) * d
        out = ~negc & ((pn * pn).sum(-1) >= d2)
        hit = live & (negc | out)
        step = live & ~hit
        tau = _to_boundary(p, d, delta)
        p = torch.where(hit.unsqueeze(-1), p + tau.unsqueeze(-1) * d, torch.where(step.unsqueeze(-1), pn, p))
        r_new = r + alpha.unsqueeze(-1) * Bd
        rn = (r_new * r_new).sum(-1)
        cont = step & ~(torch.sqrt(rn) < eps)
        beta = rn / torch.where(rr > 0, rr, torch.ones_like(rr))
        d = torch.where(cont.unsqueeze(-1), -r_new + beta.unsqueeze(-1) * d, d)
        r = torch.where(cont.unsqueeze(-1), r_new, r)
        rr = torch.where(cont, rn, rr)
        live = cont
    pHp = (p * (hess @ p.unsqueeze(-1)).squeeze(-1)).sum(-1)
    return p, pHp
