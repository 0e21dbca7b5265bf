"""The inner problems of Algorithm 1 as NumPy closed forms, one instance at a time (no torch anywhere).

An independent re-implementation of :mod:`learngame.experts.problems` for the benchmark peers. Heading
variables ``theta [N]``; positions ``x^{k+i} = x^k + a sum_{j<=i} [cos theta_j, sin theta_j]`` with
``a = s dt``; sample constraints ``c_i = |x^{k+i} - w^{k+i}|^2 - r2 >= 0`` (SciPy's sign: feasible when
``>= 0``). Kinds and their EXACT (unsmoothed) objectives, in the game's own sense:

``pursuer``    minimise ``J + R``, ``J = |x_p^{k+N} - y|``, ``R = sum_i gamma(g_i)^2 d_i^T P_i d_i`` with
               ``d_i = x^{k+i} - w^{k+i}``, ``g_i = r_o^2 - |d_i|^2`` and ``P_i = K_i^T Q K_i`` where
               ``S_g^{k+i} = (K_i d_i)^T`` (eq. pe_Sg: ``K = 2t I``; eqs. Sg_speed/Sg_heading: rows
               ``2t [cos psi, sin psi]`` and ``2|rho| t [-sin psi, cos psi]``). ``Q = 0`` gives P_o.
``evader``     maximise ``J = |x_e^{k+N} - y|``.
``deceptive``  maximise ``alpha_o |x_hat^N - x_e^N| + alpha_d D``, ``D = -|x_hat^N - w_end|``, with ``x_hat``
               from pure pursuit of the evader's path (``x_hat^i = x_hat^{i-1} + b n(x_e^{i-1} - x_hat^{i-1})``,
               ``b = u_c dt``, ``n(d) = d / |d|``).

Gradients (minimised sense) and the constraint Jacobian are closed forms: position-space gradients
``G_i`` are chained to headings by ``grad_j = a c'_j . sum_{i>=j} G_i`` (``c'_j = [-sin, cos]``); E_d's by a
hand-written adjoint through the pure-pursuit recursion. ``tests/experts/test_peers.py`` checks every value
against the torch problems to 1e-12 and every derivative against finite differences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from learngame.experts.spec import GameFields, scatter_offsets

# --------------------------------------------------------------------------------------------------
# relevance functions gamma(z) = gamma_tilde(min(z, 0)) and their first derivative
# --------------------------------------------------------------------------------------------------


def _logistic(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    s = 1.0 / (1.0 + np.exp(-z))
    g = s * (1.0 - s)
    return g, g * (1.0 - 2.0 * s)


def _gaussian(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    g = np.exp(-(z * z))
    return g, -2.0 * z * g


def _hat(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # z <= 0 after the clamp: 1 - |z| = 1 + z on (-1, 0], 0 below
    inside = z > -1.0
    return np.where(inside, 1.0 + z, 0.0), np.where(inside, 1.0, 0.0)


def _cauchy(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = 1.0 + z * z
    return 1.0 / d, -2.0 * z / (d * d)


RELEVANCE = {"logistic": _logistic, "gaussian": _gaussian, "hat": _hat, "cauchy": _cauchy}
"""``gamma_tilde`` and its derivative by name (the names of ``learngame.game.sensitivity.RELEVANCE_FUNCTIONS``)."""


def relevance(g: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    """``gamma(g)`` and ``dgamma/dg``: ``gamma_tilde`` at ``min(g, 0)``, constant (zero slope) above 0."""
    z = np.minimum(g, 0.0)
    val, d1 = RELEVANCE[name](z)
    return val, np.where(g > 0.0, 0.0, d1)


# --------------------------------------------------------------------------------------------------
# problem data
# --------------------------------------------------------------------------------------------------


def horizon_times(t: float, dt: float, N: int) -> np.ndarray:
    """``t_k + i dt``, ``i = 1..N``."""
    return t + dt * np.arange(1, N + 1)


def obstacle_samples(x_w0: np.ndarray, rho: np.ndarray, t_h: np.ndarray) -> np.ndarray:
    """``x_w0 + rho t`` at the horizon times ``[N, 2]``."""
    return x_w0[None, :] + t_h[:, None] * rho[None, :]


def sample_r2(r_o: float, speed: float, rho: np.ndarray, dt: float, margin: float, viol_tol: float,
              safe_segments: bool) -> float:
    """The squared radius of the sample constraints, tightened exactly as the expert's ``_r2``."""
    r = r_o + margin
    r2 = r * r + viol_tol
    if safe_segments:
        L = (speed + math.hypot(rho[0], rho[1])) * dt
        r2 += 0.25 * L * L
    return r2


def risk_matrices(rho_bar: np.ndarray, t_h: np.ndarray, Q: np.ndarray, polar: bool) -> np.ndarray:
    """``P_i = K_i^T Q K_i`` ``[N, 2, 2]``; ``S_g = (K_i (x_p - x_w))^T`` (Cartesian or polar sensitivities)."""
    N = t_h.shape[0]
    K = np.zeros((N, 2, 2))
    if polar:
        speed = math.hypot(rho_bar[0], rho_bar[1])
        psi = math.atan2(rho_bar[1], rho_bar[0])
        c, s = math.cos(psi), math.sin(psi)
        K[:, 0, 0], K[:, 0, 1] = 2 * t_h * c, 2 * t_h * s
        K[:, 1, 0], K[:, 1, 1] = -2 * speed * t_h * s, 2 * speed * t_h * c
    else:
        K[:, 0, 0] = K[:, 1, 1] = 2 * t_h
    return np.transpose(K, (0, 2, 1)) @ Q[None] @ K


@dataclass
class NpProblem:
    """One single-player horizon problem (see the module docstring)."""

    kind: str
    x0: np.ndarray
    speed: float
    dt: float
    w: np.ndarray
    """``[N, 2]`` model obstacle centres at the samples ``k+1..k+N``."""
    r2: float
    target: np.ndarray | None = None
    P: np.ndarray | None = None
    """``[N, 2, 2]`` risk matrices; ``None`` = no risk (P_o, evader kinds)."""
    r_o: float = 0.0
    relevance: str = "logistic"
    x_p0: np.ndarray | None = None
    u_c: float = 0.0
    w_end: np.ndarray | None = None
    alpha_o: float = 0.0
    alpha_d: float = 1.0

    def __post_init__(self) -> None:
        self.a = self.speed * self.dt
        self._key: bytes | None = None

    @property
    def N(self) -> int:
        return self.w.shape[0]

    @property
    def maximise(self) -> bool:
        return self.kind != "pursuer"

    @property
    def sign(self) -> float:
        """``+1`` for the pursuer (minimised as is), ``-1`` for the maximising kinds."""
        return -1.0 if self.maximise else 1.0

    def with_target(self, target: np.ndarray) -> NpProblem:
        """The same problem against another opponent endpoint (Gauss-Seidel sweeps)."""
        out = NpProblem(**{k: getattr(self, k) for k in self.__dataclass_fields__})
        out.target = target
        return out

    # ----------------------------------------------------------------------------------------
    def _geom(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X [N,2], c [N,2], c' [N,2])`` with a one-point cache (SciPy asks for f, c, J at one x)."""
        key = theta.tobytes()
        if key != self._key:
            c = np.empty((theta.shape[0], 2))
            c[:, 0] = np.cos(theta)
            c[:, 1] = np.sin(theta)
            cp = np.empty_like(c)
            cp[:, 0] = -c[:, 1]
            cp[:, 1] = c[:, 0]
            self._X = self.x0 + self.a * np.cumsum(c, 0)
            self._c, self._cp, self._key = c, cp, key
        return self._X, self._c, self._cp

    def positions(self, theta: np.ndarray) -> np.ndarray:
        return self._geom(np.asarray(theta, dtype=float))[0]

    def _to_headings(self, GX: np.ndarray, cp: np.ndarray) -> np.ndarray:
        Grev = np.cumsum(GX[::-1], 0)[::-1]
        return self.a * (cp * Grev).sum(1)

    # ---- objective -----------------------------------------------------------------------------
    def _risk(self, X: np.ndarray, grad: bool):
        d = X - self.w
        Pd = np.einsum("nij,nj->ni", self.P, d)
        q = (d * Pd).sum(1)
        g = self.r_o * self.r_o - (d * d).sum(1)
        gam, dgam = relevance(g, self.relevance)
        a0 = gam * gam
        val = float((a0 * q).sum())
        if not grad:
            return val, None
        # d/dX [gam(g)^2 q] = 2 gam gam' q (-2 d) + gam^2 2 P d
        G = (-4.0 * gam * dgam * q)[:, None] * d + (2.0 * a0)[:, None] * Pd
        return val, G

    def _pursuit(self, X: np.ndarray) -> tuple[np.ndarray, list]:
        """Pure-pursuit endpoint ``x_hat^N`` and the per-step ``(n, r)`` for the adjoint (scalar floats)."""
        b = self.u_c * self.dt
        hx, hy = float(self.x_p0[0]), float(self.x_p0[1])
        ex, ey = float(self.x0[0]), float(self.x0[1])
        tape = []
        for i in range(self.N):
            dx, dy = ex - hx, ey - hy
            r = max(math.hypot(dx, dy), 1e-12)
            nx, ny = dx / r, dy / r
            tape.append((nx, ny, r))
            hx, hy = hx + b * nx, hy + b * ny
            ex, ey = float(X[i, 0]), float(X[i, 1])
        return np.array([hx, hy]), tape

    def objective(self, theta: np.ndarray) -> float:
        """The exact objective in the game's own sense (min for the pursuer, max otherwise)."""
        X = self.positions(theta)
        if self.kind == "deceptive":
            xh, _ = self._pursuit(X)
            J = math.hypot(*(xh - X[-1]))
            D = -math.hypot(*(xh - self.w_end))
            return self.alpha_o * J + self.alpha_d * D
        J = math.hypot(*(X[-1] - self.target))
        if self.P is not None:
            J += self._risk(X, False)[0]
        return J

    def fun_grad(self, theta: np.ndarray) -> tuple[float, np.ndarray]:
        """``(F, dF/dtheta)`` of ``F = sign * objective`` (SciPy minimises)."""
        theta = np.asarray(theta, dtype=float)
        X, _, cp = self._geom(theta)
        if self.kind == "deceptive":
            return self._deceptive_fun_grad(X, cp)
        GX = np.zeros_like(X)
        dv = X[-1] - self.target
        J = math.hypot(dv[0], dv[1])
        GX[-1] = self.sign * dv / max(J, 1e-300)
        f = self.sign * J
        if self.P is not None:
            rv, rG = self._risk(X, True)
            f += rv
            GX += rG
        return f, self._to_headings(GX, cp)

    def _deceptive_fun_grad(self, X: np.ndarray, cp: np.ndarray) -> tuple[float, np.ndarray]:
        """``F = -(alpha_o |x_hat^N - x_e^N| - alpha_d |x_hat^N - w_end|)`` and its adjoint gradient.

        Backward through ``x_hat^i = x_hat^{i-1} + b n(d_{i-1})``, ``d_{i-1} = x_e^{i-1} - x_hat^{i-1}``,
        ``Jn = (I - n n^T) / r``: ``p_{i-1} = p_i - b Jn p_i`` (adjoint of ``x_hat``) and ``q_{i-1} += b Jn p_i``
        (adjoint of the evader sample ``x_e^{i-1}``; ``x_e^0`` is fixed)."""
        N, b = self.N, self.u_c * self.dt
        xh, tape = self._pursuit(X)
        v1 = xh - X[-1]
        v2 = xh - self.w_end
        s1, s2 = math.hypot(v1[0], v1[1]), math.hypot(v2[0], v2[1])
        u1, u2 = v1 / max(s1, 1e-300), v2 / max(s2, 1e-300)
        ao, ad = self.alpha_o, self.alpha_d
        f = -ao * s1 + ad * s2
        px, py = -ao * u1[0] + ad * u2[0], -ao * u1[1] + ad * u2[1]  # dF/dx_hat^N
        qe = np.zeros((N, 2))
        qe[-1] = ao * u1  # dF/dx_e^N through J
        for i in range(N, 0, -1):
            nx, ny, r = tape[i - 1]
            pn = px * nx + py * ny
            jx, jy = (px - pn * nx) / r, (py - pn * ny) / r  # Jn p
            if i >= 2:
                qe[i - 2, 0] += b * jx
                qe[i - 2, 1] += b * jy
            px, py = px - b * jx, py - b * jy
        return f, self._to_headings(qe, cp)

    # ---- constraints ---------------------------------------------------------------------------
    def cons(self, theta: np.ndarray) -> np.ndarray:
        """``c_i = |x^{k+i} - w^{k+i}|^2 - r2`` ``[N]`` (feasible when ``>= 0``)."""
        X = self.positions(theta)
        d = X - self.w
        return (d * d).sum(1) - self.r2

    def cons_jac(self, theta: np.ndarray) -> np.ndarray:
        """``dc_i/dtheta_j = 2 a d_i . c'_j [j <= i]`` ``[N, N]``."""
        X, _, cp = self._geom(np.asarray(theta, dtype=float))
        d = X - self.w
        return np.tril((2.0 * self.a) * (d @ cp.T))

    def violation(self, theta: np.ndarray) -> float:
        """``max(0, max_i -c_i)``: the largest sample violation against ``r2``."""
        return max(0.0, float(-self.cons(theta).min()))

    def pursuit_path(self, theta: np.ndarray) -> np.ndarray:
        """The pure-pursuit model's predicted pursuer samples ``x_hat^{k+1..k+N}`` ``[N, 2]`` (E_d)."""
        X = self.positions(theta)
        b = self.u_c * self.dt
        prev = np.vstack([self.x0[None], X[:-1]])
        h = np.array(self.x_p0, dtype=float)
        out = np.empty_like(X)
        for i in range(self.N):
            d = prev[i] - h
            h = h + b * d / max(math.hypot(d[0], d[1]), 1e-12)
            out[i] = h
        return out


# --------------------------------------------------------------------------------------------------
# the problems of one decision, built from one row of an information set (numpy scalars / arrays)
# --------------------------------------------------------------------------------------------------


PeerOptions = GameFields
"""The expert's options that shape the problems and Algorithm 1: the same class (``learngame.experts.spec``)."""


def _f(x) -> float:
    return float(np.asarray(x).reshape(()))


def pursuer_problem(info: dict, target: np.ndarray, opts: PeerOptions, with_risk: bool) -> NpProblem:
    """The pursuer's argmin: nominal obstacle, ``J + R`` when ``with_risk`` and ``Q != 0``."""
    t, dt = _f(info["t"]), _f(info["dt"])
    t_h = horizon_times(t, dt, opts.N)
    w = obstacle_samples(info["x_w0"], info["rho_bar"], t_h)
    r2 = sample_r2(_f(info["r_o"]), _f(info["u_c"]), info["rho_bar"], dt, opts.margin, opts.viol_tol, opts.safe_segments)
    P = None
    if with_risk and "Q" in info and np.any(info["Q"] != 0):
        tr = t_h - t if opts.risk_time == "horizon" else t_h
        P = risk_matrices(info["rho_bar"], tr, info["Q"], bool(info["polar"]))
    return NpProblem("pursuer", info["x_p"], _f(info["u_c"]), dt, w, r2, target=target, P=P, r_o=_f(info["r_o"]),
                     relevance=opts.relevance)


def evader_problem(info: dict, target: np.ndarray, opts: PeerOptions, true_world: bool) -> NpProblem:
    """The evader's argmax of ``J``; TRUE obstacle when ``true_world``, else the nominal one."""
    t, dt = _f(info["t"]), _f(info["dt"])
    rho = info["rho"] if true_world else info["rho_bar"]
    w = obstacle_samples(info["x_w0"], rho, horizon_times(t, dt, opts.N))
    r2 = sample_r2(_f(info["r_o"]), _f(info["v_c"]), rho, dt, opts.margin, opts.viol_tol, opts.safe_segments)
    return NpProblem("evader", info["x_e"], _f(info["v_c"]), dt, w, r2, target=target)


def deceptive_problem(info: dict, opts: PeerOptions, alpha_o: float, alpha_d: float) -> NpProblem:
    """E_d: maximise ``alpha_o J + alpha_d D`` against pure pursuit, TRUE obstacle everywhere."""
    t, dt = _f(info["t"]), _f(info["dt"])
    w = obstacle_samples(info["x_w0"], info["rho"], horizon_times(t, dt, opts.N))
    r2 = sample_r2(_f(info["r_o"]), _f(info["v_c"]), info["rho"], dt, opts.margin, opts.viol_tol, opts.safe_segments)
    return NpProblem("deceptive", info["x_e"], _f(info["v_c"]), dt, w, r2, x_p0=info["x_p"], u_c=_f(info["u_c"]),
                     w_end=w[-1].copy(), alpha_o=float(alpha_o), alpha_d=float(alpha_d))


# --------------------------------------------------------------------------------------------------
# the expert's starts, in numpy (tests check them against learngame.experts.torch_backend.gauss_seidel)
# --------------------------------------------------------------------------------------------------


def heading(frm: np.ndarray, to: np.ndarray) -> float:
    return math.atan2(to[1] - frm[1], to[0] - frm[0])


def fan_starts(base: float, K: int, spread: float, N: int) -> np.ndarray:
    """``gauss_seidel.fan_starts`` for one instance: ``[K, N]`` near-constant headings, ``base`` first."""
    if K <= 1:
        offs = np.zeros(1)
    else:
        half = np.linspace(spread / (K // 2), spread, K // 2) if K >= 3 else np.array([spread])
        offs = np.concatenate([[0.0], np.stack([half, -half], -1).ravel()])[:K]
    ripple = 0.01 * np.sin(1.7 * np.arange(N) + 0.3)
    return (base + offs)[:, None] + ripple[None, :]


def zigzag_start(x0: np.ndarray, target: np.ndarray, step: float, N: int) -> np.ndarray:
    """``gauss_seidel.zigzag_start``: headings ``base +- delta`` ending on a reachable target, ``[1, N]``."""
    dist = math.hypot(target[0] - x0[0], target[1] - x0[1])
    delta = math.acos(min(dist / (N * step), 1.0))
    sgn = 1.0 - 2.0 * (np.arange(N) % 2)
    return (heading(x0, target) + delta * sgn)[None, :]


def deceptive_starts(flee: float, to_obstacle: float, n_starts: int, N: int) -> np.ndarray:
    """``gauss_seidel.deceptive_starts``: a fan around fleeing plus one towards the TRUE obstacle."""
    return np.vstack([fan_starts(flee, n_starts, 2 * math.pi / 3, N),
                      fan_starts(to_obstacle, max(3, (n_starts + 1) // 2), math.pi / 4, N)])


def scatter_starts(base: float, K: int, N: int) -> np.ndarray:
    """``gauss_seidel.scatter_starts`` for one instance: ``[K, N]``, base plus the Weyl-sequence offsets."""
    return base + np.array(scatter_offsets(K, N)).reshape(K, N)


def risk_near(prob: NpProblem) -> bool:
    """``gauss_seidel.risk_near``: risk on and the model obstacle's circle within the horizon's reach."""
    if prob.P is None or not np.any(prob.P != 0):
        return False
    gap = float(np.sqrt(((prob.x0[None] - prob.w) ** 2).sum(1)).min() - math.sqrt(prob.r2))
    return gap < prob.N * prob.a


def expert_starts(prob: NpProblem, base: float, n_starts: int, risk_starts: int = 8) -> np.ndarray:
    """The cold starts the expert gives one single optimisation (``gauss_seidel.inner_problem_starts``; where the
    risk is on but the obstacle out of reach, the scattered starts' slots repeat the first start)."""
    N = prob.N
    if prob.kind == "deceptive":
        return deceptive_starts(base, heading(prob.x0, prob.w_end), n_starts, N)
    spread = math.pi / 2 if prob.kind == "pursuer" else 2 * math.pi / 3
    starts = fan_starts(base, n_starts, spread, N)
    if prob.kind == "pursuer":
        starts = np.vstack([starts, zigzag_start(prob.x0, prob.target, prob.a, N)])
        if risk_starts and prob.P is not None:
            sc = scatter_starts(base, risk_starts, N) if risk_near(prob) else np.repeat(starts[:1], risk_starts, 0)
            starts = np.vstack([starts, sc])
    return starts


def velocity_change(th_new: np.ndarray, th_old: np.ndarray, speed: float) -> float:
    """Frobenius norm of the change of the velocity sequence ``[N, 2]`` (the Gauss-Seidel test)."""
    dx = np.cos(th_new) - np.cos(th_old)
    dy = np.sin(th_new) - np.sin(th_old)
    return speed * math.sqrt(float((dx * dx + dy * dy).sum()))


def plan_positions(x0: np.ndarray, theta: np.ndarray, speed: float, dt: float) -> np.ndarray:
    return x0 + speed * dt * np.stack([np.cumsum(np.cos(theta)), np.cumsum(np.sin(theta))], -1)
