"""Whole RHC decisions, serially, in numpy: Algorithm 1 (Gauss-Seidel) for Pursuer_Game / Evader_Game and
E_d's single optimisation, with any inner solver (:class:`~benchmarks.peers.numpy_slsqp.SlsqpInner`,
:class:`~benchmarks.peers.casadi_ipopt.IpoptInner`).

A faithful copy of ``learngame.experts.torch_backend.gauss_seidel`` for one decision: the same problems (nominal
obstacle in Pursuer_Game, the TRUE one for the evader's own argmax in Evader_Game, her model of his argmin
without risk), the same starts (warm start + fans + zig-zag at the first sweep, the previous plan after),
the same first-sweep rule for warm decisions (the fans only for a cold decision, a warm plan passing the
obstacle within 0.25, or a warm solve that ends infeasible or unconverged), the same later-sweep starts
(the previous plan, plus three on both sides where it leans on the obstacle), the
same stopping test (Frobenius norm of both velocity-sequence changes <= tol from sweep 2, a 2-cycle stops
unconverged, ``max_sweeps`` cap), the same answer (the best visited iterate by the game's own value: the
pursuer's ``J(u_j, v_j) + R(u_j)``, the evader's ``J(BR_P(v_j), v_j)``; values within ``tie_tol`` tie and go
to the pair closer on average over the horizon, farther for the evader) and the same reporting (exact
objective of the deciding player, violation against ``r_o^2``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learngame.experts.spec import LEAN_CLEARANCE

from .np_problems import (
    PeerOptions,
    deceptive_problem,
    deceptive_starts,
    evader_problem,
    fan_starts,
    heading,
    plan_positions,
    pursuer_problem,
    risk_near,
    scatter_starts,
    velocity_change,
    zigzag_start,
)


@dataclass
class Decision:
    """One decision: both players' plans and the deciding player's diagnostics."""

    theta_p: np.ndarray
    theta_e: np.ndarray
    converged: bool
    sweeps: int
    cycled: bool
    feasible: bool
    violation: float
    """Largest violation of the deciding player's plan against ``r_o^2`` (its own model of the world)."""
    objective: float
    """Deciding player's exact objective at the returned plans (``J + R``, ``J`` or ``alpha_o J + alpha_d D``)."""
    lookahead_p: np.ndarray
    lookahead_e: np.ndarray


def _valid(warm: np.ndarray | None) -> bool:
    return warm is not None and not np.isnan(warm).any()


def _own_violation(X: np.ndarray, w: np.ndarray, r_o: float) -> float:
    d = X - w
    return max(0.0, float((r_o * r_o - (d * d).sum(1)).max()))


def game_decision(info: dict, opts: PeerOptions, deciding: str, inner, warm_p: np.ndarray | None = None,
                  warm_e: np.ndarray | None = None) -> Decision:
    """Algorithm 1 for one row ``info`` (numpy values): ``deciding = "pursuer"`` (Pursuer_Game, P_o/P_r) or
    ``"evader"`` (Evader_Game, E_o). ``warm_p`` given (even all-NaN) adds one start, as in the expert."""
    N = opts.N
    x_p, x_e = info["x_p"], info["x_e"]
    u_c, v_c, dt = float(info["u_c"]), float(info["v_c"]), float(info["dt"])
    flee = heading(x_p, x_e)
    th_e = warm_e.copy() if _valid(warm_e) else np.full(N, flee)
    wp = None
    if warm_p is not None:
        wp = warm_p.copy() if _valid(warm_p) else np.full(N, flee)
    base_p = pursuer_problem(info, np.zeros(2), opts, with_risk=deciding == "pursuer")
    base_e = evader_problem(info, np.zeros(2), opts, true_world=deciding == "evader")
    th_p = np.zeros(N)
    prev2_p, prev2_e = th_p.copy(), th_e.copy()
    lam_p = lam_e = None
    converged = cycled = False
    sweeps = 0
    visited: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # (score to minimise, violation, u, v)
    last_e = None

    def leans_active(prob, th: np.ndarray, lam: np.ndarray | None) -> bool:
        """An active sample constraint: a positive multiplier (IPOPT) or, for SLSQP, which returns none, a
        sample on the constraint boundary."""
        if lam is not None:
            return bool((lam > 0).any())
        d = prob.positions(th) - prob.w
        return bool(((d * d).sum(1) - prob.r2).min() < 1e-6)

    def side_starts(prob, th: np.ndarray, lam: np.ndarray | None, base: float, spread: float) -> np.ndarray:
        if leans_active(prob, th, lam):
            return np.vstack([th[None], fan_starts(base, 3, spread, N)])
        return th[None]

    def first_solve(prob, fixed: np.ndarray, fan: np.ndarray, warm_ok: bool):
        """The expert's first-sweep rule (``GSOptions.cold_fans = auto``): the fans only for a cold decision,
        a warm plan that passes the obstacle within LEAN_CLEARANCE, or a warm solve that ends poorly."""
        d = prob.positions(fixed[0]) - prob.w
        clear = float(np.sqrt((d * d).sum(1)).min() - np.sqrt(prob.r2))
        if not warm_ok or clear < LEAN_CLEARANCE:
            return inner.solve(prob, np.vstack([fixed, fan]))
        r = inner.solve(prob, fixed)
        if not r.feasible or not r.converged:
            r = inner.solve(prob, np.vstack([fixed, fan]))
        return r

    for j in range(1, opts.max_sweeps + 1):
        xe_end = plan_positions(x_e, th_e, v_c, dt)[-1]
        pp = base_p.with_target(xe_end)
        if j == 1:
            fan = fan_starts(heading(x_p, xe_end), opts.n_starts, math.pi / 2, N)
            sc = np.zeros((0, N))
            if deciding == "pursuer" and opts.risk_starts and risk_near(pp):  # the scattered starts, with the fans
                sc = scatter_starts(heading(x_p, xe_end), opts.risk_starts, N)
            zig = zigzag_start(x_p, xe_end, u_c * dt, N)
            if wp is None:
                rp = inner.solve(pp, np.vstack([fan, zig, sc]))
            else:
                rp = first_solve(pp, np.vstack([wp[None], zig]), np.vstack([fan, sc]), _valid(warm_p))
        else:
            rp = inner.solve(pp, side_starts(pp, th_p, lam_p, heading(x_p, xe_end), math.pi / 4), lam_p)
        xp_end = plan_positions(x_p, rp.theta, u_c, dt)[-1]
        pe = base_e.with_target(xp_end)
        if j == 1:
            re = first_solve(pe, th_e[None], fan_starts(heading(xp_end, x_e), opts.n_starts, 2 * math.pi / 3, N),
                             _valid(warm_e))
        else:
            re = inner.solve(pe, side_starts(pe, th_e, lam_e, heading(xp_end, x_e), math.pi / 3), lam_e)
        if deciding == "pursuer":
            xe_new = plan_positions(x_e, re.theta, v_c, dt)[-1]
            val = pursuer_problem(info, xe_new, opts, with_risk=True).objective(rp.theta)
            visited.append((val, _own_violation(plan_positions(x_p, rp.theta, u_c, dt), base_p.w, float(info["r_o"])),
                            rp.theta, re.theta))
        elif last_e is not None:  # v_{j-1} valued against u_j = BR_P(v_{j-1})
            visited.append((-float(np.linalg.norm(xp_end - xe_end)), last_e, rp.theta, th_e))
        if deciding == "evader":
            last_e = _own_violation(plan_positions(x_e, re.theta, v_c, dt), base_e.w, float(info["r_o"]))
        lam_p, lam_e = rp.lam, re.lam
        conv = j >= 2 and velocity_change(rp.theta, th_p, u_c) <= opts.tol and velocity_change(re.theta, th_e, v_c) <= opts.tol
        cyc = (j >= 3 and not conv and velocity_change(rp.theta, prev2_p, u_c) <= opts.tol
               and velocity_change(re.theta, prev2_e, v_c) <= opts.tol)
        prev2_p, prev2_e = th_p, th_e
        th_p, th_e = rp.theta, re.theta
        sweeps, converged, cycled = j, conv, cyc
        if conv or cyc:
            break
    if deciding == "evader":  # the last v: BR_P(v_J) = u_J at a fixed point, else one more pursuer solve
        th_pn = th_p
        if not converged:
            xe_end = plan_positions(x_e, th_e, v_c, dt)[-1]
            pq = base_p.with_target(xe_end)
            th_pn = inner.solve(pq, side_starts(pq, th_p, lam_p, heading(x_p, xe_end), math.pi / 4), lam_p).theta
        gap = plan_positions(x_p, th_pn, u_c, dt)[-1] - plan_positions(x_e, th_e, v_c, dt)[-1]
        visited.append((-float(np.linalg.norm(gap)), last_e, th_pn, th_e))
    feas = [v[1] <= opts.viol_tol for v in visited]
    cand = [i for i in range(len(visited)) if feas[i]] or list(range(len(visited)))
    if any(feas) and opts.tie_tol > 0:  # equal values: the running-gap key (gauss_seidel._History.best)
        low = min(visited[i][0] for i in cand)
        cand = [i for i in cand if visited[i][0] <= low + opts.tie_tol * (1.0 + abs(low))]
        sign = 1.0 if deciding == "pursuer" else -1.0

        def key(i):
            d = plan_positions(x_p, visited[i][2], u_c, dt) - plan_positions(x_e, visited[i][3], v_c, dt)
            return sign * float(np.sqrt((d * d).sum(1)).mean()), -i
    else:
        key = (lambda i: (visited[i][0], -i)) if any(feas) else (lambda i: (visited[i][1], -i))
    best = min(cand, key=key)
    th_p, th_e = visited[best][2], visited[best][3]
    X_p = plan_positions(x_p, th_p, u_c, dt)
    X_e = plan_positions(x_e, th_e, v_c, dt)
    r_o = float(info["r_o"])
    if deciding == "pursuer":
        obj = pursuer_problem(info, X_e[-1], opts, with_risk=True).objective(th_p)
        viol = _own_violation(X_p, base_p.w, r_o)
    else:
        obj = evader_problem(info, X_p[-1], opts, true_world=True).objective(th_e)
        viol = _own_violation(X_e, base_e.w, r_o)
    return Decision(th_p, th_e, converged, sweeps, cycled, viol <= opts.viol_tol, viol, obj, X_p, X_e)


def deceptive_decision(info: dict, opts: PeerOptions, alpha_o: float, alpha_d: float, inner,
                       warm_e: np.ndarray | None = None) -> Decision:
    """E_d for one row: one multi-start optimisation against pure pursuit (``opts.n_starts``: E_d's fan)."""
    N = opts.N
    prob = deceptive_problem(info, opts, alpha_o, alpha_d)
    x_p, x_e = info["x_p"], info["x_e"]
    flee = heading(x_p, x_e)
    st = deceptive_starts(flee, heading(x_e, prob.w_end), opts.n_starts, N)
    if warm_e is not None:
        st = np.vstack([(warm_e if _valid(warm_e) else np.full(N, flee))[None], st])
    r = inner.solve(prob, st)
    viol = _own_violation(prob.positions(r.theta), prob.w, float(info["r_o"]))
    return Decision(np.zeros(N), r.theta, r.converged, 1, False, r.feasible and viol <= opts.viol_tol, viol,
                    prob.objective(r.theta), prob.pursuit_path(r.theta), prob.positions(r.theta).copy())
