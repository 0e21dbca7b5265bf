"""The shield's projection compiled for the CPU with numba: one row at a time, no per-op dispatch.

At batch 1 the torch version (:func:`learngame.shield.geometry.project_heading`) is ~60 tensor ops, each of
which costs microseconds of dispatch on a CPU; a shield is meant to add little to a learned decision. This
is the SAME computation as scalar loops (model obstacle ``x_w0 + rho_m (t + i dt)`` as in
:func:`learngame.game.dynamics.obstacle_position`, positions ``x + i dt c h``, the arcs, their endpoints, the
max-min candidates), compiled once per machine (``cache=True``). ``tests/shield/test_shield.py`` checks it against
the torch version (same headings to 1e-12, same status codes).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from learngame.shield.geometry import MAXMIN, PROJECT, SAFE


@njit(cache=True, error_model="numpy")
def _row(x, w0, rho, t, dt, c, r_o, h0x, h0y, margin, L, tol, edge, ax, ay, s, cx, cy, kap, nrm):
    """Heading, status and (proposal, applied) look-ahead clearances of one row (scratch arrays of size L)."""
    n0 = math.sqrt(h0x * h0x + h0y * h0y)
    n0 = max(n0, 1e-300)
    h0x, h0y = h0x / n0, h0y / n0
    R = r_o + margin
    RE = r_o + (margin + edge)  # the arcs a projection lands on (geometry.EDGE)
    safe0 = True
    clear0 = math.inf
    for i in range(L):
        tau = dt * (i + 1.0)
        tt = t + tau
        ax[i] = x[0] - (w0[0] + rho[0] * tt)
        ay[i] = x[1] - (w0[1] + rho[1] * tt)
        s[i] = c * tau
        px, py = ax[i] + s[i] * h0x, ay[i] + s[i] * h0y
        d2 = px * px + py * py
        if R * R - d2 > 0.0:
            safe0 = False
        clear0 = min(clear0, math.sqrt(d2))
        n2 = ax[i] * ax[i] + ay[i] * ay[i]
        b = (RE * RE - n2 - s[i] * s[i]) / (2.0 * s[i])
        if n2 > 0.0:
            n = math.sqrt(n2)
            cx[i], cy[i], kap[i], nrm[i] = ax[i] / n, ay[i] / n, b / n, n
        else:
            cx[i], cy[i], kap[i], nrm[i] = 0.0, 0.0, b, 0.0
    clear0 -= r_o
    if safe0:
        return h0x, h0y, SAFE, clear0, clear0
    # nearest feasible arc endpoint
    best, bx, by = -3.0, 0.0, 0.0
    for i in range(L):
        k = kap[i]
        if nrm[i] <= 0.0 or k <= -1.0 or k > 1.0 + tol:
            continue
        kc = min(max(k, -1.0), 1.0)
        root = math.sqrt(max(1.0 - kc * kc, 1e-30))
        for sign in (1.0, -1.0):
            ex = kc * cx[i] - sign * root * cy[i]
            ey = kc * cy[i] + sign * root * cx[i]
            ok = True
            for j in range(L):
                if cx[j] * ex + cy[j] * ey - kap[j] < -tol:
                    ok = False
                    break
            if ok:
                sc = ex * h0x + ey * h0y
                if sc > best:
                    best, bx, by = sc, ex, ey
    status = PROJECT
    if best == -3.0:  # empty safe set: maximise the smallest clearance
        status = MAXMIN
        bv, bx, by = _env(h0x, h0y, ax, ay, s, L), h0x, h0y
        for i in range(L):
            n = math.sqrt(ax[i] * ax[i] + ay[i] * ay[i])
            if n > 0.0:
                v = _env(ax[i] / n, ay[i] / n, ax, ay, s, L)
                if v > bv:
                    bv, bx, by = v, ax[i] / n, ay[i] / n
        for i in range(L):
            for j in range(i + 1, L):
                p_x = s[i] * ax[i] - s[j] * ax[j]
                p_y = s[i] * ay[i] - s[j] * ay[j]
                pn2 = p_x * p_x + p_y * p_y
                if pn2 <= 0.0:
                    continue
                pn = math.sqrt(pn2)
                gam = 0.5 * ((ax[j] * ax[j] + ay[j] * ay[j] + s[j] * s[j]) - (ax[i] * ax[i] + ay[i] * ay[i] + s[i] * s[i]))
                r = gam / pn
                if abs(r) > 1.0:
                    continue
                root = math.sqrt(max(1.0 - r * r, 1e-30))
                ux, uy = p_x / pn, p_y / pn
                for sign in (1.0, -1.0):
                    ex = r * ux - sign * root * uy
                    ey = r * uy + sign * root * ux
                    v = _env(ex, ey, ax, ay, s, L)
                    if v > bv:
                        bv, bx, by = v, ex, ey
    clear1 = math.inf
    for i in range(L):
        px, py = ax[i] + s[i] * bx, ay[i] + s[i] * by
        clear1 = min(clear1, math.sqrt(px * px + py * py))
    return bx, by, status, clear0, clear1 - r_o


@njit(cache=True, error_model="numpy")
def _env(hx, hy, ax, ay, s, L):
    """``min_i |a_i + s_i h|^2``."""
    m = math.inf
    for i in range(L):
        px, py = ax[i] + s[i] * hx, ay[i] + s[i] * hy
        m = min(m, px * px + py * py)
    return m


@njit(cache=True, error_model="numpy")
def shield_rows(x, w0, rho, t, dt, speed, r_o, h0, margin, L, tol, edge, heading, status, clear0, clear1, rtol=-1.0,
                reason=None, step=None):
    """Every row of a batch (float64 arrays ``[B, 2]`` / ``[B]``; outputs written in place).

    ``heading`` receives the unit heading; with ``rtol >= 0`` it receives the command ``speed * heading`` instead,
    and a proposal that is not finite or more than ``rtol`` (relative) off the speed circle gets status ``-1``
    (the referee's rule, :data:`learngame.game.referee.SPEED_RTOL`: the caller raises its error). Optional
    ``reason`` (int64: 1 where the proposal was replaced) and ``step`` (``round(t / dt)``) outputs. Returns the
    numbers of refused rows and of replaced proposals.
    """
    ax, ay, s = np.empty(L), np.empty(L), np.empty(L)
    cx, cy, kap, nrm = np.empty(L), np.empty(L), np.empty(L), np.empty(L)
    n_bad, n_replaced = 0, 0
    for b in range(x.shape[0]):
        if step is not None:
            step[b] = np.int64(np.rint(t[b] / dt[b]))
        if rtol >= 0.0:
            rel = abs((h0[b, 0] * h0[b, 0] + h0[b, 1] * h0[b, 1]) / (speed[b] * speed[b]) - 1.0)
            if not rel <= 2.0 * rtol:  # NaN fails too
                status[b] = -1
                n_bad += 1
                continue
        hx, hy, st, c0, c1 = _row(x[b], w0[b], rho[b], t[b], dt[b], speed[b], r_o[b], h0[b, 0], h0[b, 1], margin,
                                  L, tol, edge, ax, ay, s, cx, cy, kap, nrm)
        if rtol >= 0.0:
            hx, hy = hx * speed[b], hy * speed[b]
        heading[b, 0], heading[b, 1], status[b], clear0[b], clear1[b] = hx, hy, st, c0, c1
        if st != SAFE:
            n_replaced += 1
        if reason is not None:
            reason[b] = 0 if st == SAFE else 1
    return n_bad, n_replaced
