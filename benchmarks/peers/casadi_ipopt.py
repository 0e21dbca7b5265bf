"""The CasADi + IPOPT peer: what a do-mpc / CasADi user would pick for these games.

Each inner problem kind is built ONCE per ``(kind, N, risk, relevance)`` as a CasADi ``nlpsol("ipopt")``
over the headings with the instance data as parameters (current position, step ``a = s dt``, obstacle
samples, ``r2``, the opponent's endpoint, the risk matrices ``P_i`` and ``r_o``; for E_d the pursuer's
position and step, the true obstacle's last sample and ``alpha_o, alpha_d``); exact Hessian by CasADi's
AD; MUMPS; one thread. Every call is warm-started with the given start (``x0``) and, where the caller
has them (later Gauss-Seidel sweeps), the previous multipliers (``lam_g0``, ``warm_start_init_point``).
The ``K`` starts of one call go through ``solver.map(K)`` (one C++ call instead of ``K`` Python calls).

The payoff norms are smoothed as ``sqrt(|d|^2 + delta^2)`` (IPOPT needs twice-differentiable functions),
with the torch expert's continuation: every start with ``delta = 1e-3``, then the chosen plan re-solved
warm with ``delta = 1e-5`` when its norm argument ends within ``100 delta`` of the kink (a reachable
target; with a tiny ``delta`` from the start IPOPT hits its iteration cap there). ``delta`` is a parameter,
so one built solver serves both stages. The returned plans are scored by the EXACT objective of
:mod:`benchmarks.peers.np_problems`. ``casadi`` is imported lazily: :func:`available` says whether it is
installed (``pip install -e ".[bench]"``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .np_problems import NpProblem
from .numpy_slsqp import InnerResult, pick_best


def available() -> bool:
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def _relevance_ca(ca, z, name: str):
    """``gamma_tilde(min(z, 0))`` in CasADi (names of ``learngame.game.sensitivity.RELEVANCE_FUNCTIONS``)."""
    z = ca.fmin(z, 0)
    if name == "logistic":
        s = 1 / (1 + ca.exp(-z))
        return s * (1 - s)
    if name == "gaussian":
        return ca.exp(-z * z)
    if name == "hat":
        return ca.fmax(1 - ca.fabs(z), 0)
    if name == "cauchy":
        return 1 / (1 + z * z)
    raise ValueError(f"unknown relevance {name!r}")


SMOOTHING = (1e-3, 1e-5)
"""IPOPT's payoff-norm smoothing continuation (the expert's ``learngame.experts.spec.SMOOTHING`` less its first,
coarsest stage)."""


def _n_params(kind: str, N: int, risk: bool) -> int:
    n = 2 + 1 + 2 * N + 1 + 1
    if kind == "pursuer":
        n += 2 + (1 + 4 * N if risk else 0)
    elif kind == "evader":
        n += 2
    else:
        n += 2 + 1 + 2 + 2
    return n


def params_of(prob: NpProblem, delta: float) -> np.ndarray:
    """The parameter vector of ``prob`` (smoothing ``delta``) in the layout of :meth:`IpoptInner._build`."""
    parts = [prob.x0, [prob.a], prob.w.ravel(), [prob.r2, delta]]
    if prob.kind == "pursuer":
        parts.append(prob.target)
        if prob.P is not None:
            parts += [[prob.r_o], prob.P.reshape(-1)]
    elif prob.kind == "evader":
        parts.append(prob.target)
    else:
        parts += [prob.x_p0, [prob.u_c * prob.dt], prob.w_end, [prob.alpha_o, prob.alpha_d]]
    return np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])


@dataclass
class IpoptInner:
    """IPOPT from each start (multi-start via ``map``), best feasible kept (same rule as the expert)."""

    viol_tol: float = 1e-6
    tol: float = 1e-8
    max_iter: int = 200
    use_map: bool = True
    name: str = "casadi_ipopt"
    _cache: dict = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        os.environ.setdefault("OMP_NUM_THREADS", "1")

    # ---- building ------------------------------------------------------------------------------------
    def _build(self, kind: str, N: int, risk: bool, relevance: str, warm: bool):
        import casadi as ca

        th = ca.SX.sym("theta", N)
        p = ca.SX.sym("p", _n_params(kind, N, risk))
        x0, a = p[0:2], p[2]
        w = [p[3 + 2 * i: 5 + 2 * i] for i in range(N)]
        r2, delta = p[3 + 2 * N], p[4 + 2 * N]
        o = 5 + 2 * N
        X, x = [], x0
        for i in range(N):
            x = x + a * ca.vertcat(ca.cos(th[i]), ca.sin(th[i]))
            X.append(x)
        def norm(v):
            return ca.sqrt(ca.sumsqr(v) + delta * delta)

        if kind == "pursuer":
            f = norm(X[-1] - p[o:o + 2])
            if risk:
                r_o = p[o + 2]
                for i in range(N):
                    P = p[o + 3 + 4 * i: o + 7 + 4 * i]  # row-major P_i
                    d = X[i] - w[i]
                    q = d[0] * (P[0] * d[0] + P[1] * d[1]) + d[1] * (P[2] * d[0] + P[3] * d[1])
                    gam = _relevance_ca(ca, r_o * r_o - ca.sumsqr(d), relevance)
                    f = f + gam * gam * q
        elif kind == "evader":
            f = -norm(X[-1] - p[o:o + 2])
        else:
            h, b, w_end, ao, ad = p[o:o + 2], p[o + 2], p[o + 3:o + 5], p[o + 5], p[o + 6]
            prev = [x0] + X[:-1]
            for i in range(N):
                dd = prev[i] - h
                h = h + b * dd / ca.sqrt(ca.sumsqr(dd) + 1e-24)
            f = -(ao * norm(h - X[-1]) - ad * norm(h - w_end))
        g = ca.vertcat(*[ca.sumsqr(X[i] - w[i]) - r2 for i in range(N)])
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": self.tol,
                "ipopt.max_iter": self.max_iter, "ipopt.linear_solver": "mumps"}
        if warm:
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-9,
                         "ipopt.warm_start_mult_bound_push": 1e-9, "ipopt.mu_init": 1e-6})
        return ca.nlpsol(f"{kind}{N}{'r' if risk else ''}{'w' if warm else ''}", "ipopt",
                         {"x": th, "p": p, "f": f, "g": g}, opts)

    def solver(self, kind: str, N: int, risk: bool, relevance: str, warm: bool, K: int = 1):
        """The (cached) solver of one kind, mapped over ``K`` starts when ``use_map``."""
        key = (kind, N, risk, relevance if risk else "", warm)
        if key not in self._cache:
            self._cache[key] = {1: self._build(kind, N, risk, relevance, warm)}
        byk = self._cache[key]
        if K not in byk:
            byk[K] = byk[1].map(K)
        return byk[K]

    # ---- solving -------------------------------------------------------------------------------------
    def _run(self, prob: NpProblem, starts: np.ndarray, lam0: np.ndarray | None, delta: float):
        K, N = starts.shape
        risk = prob.kind == "pursuer" and prob.P is not None
        warm = lam0 is not None
        pv = params_of(prob, delta)
        kw = {"lbg": 0.0, "ubg": np.inf}
        if self.use_map and K > 1:
            S = self.solver(prob.kind, N, risk, prob.relevance, warm, K)
            args = {"x0": starts.T, "p": np.tile(pv[:, None], (1, K)), **kw}
            if warm:
                args["lam_g0"] = np.tile(np.asarray(lam0, dtype=float)[:, None], (1, K))
            out = S(**args)
            xs = np.asarray(out["x"]).reshape(N, K).T
            lg = np.asarray(out["lam_g"]).reshape(N, K).T
            return list(xs), list(lg), None
        S = self.solver(prob.kind, N, risk, prob.relevance, warm, 1)
        thetas, lams, success = [], [], []
        for x0 in starts:
            args = {"x0": x0, "p": pv, **kw}
            if warm:
                args["lam_g0"] = lam0
            out = S(**args)
            thetas.append(np.asarray(out["x"]).ravel())
            lams.append(np.asarray(out["lam_g"]).ravel())
            success.append(bool(S.stats()["success"]))
        return thetas, lams, success

    def solve(self, prob: NpProblem, starts: np.ndarray, lam0: np.ndarray | None = None) -> InnerResult:
        """Solve ``prob`` from each row of ``starts [K, N]``; ``lam0 [N]`` (IPOPT's multipliers of a previous
        solve) turns on IPOPT's warm start for every start."""
        starts = np.atleast_2d(np.asarray(starts, dtype=float))
        thetas, lams, success = self._run(prob, starts, lam0, SMOOTHING[0])
        best = pick_best(prob, thetas, self.viol_tol, 0, lams, success)
        for delta in SMOOTHING[1:]:
            if kink_distance(prob, best.theta) >= 100 * delta:
                break
            th2, lam2, ok2 = self._run(prob, best.theta[None], best.lam, delta)
            best = pick_best(prob, [best.theta, th2[0]], self.viol_tol, 0, [best.lam, lam2[0]],
                             [best.converged, True if ok2 is None else ok2[0]])
        return best


def kink_distance(prob: NpProblem, theta: np.ndarray) -> float:
    """Distance of the payoff norms' arguments from 0 at ``theta`` (where the smoothing matters)."""
    X = prob.positions(theta)
    if prob.kind == "deceptive":
        xh = prob.pursuit_path(theta)[-1]
        return min(float(np.hypot(*(xh - X[-1]))), float(np.hypot(*(xh - prob.w_end))))
    return float(np.hypot(*(X[-1] - prob.target)))
