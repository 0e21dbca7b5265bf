"""Algorithm 1 (Sec. 5.1): the RHC games solved by Gauss-Seidel iteration, batched over decisions.

``Pursuer_Game`` (P_o / P_r) and ``Evader_Game`` (E_o) alternate the two players' single
optimisations (:mod:`learngame.experts.problems`) until both N-step controls stop changing:

    ||[u^{1:N}]_j - [u^{1:N}]_{j-1}||, ||[v^{1:N}]_j - [v^{1:N}]_{j-1}|| <= tol   (paper: 5e-3)

where ``||.||`` is the Euclidean norm of the stacked velocity sequence ``[N, 2]`` (Frobenius; the paper
does not say which norm) and the test is first possible at sweep ``j = 2``. Instances that converged
stop costing work. The deceptive evader E_d is one optimisation (the pursuer model is a feedback law).

Who knows what: in ``Pursuer_Game`` both argmin and argmax use the NOMINAL obstacle (all he knows)
and his argmin adds his risk. In ``Evader_Game`` her argmax uses the TRUE obstacle and her model of the
pursuer's argmin the nominal one WITHOUT risk (she does not know his risk term).

Size (~680 lines): Algorithm 1 for both deciding players and E_d, the start generators (fans, zig-zags,
scattered risk starts) both sweeps share, the tie rule and the numba dispatch; split further, the sweep's
two halves would be read in different files.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.experts.problems import HorizonProblem, PursuerModel, capture_payoff, risk_matrices
from learngame.experts.spec import LEAN_CLEARANCE, GameFields, scatter_offsets
from learngame.experts.torch_backend.solver import (
    SolveResult,
    SolverOptions,
    numba_rows,
    solve_multistart,
    solver_params,
    use_numba,
)
from learngame.game.dynamics import (
    heading_to_velocity,
    nominal_obstacle,
    pure_pursuit_rollout,
    rollout_positions,
    true_obstacle,
)


@dataclass
class GSOptions(GameFields):
    """Options of the game solvers: the game's settings (:class:`~learngame.experts.spec.GameFields`) and how the
    loop searches."""

    cold_fans: str = "auto"
    """First-sweep starts of a decision with a warm start: ``always`` the full fans (plus the warm plan), or
    ``auto``: the warm plan (plus the zig-zag start for the pursuer), the fans on both sides only where the
    warm plan passes the obstacle within :data:`~learngame.experts.spec.LEAN_CLEARANCE`, and the full fans again
    for the rows whose warm solve ends poorly (infeasible, or not a certified KKT point). Cold decisions always
    get the fans."""
    select: str = "best"
    """Which visited iterate a decision returns: ``best`` by the game's own value (:func:`solve_game`; ties by
    ``tie_tol``), or ``last`` -- Algorithm 1 read literally (``u^k <- [u^1]_{j-1}``), whose answer on a 2-cycle or
    at the sweep cap depends on the parity of ``max_sweeps``."""
    capture_softness: float = 0.05
    """``objective: capture``: width ``s`` of the soft capture indicator ``sigmoid((|x_p - x_e| - eps) / s)``."""
    solver: SolverOptions | None = None


def _plain(info: TensorDict) -> dict[str, Tensor]:
    """The information set as a plain dict: the solvers read a dozen keys many times per decision, and a
    TensorDict lookup costs ~15 us where a dict's costs ~50 ns."""
    return dict(info.items()) if isinstance(info, TensorDict) else info


def _horizon_times(t: Tensor, dt: Tensor, N: int) -> Tensor:
    """``t_k + i dt``, ``i = 1..N`` ``[B, N]``."""
    i = torch.arange(1, N + 1, dtype=t.dtype, device=t.device)
    return t.unsqueeze(-1) + i * dt.unsqueeze(-1)


def _r2(r_o: Tensor, speed: Tensor, rho: Tensor, dt: Tensor, opts: GSOptions) -> Tensor:
    """Squared radius a plan must keep at its samples.

    Tightened by ``viol_tol``: a plan is accepted as feasible when it violates THIS constraint by at most
    ``viol_tol``, so an accepted plan still satisfies the true ``g <= 0`` that the strict referee checks.
    """
    r = r_o + opts.margin
    r2 = r * r + opts.viol_tol
    if opts.safe_segments:
        L = (speed + torch.linalg.vector_norm(rho, dim=-1)) * dt
        r2 = r2 + 0.25 * L * L
    return r2


def fan_starts(base: Tensor, K: int, spread: float, N: int) -> Tensor:
    """``K`` near-constant-heading starts ``[B, K, N]`` around ``base [B]`` within ``+-spread`` (``base`` first).

    A deterministic 0.01 rad ripple breaks the symmetry of exactly straight paths, which are stationary
    points (zero gradient) of the payoff when the path runs straight through the target."""
    if K <= 1:
        offs = torch.zeros(1, dtype=base.dtype, device=base.device)
    else:
        half = torch.linspace(spread / (K // 2), spread, K // 2, dtype=base.dtype, device=base.device) if K >= 3 else \
            torch.tensor([spread], dtype=base.dtype, device=base.device)
        offs = torch.cat([torch.zeros(1, dtype=base.dtype, device=base.device), torch.stack([half, -half], -1).flatten()])
        offs = offs[:K]
    j = torch.arange(N, dtype=base.dtype, device=base.device)
    ripple = 0.01 * torch.sin(1.7 * j + 0.3)
    return (base.unsqueeze(-1) + offs).unsqueeze(-1) + ripple


def scatter_starts(base: Tensor, K: int, N: int) -> Tensor:
    """``[B, K, N]``: ``base [B]`` plus :func:`~learngame.experts.spec.scatter_offsets` (``risk_starts``)."""
    off = torch.tensor(scatter_offsets(K, N), dtype=base.dtype, device=base.device).reshape(K, N)
    return base[:, None, None] + off


def risk_near(prob: HorizonProblem) -> Tensor:
    """``[B]`` rows of a pursuer problem whose risk is on and whose model obstacle's circle comes within the
    horizon's reach ``N s dt`` of his position (where :func:`scatter_starts` are added)."""
    if prob.risk_P is None:
        return torch.zeros(prob.M, dtype=torch.bool, device=prob.x0.device)
    on = (prob.risk_P != 0).flatten(1).any(-1)
    gap = torch.linalg.vector_norm(prob.x0.unsqueeze(1) - prob.w, dim=-1).amin(-1) - prob.r2.sqrt()
    return on & (gap < prob.N * prob.step)


def zigzag_start(x0: Tensor, target: Tensor, step: Tensor, N: int) -> Tensor:
    """Headings ``base +- delta`` alternating, with ``cos delta = min(1, |target - x0| / (N step))``: a path that
    ends ON the target when it is closer than the horizon's reach (the straight one overshoots). ``[B, 1, N]``."""
    dist = torch.linalg.vector_norm(target - x0, dim=-1)
    delta = torch.acos(torch.clamp(dist / (N * step), max=1.0))
    sgn = 1.0 - 2.0 * (torch.arange(N, device=x0.device) % 2).to(x0.dtype)
    return (_heading(x0, target).unsqueeze(-1) + delta.unsqueeze(-1) * sgn).unsqueeze(1)


def _heading(frm: Tensor, to: Tensor) -> Tensor:
    d = to - frm
    return torch.atan2(d[..., 1], d[..., 0])


def _with_objective(prob: HorizonProblem, info: TensorDict, opts: GSOptions) -> HorizonProblem:
    """The capture payoff's data (``GSOptions.objective``); the opponent's path starts as zeros (:func:`_sub`)."""
    if opts.objective != "capture":
        return prob
    B = prob.M
    prob.path = torch.zeros(B, opts.N, 2, dtype=prob.x0.dtype, device=prob.x0.device)
    prob.eps = info["eps"]
    prob.c_dt = (info["u_c"] - info["v_c"]) * info["dt"]
    prob.soft = torch.full((B,), float(opts.capture_softness), dtype=prob.x0.dtype, device=prob.x0.device)
    return prob


def pursuer_problem(info: TensorDict, target: Tensor, opts: GSOptions, with_risk: bool) -> HorizonProblem:
    """The pursuer's argmin (nominal obstacle; ``J + R`` when ``with_risk`` and ``Q != 0``)."""
    N = opts.N
    t_h = _horizon_times(info["t"], info["dt"], N)
    w = nominal_obstacle(info["x_w0"].unsqueeze(-2), info["rho_bar"].unsqueeze(-2), t_h)
    r2 = _r2(info["r_o"], info["u_c"], info["rho_bar"], info["dt"], opts)
    prob = HorizonProblem(
        kind="pursuer", x0=info["x_p"], speed=info["u_c"], dt=info["dt"], w=w, r2=r2, target=target,
        relevance_name=opts.relevance,
    )
    if with_risk and "Q" in info.keys() and bool((info["Q"] != 0).any()):
        Q, polar = info["Q"], info["polar"]
        if opts.risk_time == "horizon":
            t_h = t_h - info["t"].unsqueeze(-1)
        prob.risk_P = risk_matrices(w, info["rho_bar"], t_h, Q, polar)
        prob.r_o, prob.rho_bar, prob.t_h, prob.Q, prob.polar = info["r_o"], info["rho_bar"], t_h, Q, polar
    return _with_objective(prob, info, opts)


def evader_problem(info: TensorDict, target: Tensor, opts: GSOptions, true_world: bool) -> HorizonProblem:
    """The evader's argmax of ``J``; against the TRUE obstacle when ``true_world`` (her own game)."""
    N = opts.N
    t_h = _horizon_times(info["t"], info["dt"], N)
    rho = info["rho"] if true_world else info["rho_bar"]
    w = true_obstacle(info["x_w0"].unsqueeze(-2), rho.unsqueeze(-2), t_h)
    r2 = _r2(info["r_o"], info["v_c"], rho, info["dt"], opts)
    prob = HorizonProblem(kind="evader", x0=info["x_e"], speed=info["v_c"], dt=info["dt"], w=w, r2=r2, target=target)
    return _with_objective(prob, info, opts)


def deceptive_problem(
    info: TensorDict, opts: GSOptions, alpha_o: Tensor, alpha_d: Tensor, model: PursuerModel = pure_pursuit_rollout
) -> HorizonProblem:
    """E_d: maximise ``alpha_o J + alpha_d D`` against the pursuer model, TRUE obstacle everywhere."""
    N = opts.N
    t_h = _horizon_times(info["t"], info["dt"], N)
    w = true_obstacle(info["x_w0"].unsqueeze(-2), info["rho"].unsqueeze(-2), t_h)
    r2 = _r2(info["r_o"], info["v_c"], info["rho"], info["dt"], opts)
    return HorizonProblem(
        kind="deceptive", x0=info["x_e"], speed=info["v_c"], dt=info["dt"], w=w, r2=r2, x_p0=info["x_p"],
        u_c=info["u_c"], w_end=w[:, -1], alpha_o=alpha_o, alpha_d=alpha_d, pursuer_model=model,
    )


def plan_positions(x0: Tensor, theta: Tensor, speed: Tensor, dt: Tensor) -> Tensor:
    return rollout_positions(x0, heading_to_velocity(theta, speed), dt)


def _seq_change(th_new: Tensor, th_old: Tensor, speed: Tensor) -> Tensor:
    """Frobenius norm of the change of the velocity sequence ``[N, 2]``."""
    dv = heading_to_velocity(th_new, speed) - heading_to_velocity(th_old, speed)
    return torch.linalg.vector_norm(dv.flatten(-2), dim=-1)


@dataclass
class GameSolution:
    """Result of a batch of decisions; the diagnostics are also collected in :meth:`stats`."""

    theta_p: Tensor
    theta_e: Tensor
    converged: Tensor
    """Gauss-Seidel reached its fixed point (both plans changed by <= ``tol``) AND the returned plans' own
    optimisations are certified KKT points (not a stall at a kink, not cut by the iteration cap)."""
    sweeps: Tensor
    violation: Tensor
    """Largest sample-constraint violation of the DECIDING player's plan (its own model of the world)."""
    feasible: Tensor
    seg_violation: Tensor
    """Largest violation along the straight segments between samples (continuous referee, same model)."""
    objective: Tensor
    """The deciding player's exact objective at the returned plans."""
    lookahead_p: Tensor
    lookahead_e: Tensor
    cycled: Tensor | None = None
    """Gauss-Seidel stopped on a 2-cycle (plans of sweep j equal those of j-2): no fixed point."""
    sweep_capped: Tensor | None = None
    """Gauss-Seidel stopped by ``max_sweeps`` (neither converged nor cycled)."""
    chosen_sweep: Tensor | None = None
    """The sweep whose plan is returned: the best visited iterate by the game's own value (see
    :func:`solve_game`); equals ``sweeps`` at a fixed point."""
    value: Tensor | None = None
    """The deciding player's game value of the returned plan: pursuer ``J(u, BR_E(u)) + R(u)`` (minimised),
    evader ``J(BR_P(v), v)`` (E_o, maximised), E_d ``alpha_o J + alpha_d D`` (maximised)."""
    stalled: Tensor | None = None
    """The returned plan's own optimisation stopped at a kink without a certified KKT point."""
    capped_starts: Tensor | None = None
    """Inner starts (all sweeps, both players) cut short by the Newton iteration cap."""
    tied: Tensor | None = None
    """The returned iterate was chosen by the tie rule (``GSOptions.tie_tol``): by value alone, within rounding,
    another visited iterate would have been returned."""

    def stats(self) -> TensorDict:
        B = self.converged.shape[0]
        zb = torch.zeros_like(self.converged)
        zl = torch.zeros_like(self.sweeps)
        return TensorDict(
            {
                "converged": self.converged,
                "sweeps": self.sweeps,
                "violation": self.violation,
                "feasible": self.feasible,
                "seg_violation": self.seg_violation,
                "objective": self.objective,
                "cycled": self.cycled if self.cycled is not None else zb,
                "sweep_capped": self.sweep_capped if self.sweep_capped is not None else zb,
                "chosen_sweep": self.chosen_sweep if self.chosen_sweep is not None else self.sweeps,
                "value": self.value if self.value is not None else self.objective,
                "stalled": self.stalled if self.stalled is not None else zb,
                "capped_starts": self.capped_starts if self.capped_starts is not None else zl,
                "tied": self.tied if self.tied is not None else zb,
            },
            batch_size=[B],
        )


def segment_violation(x0: Tensor, X: Tensor, w0: Tensor, w: Tensor, r_o: Tensor) -> Tensor:
    """``max(0, r_o - min distance)`` over the straight segments ``x^k -> x^{k+1} -> ... -> x^{k+N}`` with the
    obstacle moving linearly between its samples (exact for piecewise-constant velocities)."""
    P = torch.cat([x0.unsqueeze(-2), X], -2)
    W = torch.cat([w0.unsqueeze(-2), w], -2)
    d0 = P[..., :-1, :] - W[..., :-1, :]
    dd = (P[..., 1:, :] - W[..., 1:, :]) - d0
    a = (dd * dd).sum(-1)
    tau = torch.where(a > 0, -(d0 * dd).sum(-1) / torch.where(a > 0, a, torch.ones_like(a)), torch.zeros_like(a))
    tau = tau.clamp(0.0, 1.0)
    dmin = torch.linalg.vector_norm(d0 + tau.unsqueeze(-1) * dd, dim=-1).amin(-1)
    return (r_o - dmin).clamp_min(0.0)


def _first_starts(prob: HorizonProblem, warm: Tensor, has_warm: Tensor, base: Tensor, n_starts: int, spread: float,
                  zig: Tensor | None, full: bool, n_scatter: int = 0) -> tuple[Tensor, Tensor, Tensor]:
    """First-sweep starts ``[B, K, N]``: ``[warm, (zig), fan(n_starts), (scatter(n_scatter))]``, the mask of every
    start there is (the scattered ones only where :func:`risk_near`) and the mask used: with ``full`` every
    start, otherwise rows with a warm plan use the warm (and zig-zag) start, plus the fan (and the scattered
    starts) only where the warm plan leans on the obstacle."""
    N = warm.shape[-1]
    parts = [warm.unsqueeze(1)] + ([zig] if zig is not None else []) + [fan_starts(base, n_starts, spread, N)]
    if n_scatter:
        parts.append(scatter_starts(base, n_scatter, N))
    starts = torch.cat(parts, 1)
    K = starts.shape[1]
    every = torch.ones(starts.shape[0], K, dtype=torch.bool, device=warm.device)
    if n_scatter:
        every[:, K - n_scatter:] = risk_near(prob).unsqueeze(-1)
    if full:
        return starts, every, every
    X = prob.positions(warm)
    clear = torch.linalg.vector_norm(X - prob.w, dim=-1).amin(-1) - prob.r2.sqrt()
    need_fan = ~has_warm | (clear < LEAN_CLEARANCE)
    n_fixed = 1 + (1 if zig is not None else 0)
    mask = every.clone()
    mask[:, n_fixed:] &= need_fan.unsqueeze(-1)
    return starts, every, mask


def _sub(prob: HorizonProblem, idx: Tensor | None, path: Tensor) -> HorizonProblem:
    """Rows ``idx`` of a decision batch's problem (all when ``None``) against the opponent's planned positions
    ``path [M, N, 2]`` (its endpoint is the paper payoff's target)."""
    p = prob if idx is None else prob.subset(idx)
    return replace(p, target=path[:, -1], path=None if p.path is None else path)


def payoff(prob: HorizonProblem, X_p: Tensor, X_e: Tensor) -> Tensor:
    """The exact RHC payoff of two planned paths ``[M, N, 2]`` under ``prob``'s objective (``prob``: a problem
    of the same batch): ``|x_p^{k+N} - x_e^{k+N}|`` or the capture payoff."""
    if prob.path is None:
        return torch.linalg.vector_norm(X_p[:, -1] - X_e[:, -1], dim=-1)
    return capture_payoff(torch.linalg.vector_norm(X_p - X_e, dim=-1), prob.eps, prob.c_dt, prob.soft)


def _side_starts(theta: Tensor, lam: Tensor, base: Tensor, spread: float, N: int) -> tuple[Tensor, Tensor]:
    """Later sweeps: the warm plan, plus -- for rows whose plan leans on the obstacle (an active sample
    constraint) -- constant headings at the target and ``+-spread`` around it, so that Gauss-Seidel can
    switch to the other side of the obstacle when the opponent's move makes it better. Returns the starts
    ``[B, 4, N]`` and their mask (unconstrained rows use the warm start only)."""
    fan = fan_starts(base, 3, spread, N)
    leans = (lam > 0).any(-1)
    mask = torch.cat([torch.ones_like(leans).unsqueeze(-1), leans.unsqueeze(-1).expand(-1, 3)], -1)
    return torch.cat([theta.unsqueeze(1), fan], 1), mask


def solve_game(
    info: TensorDict,
    opts: GSOptions,
    deciding: str,
    warm_p: Tensor | None = None,
    warm_e: Tensor | None = None,
) -> GameSolution:
    """Algorithm 1 for ``B`` decisions: ``deciding = "pursuer"`` runs ``Pursuer_Game`` (``info`` is his info
    set), ``"evader"`` runs ``Evader_Game`` (her info set, which holds ``rho``).

    ``warm_p / warm_e [B, N]`` are warm-start headings (NaN rows = none); they are tried in addition to the
    fans of constant headings at the first sweep, and ``warm_e`` (else straight flight away from the
    pursuer) is the initial ``[v^{1:N}]_0``. Later sweeps start from the previous sweep's plans (and, where a
    plan leans on the obstacle, from the other side as well: :func:`_side_starts`).

    One answer per state: the returned plan is the best VISITED iterate by the game's own definition, not
    simply the last one -- for the pursuer ``argmin_j J(u_j, v_j) + R(u_j)`` with ``v_j = BR_E(u_j)`` his model
    of the evader's best response (computed in the same sweep); for the evader (E_o)
    ``argmax_j J(u_{j+1}, v_j)`` with ``u_{j+1} = BR_P(v_j)`` (one extra pursuer solve where the loop did not
    converge). At a fixed point this is the fixed point; on a 2-cycle or at the sweep cap it no longer
    depends on the parity of ``max_sweeps``. Only feasible plans compete (the least violating one if none).
    """
    N, B = opts.N, info.shape[0]
    info = _plain(info)
    dev, dt_ = info["x_p"].device, info["x_p"].dtype
    sopts = opts.solver or SolverOptions()
    pursuer_deciding = deciding == "pursuer"
    zeros2 = torch.zeros(B, 2, dtype=dt_, device=dev)
    prob_p_all = pursuer_problem(info, zeros2, opts, with_risk=pursuer_deciding)
    prob_e_all = evader_problem(info, zeros2, opts, true_world=not pursuer_deciding)
    if use_numba(prob_p_all, sopts):
        return _solve_game_numba(info, opts, sopts, pursuer_deciding, prob_p_all, prob_e_all, warm_p, warm_e)
    x_p, x_e, u_c, v_c, dt = info["x_p"], info["x_e"], info["u_c"], info["v_c"], info["dt"]
    flee = _heading(x_p, x_e)
    th_e = flee.unsqueeze(-1).expand(B, N).clone()
    if warm_e is not None:
        ok = ~torch.isnan(warm_e).any(-1)
        th_e = torch.where(ok.unsqueeze(-1), warm_e, th_e)
    warm_e_ok = torch.zeros(B, dtype=torch.bool, device=dev) if warm_e is None else ~torch.isnan(warm_e).any(-1)
    wp, warm_p_ok = None, None
    if warm_p is not None:
        warm_p_ok = ~torch.isnan(warm_p).any(-1)
        wp = torch.where(warm_p_ok.unsqueeze(-1), warm_p, flee.unsqueeze(-1).expand(B, N))
    H = _History(B, opts.max_sweeps + 1, N, dt_, dev)
    converged = torch.zeros(B, dtype=torch.bool, device=dev)
    cycled = torch.zeros(B, dtype=torch.bool, device=dev)
    sweeps = torch.zeros(B, dtype=torch.long, device=dev)
    capped = torch.zeros(B, dtype=torch.long, device=dev)
    active = torch.ones(B, dtype=torch.bool, device=dev)
    th_p = torch.zeros(B, N, dtype=dt_, device=dev)
    lam_p = torch.zeros(B, N, dtype=dt_, device=dev)
    lam_e = torch.zeros(B, N, dtype=dt_, device=dev)
    mu_p = torch.zeros(B, dtype=dt_, device=dev)
    mu_e = torch.zeros(B, dtype=dt_, device=dev)
    # feasibility / certification of each row's latest evader plan (valued one sweep later, E_o)
    ev_viol = torch.zeros(B, dtype=dt_, device=dev)
    ev_kkt = torch.zeros(B, dtype=torch.bool, device=dev)
    ev_stal = torch.zeros(B, dtype=torch.bool, device=dev)
    prev2_p, prev2_e = th_p.clone(), th_e.clone()
    for j in range(1, opts.max_sweeps + 1):
        idx = None if bool(active.all()) else active.nonzero().squeeze(-1)
        if idx is not None and idx.numel() == 0:
            break
        rows = torch.arange(B, device=dev) if idx is None else idx
        sx_p, sx_e, su_c, sv_c, sdt = (t if idx is None else t[idx] for t in (x_p, x_e, u_c, v_c, dt))
        old_p, old_e = th_p[rows], th_e[rows]
        # --- pursuer's argmin given [v]_{j-1}
        Xe_old = plan_positions(sx_e, old_e, sv_c, sdt)
        xe_end = Xe_old[:, -1]
        prob_p = _sub(prob_p_all, idx, Xe_old)
        base_p = _heading(sx_p, xe_end)
        if j == 1:
            zig = zigzag_start(sx_p, xe_end, su_c * sdt, N)
            n_sc = opts.risk_starts if prob_p.spec.risk else 0
            if wp is None:
                starts = torch.cat([fan_starts(base_p, opts.n_starts, math.pi / 2, N), zig]
                                   + ([scatter_starts(base_p, n_sc, N)] if n_sc else []), 1)
                mask = None
                if n_sc:
                    mask = torch.ones(starts.shape[:2], dtype=torch.bool, device=dev)
                    mask[:, -n_sc:] = risk_near(prob_p).unsqueeze(-1)
                res_p, _ = solve_multistart(prob_p, starts, sopts, opts.viol_tol, start_mask=mask)
            else:
                res_p = _solve_first(prob_p, wp, warm_p_ok, base_p, opts.n_starts, math.pi / 2, zig, opts, sopts, n_sc)
        else:
            starts, mask = _side_starts(old_p, lam_p[rows], base_p, math.pi / 4, N)
            res_p, _ = solve_multistart(prob_p, starts, sopts, opts.viol_tol, lam_p[rows], mu_p[rows], mask)
        # --- evader's argmax given [u]_j
        Xp_new = plan_positions(sx_p, res_p.theta, su_c, sdt)
        xp_end = Xp_new[:, -1]
        prob_e = _sub(prob_e_all, idx, Xp_new)
        base_e = _heading(xp_end, sx_e)
        if j == 1:
            res_e = _solve_first(prob_e, old_e, warm_e_ok, base_e, opts.n_starts, 2 * math.pi / 3, None, opts, sopts)
        else:
            starts, mask = _side_starts(old_e, lam_e[rows], base_e, math.pi / 3, N)
            res_e, _ = solve_multistart(prob_e, starts, sopts, opts.viol_tol, lam_e[rows], mu_e[rows], mask)
        # --- the game's value of this sweep's candidate plan (minimised sense)
        if pursuer_deciding:  # u_j against v_j = BR_E(u_j)
            val = _sub(prob_p, None, plan_positions(sx_e, res_e.theta, sv_c, sdt)).objective(res_p.theta)
            H.put(rows, j, res_p.theta, res_e.theta, val, res_p.violation, res_p.converged, res_p.stalled)
        elif j >= 2:  # v_{j-1} against u_j = BR_P(v_{j-1})
            val = -payoff(prob_p, Xp_new, Xe_old)
            H.put(rows, j - 1, res_p.theta, old_e, val, ev_viol[rows], ev_kkt[rows], ev_stal[rows])
        ev_viol[rows], ev_kkt[rows], ev_stal[rows] = res_e.violation, res_e.converged, res_e.stalled
        lam_p[rows], lam_e[rows] = res_p.lam, res_e.lam
        mu_p[rows], mu_e[rows] = res_p.mu, res_e.mu
        if j >= 2:
            conv = (_seq_change(res_p.theta, old_p, su_c) <= opts.tol) & (_seq_change(res_e.theta, old_e, sv_c)
                                                                           <= opts.tol)
        else:
            conv = torch.zeros(rows.numel(), dtype=torch.bool, device=dev)
        # A 2-cycle (plans equal to those of sweep j-2 but not of j-1) never converges: stop it.
        cyc = torch.zeros_like(conv)
        if j >= 3:
            cyc = ~conv & (_seq_change(res_p.theta, prev2_p[rows], su_c) <= opts.tol) & \
                (_seq_change(res_e.theta, prev2_e[rows], sv_c) <= opts.tol)
        prev2_p[rows], prev2_e[rows] = old_p, old_e
        cycled[rows] = cyc
        th_p[rows], th_e[rows] = res_p.theta, res_e.theta
        sweeps[rows] = j
        capped[rows] += res_p.capped + res_e.capped
        converged[rows] = conv
        active[rows] = ~(conv | cyc)
    if not pursuer_deciding:
        # value of each row's LAST evader plan v_J: J(BR_P(v_J), v_J); BR_P(v_J) = u_J at a fixed point,
        # one more warm pursuer solve elsewhere
        th_pn = th_p.clone()
        if not bool(converged.all()):
            idx = (~converged).nonzero().squeeze(-1)
            Xe_i = plan_positions(x_e[idx], th_e[idx], v_c[idx], dt[idx])
            starts, mask = _side_starts(th_p[idx], lam_p[idx], _heading(x_p[idx], Xe_i[:, -1]), math.pi / 4, N)
            res, _ = solve_multistart(_sub(prob_p_all, idx, Xe_i), starts, sopts, opts.viol_tol, lam_p[idx],
                                      mu_p[idx], mask)
            th_pn[idx] = res.theta
            capped[idx] += res.capped
        val = -payoff(prob_p_all, plan_positions(x_p, th_pn, u_c, dt), plan_positions(x_e, th_e, v_c, dt))
        H.put(torch.arange(B, device=dev), sweeps, th_pn, th_e, val, ev_viol, ev_kkt, ev_stal)
    rB = torch.arange(B, device=dev)
    if opts.select == "last":
        best = sweeps.clone()
        feasible = H.viol[rB, best] <= opts.viol_tol
        tied = torch.zeros_like(feasible)
    else:
        gap = _running_gap(x_p, H.theta_p, u_c, x_e, H.theta_e, v_c, dt)
        best, feasible, tied = H.best(opts.viol_tol, opts.tie_tol, gap if pursuer_deciding else -gap)
    sol = _finish(info, opts, deciding, H.theta_p[rB, best], H.theta_e[rB, best], converged & H.kkt[rB, best],
                  sweeps, feasible, feasible)
    sol.cycled = cycled
    sol.sweep_capped = ~converged & ~cycled
    sol.chosen_sweep = best
    sol.value = H.score[rB, best] if pursuer_deciding else -H.score[rB, best]
    sol.stalled = H.stalled[rB, best]
    sol.capped_starts = capped
    sol.tied = tied
    return sol


def _solve_game_numba(info: TensorDict, opts: GSOptions, sopts: SolverOptions, pursuer_deciding: bool,
                      prob_p: HorizonProblem, prob_e: HorizonProblem, warm_p: Tensor | None,
                      warm_e: Tensor | None) -> GameSolution:
    """:func:`solve_game` on the numba backend: the whole loop in one compiled call
    (:func:`learngame.experts.numba_backend.games.solve_game`)."""
    import numpy as np

    from learngame.experts.numba_backend import games as cg
    from learngame.experts.numba_backend import kernels as ck

    B, N = info["x_p"].shape[0], opts.N
    dev, dt_ = info["x_p"].device, info["x_p"].dtype
    # fresh target / path arrays: the compiled loop writes the opponent's plans into them
    dp = numba_rows(prob_p)._replace(tgt=np.zeros((B, 2)), path=np.zeros((B, N, 2)))
    de = numba_rows(prob_e)._replace(tgt=np.zeros((B, 2)), path=np.zeros((B, N, 2)))
    f64 = lambda t: np.ascontiguousarray(t.detach().to(torch.float64).cpu().numpy())  # noqa: E731
    nanw = np.full((B, N), np.nan)
    wp = nanw if warm_p is None else f64(warm_p)
    we = nanw if warm_e is None else f64(warm_e)
    gp = cg.GameParams(n_starts=int(opts.n_starts),
                       scatter=np.array(scatter_offsets(opts.risk_starts, N)).reshape(opts.risk_starts, N),
                       tol=float(opts.tol), max_sweeps=int(opts.max_sweeps), cold_always=opts.cold_fans == "always",
                       select_last=opts.select == "last", tie_tol=float(opts.tie_tol))
    out = cg.game_out(B, N)
    cg.solve_game(pursuer_deciding, bool(prob_p.spec.risk), ck.RELEVANCE_CODES[prob_p.relevance_name], dp, de,
                  f64(info["u_c"]), f64(info["v_c"]), wp, warm_p is not None, we, gp,
                  solver_params(sopts, dt_, opts.viol_tol), out)
    th_p, th_e, conv, sweeps, cyc, best, value, feasible, stal, capped, kkt, tied = (torch.from_numpy(x).to(dev)
                                                                                       for x in out)
    th_p, th_e, value = th_p.to(dt_), th_e.to(dt_), value.to(dt_)
    sol = _finish(info, opts, "pursuer" if pursuer_deciding else "evader", th_p, th_e, conv & kkt, sweeps, feasible,
                  feasible)
    sol.cycled, sol.sweep_capped, sol.chosen_sweep = cyc, ~conv & ~cyc, best
    sol.value, sol.stalled, sol.capped_starts, sol.tied = value, stal, capped, tied
    return sol


def _solve_first(prob: HorizonProblem, warm: Tensor, has_warm: Tensor, base: Tensor, n_starts: int, spread: float,
                 zig: Tensor | None, opts: GSOptions, sopts: SolverOptions, n_scatter: int = 0) -> SolveResult:
    """The first sweep's solve of one player (see ``GSOptions.cold_fans``)."""
    full = opts.cold_fans == "always"
    starts, every, mask = _first_starts(prob, warm, has_warm, base, n_starts, spread, zig, full, n_scatter)
    res, _ = solve_multistart(prob, starts, sopts, opts.viol_tol, start_mask=mask)
    if full:
        return res
    poor = (mask != every).any(-1) & ((res.violation > opts.viol_tol) | ~res.converged)
    if bool(poor.any()):
        idx = poor.nonzero().squeeze(-1)
        again, _ = solve_multistart(prob.subset(idx), starts[idx], sopts, opts.viol_tol, start_mask=every[idx])
        for f in ("theta", "lam", "objective", "violation", "converged", "stalled", "mu"):
            getattr(res, f)[idx] = getattr(again, f)
        res.iters[idx] += again.iters
        res.capped[idx] += again.capped
    return res


class _History:
    """Visited Gauss-Seidel iterates of a batch of decisions, slot ``j`` = sweep ``j`` (``[B, S, ...]``), with
    their game values (minimised sense; ``inf`` = no candidate), violations and certification flags."""

    def __init__(self, B: int, S: int, N: int, dtype: torch.dtype, device: torch.device):
        self.theta_p = torch.zeros(B, S, N, dtype=dtype, device=device)
        self.theta_e = torch.zeros(B, S, N, dtype=dtype, device=device)
        self.score = torch.full((B, S), float("inf"), dtype=dtype, device=device)
        self.viol = torch.full((B, S), float("inf"), dtype=dtype, device=device)
        self.kkt = torch.zeros(B, S, dtype=torch.bool, device=device)
        self.stalled = torch.zeros(B, S, dtype=torch.bool, device=device)

    def put(self, rows: Tensor, slot: int | Tensor, th_p: Tensor, th_e: Tensor, score: Tensor, viol: Tensor,
            kkt: Tensor, stalled: Tensor) -> None:
        self.theta_p[rows, slot] = th_p
        self.theta_e[rows, slot] = th_e
        self.score[rows, slot] = score
        self.viol[rows, slot] = viol
        self.kkt[rows, slot] = kkt
        self.stalled[rows, slot] = stalled

    def best(self, viol_tol: float, tie_tol: float = 0.0, gap: Tensor | None = None) -> tuple[Tensor, Tensor, Tensor]:
        """Per row the slot of the best feasible iterate, whether it is feasible (the least violating one where
        none is feasible) and whether the tie rule chose it (``tied``: another slot than by value alone).

        Values within ``tie_tol (1 + |best|)`` of the best count as equal (``GSOptions.tie_tol``); among them the
        smallest ``gap [B, S]`` wins (the deciding player's running-gap key, :func:`_running_gap`), then the
        later sweep."""
        S = self.score.shape[1]
        inf = torch.full_like(self.score, float("inf"))
        feas = (self.viol <= viol_tol) & torch.isfinite(self.score)
        any_f = feas.any(-1)
        key = torch.where(any_f.unsqueeze(-1), torch.where(feas, self.score, inf),
                          torch.where(torch.isfinite(self.score), self.viol, inf))
        # later sweeps win ties: argmin over the reversed slot order
        by_value = (S - 1) - key.flip(-1).argmin(-1)
        best = by_value
        if gap is not None and tie_tol > 0:
            kmin = key.amin(-1, keepdim=True)
            near = feas & (key <= kmin + tie_tol * (1.0 + kmin.abs())) & any_f.unsqueeze(-1)
            key = torch.where(any_f.unsqueeze(-1), torch.where(near, gap, inf), key)
            best = (S - 1) - key.flip(-1).argmin(-1)
        return best, feas.gather(1, best.unsqueeze(-1)).squeeze(-1), best != by_value


def _running_gap(x_p: Tensor, th_p: Tensor, u_c: Tensor, x_e: Tensor, th_e: Tensor, v_c: Tensor, dt: Tensor) -> Tensor:
    """Mean distance between the two plans over the horizon samples, ``[B, S]`` for ``th_* [B, S, N]``: the
    tie-break of equal game values (a smaller one closes in earlier; the paper's original payoff is the
    capture time, eq. tc_cost)."""
    lead = lambda t: t.unsqueeze(1)  # noqa: E731
    Xp = plan_positions(lead(x_p), th_p, lead(u_c), lead(dt))
    Xe = plan_positions(lead(x_e), th_e, lead(v_c), lead(dt))
    return torch.linalg.vector_norm(Xp - Xe, dim=-1).mean(-1)


def _finish(info, opts, deciding, th_p, th_e, converged, sweeps, feas_p, feas_e, model=pure_pursuit_rollout,
            objective=None) -> GameSolution:
    N = opts.N
    X_p = plan_positions(info["x_p"], th_p, info["u_c"], info["dt"])
    X_e = plan_positions(info["x_e"], th_e, info["v_c"], info["dt"])
    t_h = _horizon_times(info["t"], info["dt"], N)
    if deciding == "pursuer":
        w = nominal_obstacle(info["x_w0"].unsqueeze(-2), info["rho_bar"].unsqueeze(-2), t_h)
        w0 = nominal_obstacle(info["x_w0"], info["rho_bar"], info["t"])
        X, x0, feas = X_p, info["x_p"], feas_p
        if objective is None:
            objective = _sub(pursuer_problem(info, X_e[:, -1], opts, True), None, X_e).objective(th_p)
    else:
        w = true_obstacle(info["x_w0"].unsqueeze(-2), info["rho"].unsqueeze(-2), t_h)
        w0 = true_obstacle(info["x_w0"], info["rho"], info["t"])
        X, x0, feas = X_e, info["x_e"], feas_e
        if objective is None:
            objective = _sub(evader_problem(info, X_p[:, -1], opts, True), None, X_p).objective(th_e)
    r_o = info["r_o"]
    viol = (r_o.unsqueeze(-1) ** 2 - ((X - w) ** 2).sum(-1)).amax(-1).clamp_min(0.0)
    seg = segment_violation(x0, X, w0, w, r_o)
    feasible = feas & (viol <= opts.viol_tol)
    return GameSolution(th_p, th_e, converged, sweeps, viol, feasible, seg, objective, X_p, X_e)


def deceptive_starts(flee: Tensor, to_obstacle: Tensor, n_starts: int, N: int) -> Tensor:
    """E_d's cold starts ``[B, K, N]``: a fan of ``n_starts`` constant headings around fleeing along the line
    of sight, plus ``max(3, (n_starts + 1) // 2)`` around heading for the TRUE obstacle (where deception
    leads her)."""
    return torch.cat([fan_starts(flee, n_starts, 2 * math.pi / 3, N),
                      fan_starts(to_obstacle, max(3, (n_starts + 1) // 2), math.pi / 4, N)], 1)


def inner_problem_starts(prob: HorizonProblem, base: Tensor, n_starts: int = 5, risk_starts: int = 8) -> Tensor:
    """Cold starts of one single optimisation ``prob`` built as the experts build them: a fan around
    ``base`` (plus the zig-zag start for the pursuer, and the scattered starts where his risk is on near the
    obstacle: ``GSOptions.risk_starts``; the obstacle fan for E_d). Used by the SLSQP comparisons so that they
    exercise the production starts."""
    N = prob.N
    if prob.kind == "deceptive":
        to_obs = torch.atan2(prob.w_end[:, 1] - prob.x0[:, 1], prob.w_end[:, 0] - prob.x0[:, 0])
        return deceptive_starts(base, to_obs, n_starts, N)
    spread = math.pi / 2 if prob.kind == "pursuer" else 2 * math.pi / 3
    starts = fan_starts(base, n_starts, spread, N)
    if prob.kind == "pursuer":
        starts = torch.cat([starts, zigzag_start(prob.x0, prob.target, prob.step, N)], 1)
        if risk_starts and prob.spec.risk:
            sc = scatter_starts(base, risk_starts, N)
            far = ~risk_near(prob)  # rows without the scattered starts repeat their first start (pruned at once)
            sc[far] = starts[far, :1]
            starts = torch.cat([starts, sc], 1)
    return starts


def solve_deceptive(
    info: TensorDict, opts: GSOptions, alpha_o: float, alpha_d: float, warm_e: Tensor | None = None,
    model: PursuerModel = pure_pursuit_rollout,
) -> GameSolution:
    """E_d for ``B`` decisions (one multi-start optimisation; ``sweeps = 1``)."""
    N, B = opts.N, info.shape[0]
    info = _plain(info)
    dev, dt_ = info["x_e"].device, info["x_e"].dtype
    ao = torch.full((B,), float(alpha_o), dtype=dt_, device=dev)
    ad = torch.full((B,), float(alpha_d), dtype=dt_, device=dev)
    prob = deceptive_problem(info, opts, ao, ad, model)
    flee = _heading(info["x_p"], info["x_e"])
    starts = deceptive_starts(flee, _heading(info["x_e"], prob.w_end), opts.n_starts, N)
    if warm_e is not None:
        ok = ~torch.isnan(warm_e).any(-1)
        w = torch.where(ok.unsqueeze(-1), warm_e, flee.unsqueeze(-1).expand(B, N))
        starts = torch.cat([w.unsqueeze(1), starts], 1)
    res, fe = solve_multistart(prob, starts, opts.solver or SolverOptions(), opts.viol_tol)
    th_e = res.theta
    xh = prob.pursuit_path(th_e)
    ones = torch.ones(B, dtype=torch.bool, device=dev)
    obj = prob.objective(th_e)
    sol = _finish(info, opts, "evader", torch.zeros(B, N, dtype=dt_, device=dev), th_e, res.converged, ones.long(),
                  ones, fe, objective=obj)
    sol.lookahead_p = xh
    sol.value = obj
    sol.stalled = res.stalled
    sol.capped_starts = res.capped
    return sol
