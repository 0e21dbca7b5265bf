"""Algorithm 1 (Gauss-Seidel) compiled for the CPU with numba: a whole batch of decisions in one call.

The same loop as :func:`learngame.experts.torch_backend.gauss_seidel.solve_game` -- first-sweep starts (warm plan, fans,
zig-zag; ``cold_fans``), later-sweep side starts, warm multipliers and penalties between sweeps, the
convergence and 2-cycle tests, the game's value of every visited iterate and the best-iterate answer --
with the inner solves of :func:`learngame.experts.numba_backend.kernels.multistart`. Batched like the torch version
(each sweep solves every still-active decision), so the two agree decision by decision (tested); what it
removes is the per-sweep Python: at batch 1 a decision costs a fraction of a millisecond.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from learngame.experts import spec
from learngame.experts.numba_backend import kernels as cpu_kernels
from learngame.experts.numba_backend.kernels import EVADER, PURSUER, MultiOut, _capture, _relevance, multistart
from learngame.experts.spec import LEAN_CLEARANCE


class GameParams(NamedTuple):
    """The Gauss-Seidel loop's settings (``gauss_seidel.GSOptions``) as :func:`solve_game` reads them."""

    n_starts: int
    scatter: np.ndarray
    """``[K, N]`` offsets of the pursuer's scattered starts (``spec.scatter_offsets``; ``K = 0``: none)."""
    tol: float
    max_sweeps: int
    cold_always: bool
    select_last: bool
    tie_tol: float


class GameOut(NamedTuple):
    """:func:`solve_game`'s results per decision."""

    theta_p: np.ndarray
    theta_e: np.ndarray
    conv: np.ndarray
    sweeps: np.ndarray
    cyc: np.ndarray
    best: np.ndarray
    value: np.ndarray
    feas: np.ndarray
    stal: np.ndarray
    capped: np.ndarray
    kkt: np.ndarray
    tied: np.ndarray


def game_out(B: int, N: int) -> GameOut:
    """Zeroed :class:`GameOut` arrays for ``B`` decisions of ``N`` steps."""
    i, b = np.int64, np.bool_
    return GameOut(np.zeros((B, N)), np.zeros((B, N)), np.zeros(B, b), np.zeros(B, i), np.zeros(B, b), np.zeros(B, i),
                   np.zeros(B), np.zeros(B, b), np.zeros(B, b), np.zeros(B, i), np.zeros(B, b), np.zeros(B, b))


cpu_kernels.drop_stale_cache(__file__, (cpu_kernels.__file__, spec.__file__))


@njit(cache=True, error_model="numpy")
def _fan(base, K, spread, N, out, k0):
    """``gauss_seidel.fan_starts`` of one row into ``out[k0:k0+K]``."""
    h = K // 2
    for k in range(K):
        if k == 0:
            off = 0.0
        else:
            i = (k - 1) // 2
            if h == 1:
                v = spread
            else:
                lo = spread / h
                v = lo + (spread - lo) * i / (h - 1)
            off = v if (k - 1) % 2 == 0 else -v
        for j in range(N):
            out[k0 + k, j] = base + off + 0.01 * math.sin(1.7 * j + 0.3)


@njit(cache=True, error_model="numpy")
def _zig(x0, target, step, N, out, k):
    dx, dy = target[0] - x0[0], target[1] - x0[1]
    dist = math.sqrt(dx * dx + dy * dy)
    delta = math.acos(min(dist / (N * step), 1.0))
    base = math.atan2(dy, dx)
    for j in range(N):
        out[k, j] = base + (delta if j % 2 == 0 else -delta)


@njit(cache=True, error_model="numpy")
def _end(x0, th, a):
    px, py = x0[0], x0[1]
    for j in range(th.shape[0]):
        px += a * math.cos(th[j])
        py += a * math.sin(th[j])
    return px, py


@njit(cache=True, error_model="numpy")
def _clearance(x0, th, a, w, r2):
    px, py = x0[0], x0[1]
    m = np.inf
    for j in range(th.shape[0]):
        px += a * math.cos(th[j])
        py += a * math.sin(th[j])
        m = min(m, math.sqrt((px - w[j, 0]) ** 2 + (py - w[j, 1]) ** 2))
    return m - math.sqrt(r2)


@njit(cache=True, error_model="numpy")
def _seq_change(t1, t2, s):
    acc = 0.0
    for j in range(t1.shape[0]):
        acc += (math.cos(t1[j]) - math.cos(t2[j])) ** 2 + (math.sin(t1[j]) - math.sin(t2[j])) ** 2
    return s * math.sqrt(acc)


@njit(cache=True, error_model="numpy")
def _solve(kind, risk, rid, rows, D, starts, mask, lam, mu, sp):
    """``multistart`` for a pursuer/evader problem ``D`` (the E_d-only fields are zeros). Returns its out arrays."""
    M, K, N = starts.shape
    o = MultiOut(np.zeros((M, N)), np.zeros((M, N)), np.zeros(M), np.zeros(M), np.zeros(M), np.zeros(M, np.int64),
                 np.zeros(M, np.bool_), np.zeros(M, np.bool_), np.zeros(M, np.int64), np.zeros(M, np.int64),
                 np.zeros(M, np.bool_))
    multistart(kind, risk, rid, rows, D, starts, mask, lam, mu, sp, o)
    return o.theta, o.lam, o.mu, o.viol, o.conv, o.stall, o.capped


@njit(cache=True, error_model="numpy")
def _plan(x0, th, a, out):
    """Positions of the plan ``th`` from ``x0`` into ``out [N, 2]``."""
    px, py = x0[0], x0[1]
    for j in range(th.shape[0]):
        px += a * math.cos(th[j])
        py += a * math.sin(th[j])
        out[j, 0], out[j, 1] = px, py


@njit(cache=True, error_model="numpy")
def _payoff(xp, thp, ap, xe, the, ae, cap, Xp, Xe):
    """The exact RHC payoff of two plans (``gauss_seidel.payoff``): endpoint distance, or the capture payoff where
    ``cap[2] > 0``; ``Xp, Xe`` scratch ``[N, 2]``."""
    if cap[2] > 0.0:
        _plan(xp, thp, ap, Xp)
        _plan(xe, the, ae, Xe)
        return _capture(Xp, Xe, cap, 0.0)
    px, py = _end(xp, thp, ap)
    ex, ey = _end(xe, the, ae)
    gx, gy = px - ex, py - ey
    return math.sqrt(gx * gx + gy * gy)


@njit(cache=True, error_model="numpy")
def solve_game(pursuer_deciding, risk, rid, Dp, De, up, ue, warm_p, has_wp, warm_e, gp, sp, out):
    """Algorithm 1 for ``B`` decisions (see the module docstring): the pursuer's and the evader's problems
    ``Dp, De`` (:class:`~learngame.experts.numba_backend.kernels.Data`; their ``tgt`` and ``path`` are overwritten with the
    opponent's plans sweep by sweep), ``up, ue`` the players' speeds; ``warm_p/warm_e [B, N]`` (NaN rows: none;
    ``has_wp`` False: no pursuer warm slot at all); ``gp``: :class:`GameParams`, ``sp``: the inner solver's
    ``cpu_kernels.SolverParams``; results in ``out`` (:class:`GameOut`)."""
    n_starts, scatter, tol, max_sweeps, viol_tol = gp.n_starts, gp.scatter, gp.tol, gp.max_sweeps, sp.viol_tol
    cold_always, select_last, tie_tol = gp.cold_always, gp.select_last, gp.tie_tol
    xp, ap, wp, r2p, Pp, r_o = Dp.x0, Dp.a, Dp.w, Dp.r2, Dp.P, Dp.r_o
    xe, ae, we, r2e = De.x0, De.a, De.w, De.r2
    tgt_p, tgt_e, path_p, path_e = Dp.tgt, De.tgt, Dp.path, De.path
    B, N = xp.shape[0], wp.shape[1]
    # non-literal kind / risk: numba compiles a callee once per distinct CONSTANT argument (Literal types), which
    # multiplied the first compile of the whole solver tree; np.int64 / np.bool_ values give one specialisation
    k_p, k_e, no_risk = np.int64(PURSUER), np.int64(EVADER), np.bool_(False)
    S = max_sweeps + 1
    Xa, Xb = np.empty((N, 2)), np.empty((N, 2))
    th_p = np.zeros((B, N))
    th_e = np.empty((B, N))
    wpv = np.empty((B, N))
    ok_p = np.zeros(B, np.bool_)
    ok_e = np.zeros(B, np.bool_)
    for b in range(B):
        flee = math.atan2(xe[b, 1] - xp[b, 1], xe[b, 0] - xp[b, 0])
        ok_e[b] = not np.isnan(warm_e[b]).any()
        ok_p[b] = has_wp and not np.isnan(warm_p[b]).any()
        for j in range(N):
            th_e[b, j] = warm_e[b, j] if ok_e[b] else flee
            wpv[b, j] = warm_p[b, j] if ok_p[b] else flee
    lam_p, lam_e = np.zeros((B, N)), np.zeros((B, N))
    mu_p, mu_e = np.zeros(B), np.zeros(B)
    prev2_p, prev2_e = th_p.copy(), th_e.copy()
    Hp, He = np.zeros((B, S, N)), np.zeros((B, S, N))
    Hs = np.full((B, S), np.inf)
    Hv = np.full((B, S), np.inf)
    Hk = np.zeros((B, S), np.bool_)
    Hst = np.zeros((B, S), np.bool_)
    ev_v, ev_k, ev_s = np.zeros(B), np.zeros(B, np.bool_), np.zeros(B, np.bool_)
    conv = np.zeros(B, np.bool_)
    cyc = np.zeros(B, np.bool_)
    sweeps = np.zeros(B, np.int64)
    capped = np.zeros(B, np.int64)
    active = np.ones(B, np.bool_)
    for j in range(1, max_sweeps + 1):
        rows = np.nonzero(active)[0]
        M = rows.shape[0]
        if M == 0:
            break
        old_p, old_e = np.empty((M, N)), np.empty((M, N))
        for i in range(M):
            b = rows[i]
            old_p[i], old_e[i] = th_p[b], th_e[b]
            tgt_p[b, 0], tgt_p[b, 1] = _end(xe[b], th_e[b], ae[b])
            if Dp.cap[b, 2] > 0.0:
                _plan(xe[b], th_e[b], ae[b], path_p[b])
        # --- pursuer's argmin given [v]_{j-1}
        if j == 1:
            Ks = scatter.shape[0] if risk else 0
            K0 = n_starts + (2 if has_wp else 1)
            K = K0 + Ks
            st = np.empty((M, K, N))
            mk = np.ones((M, K), np.bool_)
            every = np.ones((M, K), np.bool_)
            for i in range(M):
                b = rows[i]
                base = math.atan2(tgt_p[b, 1] - xp[b, 1], tgt_p[b, 0] - xp[b, 0])
                if has_wp:
                    st[i, 0] = wpv[b]
                    _zig(xp[b], tgt_p[b], ap[b], N, st[i], 1)
                    _fan(base, n_starts, math.pi / 2, N, st[i], 2)
                else:
                    _fan(base, n_starts, math.pi / 2, N, st[i], 0)
                    _zig(xp[b], tgt_p[b], ap[b], N, st[i], n_starts)
                if Ks:  # the scattered starts where the risk is on near the obstacle (gauss_seidel.risk_near)
                    near = _risk_near(xp[b], ap[b] * N, wp[b], r2p[b], Pp[b])
                    for k in range(Ks):
                        every[i, K0 + k] = near
                        for jj in range(N):
                            st[i, K0 + k, jj] = base + scatter[k, jj]
                for k in range(K):
                    mk[i, k] = every[i, k]
                if has_wp and not cold_always:
                    fan = (not ok_p[b]) or _clearance(xp[b], wpv[b], ap[b], wp[b], r2p[b]) < LEAN_CLEARANCE
                    for k in range(2, K):
                        mk[i, k] = every[i, k] and fan
            r_th, r_lam, r_mu, r_v, r_cv, r_st, r_cp = _solve(
                k_p, risk, rid, rows, Dp, st, mk, np.zeros((M, N)), np.zeros(M), sp)
            if has_wp and not cold_always:
                _poor(k_p, risk, rid, rows, Dp, st, mk, every, sp, r_th,
                      r_lam, r_mu, r_v, r_cv, r_st, r_cp)
        else:
            st, mk = _side(old_p, lam_p, rows, xp, tgt_p, math.pi / 4)
            lm0, mu0 = _take(lam_p, mu_p, rows)
            r_th, r_lam, r_mu, r_v, r_cv, r_st, r_cp = _solve(
                k_p, risk, rid, rows, Dp, st, mk, lm0, mu0, sp)
        # --- evader's argmax given [u]_j
        for i in range(M):
            b = rows[i]
            tgt_e[b, 0], tgt_e[b, 1] = _end(xp[b], r_th[i], ap[b])
            if De.cap[b, 2] > 0.0:
                _plan(xp[b], r_th[i], ap[b], path_e[b])
        if j == 1:
            K = n_starts + 1
            st = np.empty((M, K, N))
            mk = np.ones((M, K), np.bool_)
            for i in range(M):
                b = rows[i]
                base = math.atan2(xe[b, 1] - tgt_e[b, 1], xe[b, 0] - tgt_e[b, 0])
                st[i, 0] = old_e[i]
                _fan(base, n_starts, 2 * math.pi / 3, N, st[i], 1)
                if not cold_always:
                    fan = (not ok_e[b]) or _clearance(xe[b], old_e[i], ae[b], we[b], r2e[b]) < LEAN_CLEARANCE
                    for k in range(1, K):
                        mk[i, k] = fan
            e_th, e_lam, e_mu, e_v, e_cv, e_st, e_cp = _solve(
                k_e, no_risk, rid, rows, De, st, mk, np.zeros((M, N)), np.zeros(M), sp)
            if not cold_always:
                _poor(k_e, no_risk, rid, rows, De, st, mk, np.ones((M, K), np.bool_), sp, e_th, e_lam, e_mu, e_v, e_cv, e_st, e_cp)
        else:
            st, mk = _side(old_e, lam_e, rows, tgt_e, xe, math.pi / 3)
            lm0, mu0 = _take(lam_e, mu_e, rows)
            e_th, e_lam, e_mu, e_v, e_cv, e_st, e_cp = _solve(
                k_e, no_risk, rid, rows, De, st, mk, lm0, mu0, sp)
        # --- values, history, convergence
        for i in range(M):
            b = rows[i]
            if pursuer_deciding:
                val = _payoff(xp[b], r_th[i], ap[b], xe[b], e_th[i], ae[b], Dp.cap[b], Xa, Xb) + \
                    _risk(xp[b], r_th[i], ap[b], wp[b], Pp[b], r_o[b], rid, risk)
                _put(Hp, He, Hs, Hv, Hk, Hst, b, j, r_th[i], e_th[i], val, r_v[i], r_cv[i], r_st[i])
            elif j >= 2:
                val = _payoff(xp[b], r_th[i], ap[b], xe[b], old_e[i], ae[b], Dp.cap[b], Xa, Xb)
                _put(Hp, He, Hs, Hv, Hk, Hst, b, j - 1, r_th[i], old_e[i], -val, ev_v[b], ev_k[b], ev_s[b])
            ev_v[b], ev_k[b], ev_s[b] = e_v[i], e_cv[i], e_st[i]
            lam_p[b], lam_e[b] = r_lam[i], e_lam[i]
            mu_p[b], mu_e[b] = r_mu[i], e_mu[i]
            c = False
            if j >= 2:
                c = _seq_change(r_th[i], old_p[i], up[b]) <= tol and _seq_change(e_th[i], old_e[i], ue[b]) <= tol
            y = False
            if j >= 3:
                y = (not c) and _seq_change(r_th[i], prev2_p[b], up[b]) <= tol and \
                    _seq_change(e_th[i], prev2_e[b], ue[b]) <= tol
            prev2_p[b], prev2_e[b] = old_p[i], old_e[i]
            cyc[b] = y
            th_p[b], th_e[b] = r_th[i], e_th[i]
            sweeps[b] = j
            capped[b] += r_cp[i] + e_cp[i]
            conv[b] = c
            active[b] = not (c or y)
    if not pursuer_deciding:
        todo = np.nonzero(~conv)[0]
        th_pn = th_p.copy()
        if todo.shape[0] > 0:
            for i in range(todo.shape[0]):
                b = todo[i]
                tgt_p[b, 0], tgt_p[b, 1] = _end(xe[b], th_e[b], ae[b])
                if Dp.cap[b, 2] > 0.0:
                    _plan(xe[b], th_e[b], ae[b], path_p[b])
            old = np.empty((todo.shape[0], N))
            for i in range(todo.shape[0]):
                old[i] = th_p[todo[i]]
            st, mk = _side(old, lam_p, todo, xp, tgt_p, math.pi / 4)
            lm0, mu0 = _take(lam_p, mu_p, todo)
            n_th, _, _, _, _, _, n_cp = _solve(k_p, no_risk, rid, todo, Dp, st, mk, lm0, mu0, sp)
            for i in range(todo.shape[0]):
                th_pn[todo[i]] = n_th[i]
                capped[todo[i]] += n_cp[i]
        for b in range(B):
            val = _payoff(xp[b], th_pn[b], ap[b], xe[b], th_e[b], ae[b], Dp.cap[b], Xa, Xb)
            _put(Hp, He, Hs, Hv, Hk, Hst, b, sweeps[b], th_pn[b], th_e[b], -val, ev_v[b], ev_k[b], ev_s[b])
    for b in range(B):
        tied = False
        if select_last:
            best = sweeps[b]
        else:
            any_f = False
            kmin = np.inf
            for s in range(S):
                if Hv[b, s] <= viol_tol and math.isfinite(Hs[b, s]):
                    any_f = True
                    kmin = min(kmin, Hs[b, s])
            best, key = 0, np.inf
            for s in range(S - 1, -1, -1):  # later sweeps win ties
                if any_f:
                    k = np.inf
                    if Hv[b, s] <= viol_tol and math.isfinite(Hs[b, s]):
                        k = Hs[b, s]
                        if tie_tol > 0.0:  # equal values: the running-gap key (gauss_seidel._History.best)
                            k = np.inf
                            if Hs[b, s] <= kmin + tie_tol * (1.0 + abs(kmin)):
                                k = _running_gap(xp[b], Hp[b, s], ap[b], xe[b], He[b, s], ae[b])
                                k = k if pursuer_deciding else -k
                else:
                    k = Hv[b, s] if math.isfinite(Hs[b, s]) else np.inf
                if k < key:
                    key, best = k, s
            if any_f and tie_tol > 0.0:  # the slot by value alone (later sweeps win exact ties)
                by_value, kv = 0, np.inf
                for s in range(S - 1, -1, -1):
                    if Hv[b, s] <= viol_tol and math.isfinite(Hs[b, s]) and Hs[b, s] < kv:
                        kv, by_value = Hs[b, s], s
                tied = by_value != best
        out.theta_p[b], out.theta_e[b] = Hp[b, best], He[b, best]
        out.best[b] = best
        out.value[b] = Hs[b, best] if pursuer_deciding else -Hs[b, best]
        out.feas[b] = Hv[b, best] <= viol_tol and math.isfinite(Hs[b, best])
        out.stal[b], out.kkt[b] = Hst[b, best], Hk[b, best]
        out.conv[b], out.sweeps[b], out.cyc[b], out.capped[b], out.tied[b] = conv[b], sweeps[b], cyc[b], capped[b], tied


@njit(cache=True, error_model="numpy")
def _running_gap(xp, thp, ap, xe, the, ae):
    """Mean distance between the two plans over the horizon (``gauss_seidel._running_gap``)."""
    px, py, ex, ey = xp[0], xp[1], xe[0], xe[1]
    acc = 0.0
    N = thp.shape[0]
    for j in range(N):
        px += ap * math.cos(thp[j])
        py += ap * math.sin(thp[j])
        ex += ae * math.cos(the[j])
        ey += ae * math.sin(the[j])
        acc += math.sqrt((px - ex) ** 2 + (py - ey) ** 2)
    return acc / N


@njit(cache=True, error_model="numpy")
def _put(Hp, He, Hs, Hv, Hk, Hst, b, s, thp, the, val, viol, kkt, stal):
    Hp[b, s], He[b, s] = thp, the
    Hs[b, s], Hv[b, s], Hk[b, s], Hst[b, s] = val, viol, kkt, stal


@njit(cache=True, error_model="numpy")
def _take(lam, mu, rows):
    M, N = rows.shape[0], lam.shape[1]
    lm, m_ = np.empty((M, N)), np.empty(M)
    for i in range(M):
        lm[i] = lam[rows[i]]
        m_[i] = mu[rows[i]]
    return lm, m_


@njit(cache=True, error_model="numpy")
def _side(old, lam, rows, frm, to, spread):
    """Later-sweep starts: the warm plan, plus a 3-fan around the heading ``frm -> to`` where it leans on the
    obstacle (an active multiplier): ``gauss_seidel._side_starts``."""
    M, N = old.shape
    st = np.empty((M, 4, N))
    mk = np.ones((M, 4), np.bool_)
    for i in range(M):
        b = rows[i]
        st[i, 0] = old[i]
        base = math.atan2(to[b, 1] - frm[b, 1], to[b, 0] - frm[b, 0])
        _fan(base, 3, spread, N, st[i], 1)
        leans = False
        for j in range(N):
            if lam[b, j] > 0:
                leans = True
        for k in range(1, 4):
            mk[i, k] = leans
    return st, mk


@njit(cache=True, error_model="numpy")
def _poor(kind, risk, rid, rows, D, st, mk, every, sp, th, lam, mu, viol,
          conv, stal, capped):
    """Re-solve with every start (``every``: the starts there are) the rows whose reduced first-sweep start set
    ended poorly (in place)."""
    M = rows.shape[0]
    sel = np.zeros(M, np.bool_)
    n = 0
    for i in range(M):
        reduced = False
        for k in range(mk.shape[1]):
            if mk[i, k] != every[i, k]:
                reduced = True
        if reduced and (viol[i] > sp.viol_tol or not conv[i]):
            sel[i] = True
            n += 1
    if n == 0:
        return
    idx = np.nonzero(sel)[0]
    K, N = st.shape[1], st.shape[2]
    st2 = np.empty((n, K, N))
    mk2 = np.empty((n, K), np.bool_)
    rows2 = np.empty(n, np.int64)
    for i in range(n):
        st2[i] = st[idx[i]]
        mk2[i] = every[idx[i]]
        rows2[i] = rows[idx[i]]
    r_th, r_lam, r_mu, r_v, r_cv, r_st, r_cp = _solve(kind, risk, rid, rows2, D, st2, mk2, np.zeros((n, N)),
                                                      np.zeros(n), sp)
    for i in range(n):
        k = idx[i]
        th[k], lam[k], mu[k], viol[k], conv[k], stal[k] = r_th[i], r_lam[i], r_mu[i], r_v[i], r_cv[i], r_st[i]
        capped[k] += r_cp[i]


@njit(cache=True, error_model="numpy")
def _risk_near(x0, reach, w, r2, P):
    """``gauss_seidel.risk_near`` for one row: risk on (``P != 0``) and the obstacle's circle within ``reach``."""
    on = False
    for j in range(P.shape[0]):
        for u in range(2):
            for v in range(2):
                if P[j, u, v] != 0.0:
                    on = True
    if not on:
        return False
    m = np.inf
    for j in range(w.shape[0]):
        m = min(m, math.sqrt((x0[0] - w[j, 0]) ** 2 + (x0[1] - w[j, 1]) ** 2))
    return m - math.sqrt(r2) < reach


@njit(cache=True, error_model="numpy")
def _risk(x0, th, a, w, P, r_o, rid, risk):
    """The pursuer's exact RCS risk of plan ``th`` (``cpu_kernels._value`` minus the payoff)."""
    if not risk:
        return 0.0
    px, py = x0[0], x0[1]
    ro2 = r_o * r_o
    acc = 0.0
    for j in range(th.shape[0]):
        px += a * math.cos(th[j])
        py += a * math.sin(th[j])
        d0, d1 = px - w[j, 0], py - w[j, 1]
        q = d0 * (P[j, 0, 0] * d0 + P[j, 0, 1] * d1) + d1 * (P[j, 1, 0] * d0 + P[j, 1, 1] * d1)
        g0, _, _ = _relevance(ro2 - d0 * d0 - d1 * d1, rid)
        acc += g0 * g0 * q
    return acc
