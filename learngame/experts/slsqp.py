"""SciPy SLSQP reference (the nearest analogue of the paper's fmincon) for the same inner problems.

Independent of the torch solver: SLSQP (``scipy.optimize.minimize(method="SLSQP")``) runs per instance
and per start, on the EXACT (unsmoothed) objective :meth:`HorizonProblem.objective` and the game's
``constraint_g`` at the samples, with gradients from plain autograd (not the closed forms of
:mod:`learngame.experts.problems`). ``scipy`` is imported lazily.

:func:`slsqp_solve` solves the single optimisations (pursuer argmin, evader argmax, E_d argmax);
:func:`slsqp_game` / :func:`slsqp_deceptive` make whole decisions (Algorithm 1 with SLSQP inner solves)
for the benchmark.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDict

from learngame.experts.gauss_seidel import (
    GSOptions,
    _heading,
    _seq_change,
    deceptive_problem,
    evader_problem,
    fan_starts,
    plan_positions,
    pursuer_problem,
)
from learngame.experts.problems import HorizonProblem
from learngame.game.dynamics import constraint_g


@dataclass
class SLSQPResult:
    theta: np.ndarray
    """``[M, N]`` best headings."""
    objective: np.ndarray
    """``[M]`` objective in the game's own sense (min for the pursuer, max otherwise)."""
    violation: np.ndarray
    """``[M]`` largest sample-constraint violation."""
    feasible: np.ndarray
    nfev: np.ndarray
    """``[M]`` objective evaluations over all starts."""


class _Instance:
    """Value/gradient and constraint/Jacobian callbacks of one instance, with a one-point cache."""

    def __init__(self, prob: HorizonProblem):
        self.prob = prob
        self.sign = -1.0 if prob.maximise else 1.0
        self.r = torch.sqrt(prob.r2)
        self._xf = None
        self._xc = None
        self.nfev = 0

    def _t(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, dtype=self.prob.w.dtype).reshape(1, -1).requires_grad_(True)

    def _eval_f(self, x):
        if self._xf is None or not np.array_equal(x, self._xf):
            th = self._t(x)
            f = self.sign * self.prob.objective(th)[0]
            (g,) = torch.autograd.grad(f, th)
            self._xf, self._f, self._g = x.copy(), float(f.detach()), g[0].numpy().astype(float)
            self.nfev += 1
        return self._f, self._g

    def fun(self, x):
        return self._eval_f(x)[0]

    def jac(self, x):
        return self._eval_f(x)[1]

    def _eval_c(self, x):
        if self._xc is None or not np.array_equal(x, self._xc):
            th = self._t(x)
            X = self.prob.positions(th)
            c = -constraint_g(X, self.prob.w, self.r.unsqueeze(-1))[0]  # SLSQP wants c >= 0
            N = c.shape[0]
            (J,) = torch.autograd.grad(c, th, torch.eye(N, dtype=c.dtype), is_grads_batched=True)
            self._xc, self._c, self._J = x.copy(), c.detach().numpy().astype(float), J[:, 0].numpy().astype(float)
        return self._c, self._J

    def cons(self, x):
        return self._eval_c(x)[0]

    def cons_jac(self, x):
        return self._eval_c(x)[1]


def slsqp_solve(
    prob: HorizonProblem, starts: np.ndarray | torch.Tensor, viol_tol: float = 1e-6, maxiter: int = 200,
    ftol: float = 1e-12,
) -> SLSQPResult:
    """Solve each of the ``M`` problems from each of its starts ``[M, K, N]``; keep the best feasible."""
    from scipy.optimize import minimize

    starts = np.asarray(starts.detach().cpu() if isinstance(starts, torch.Tensor) else starts, dtype=float)
    M, K, N = starts.shape
    out_th = np.zeros((M, N))
    out_f = np.zeros(M)
    out_v = np.zeros(M)
    out_ok = np.zeros(M, dtype=bool)
    nfev = np.zeros(M, dtype=int)
    for m in range(M):
        inst = _Instance(prob.subset(torch.tensor([m])))
        best = None
        for k in range(K):
            res = minimize(
                inst.fun, starts[m, k], jac=inst.jac, method="SLSQP",
                constraints=[{"type": "ineq", "fun": inst.cons, "jac": inst.cons_jac}],
                options={"maxiter": maxiter, "ftol": ftol},
            )
            x = res.x
            viol = max(0.0, float(-inst.cons(x).min()))
            val = inst.fun(x)
            key = (viol > viol_tol, val if viol <= viol_tol else viol)
            if best is None or key < best[0]:
                best = (key, x.copy(), val, viol)
        _, x, val, viol = best
        out_th[m], out_f[m], out_v[m], out_ok[m] = x, inst.sign * val, viol, viol <= viol_tol
        nfev[m] = inst.nfev
    return SLSQPResult(out_th, out_f, out_v, out_ok, nfev)


def reference_starts(base: torch.Tensor, N: int, n_fan: int, spread: float, n_random: int, seed: int = 0) -> torch.Tensor:
    """The torch solver's fan of constant headings plus ``n_random`` uniformly random heading sequences."""
    fan = fan_starts(base, n_fan, spread, N)
    if n_random <= 0:
        return fan
    g = torch.Generator().manual_seed(seed)
    rnd = (torch.rand(base.shape[0], n_random, N, generator=g, dtype=base.dtype) * 2 - 1) * math.pi
    return torch.cat([fan, rnd.to(base.device)], 1)


def slsqp_game(info: TensorDict, opts: GSOptions, deciding: str, n_random: int = 0) -> dict[str, np.ndarray]:
    """Algorithm 1 with SLSQP inner solves for each row of ``info`` (cold start; same sweeps/tests as the
    torch version). Returns the deciding player's headings, the opponent's, sweeps and converged."""
    B, N = info.shape[0], opts.N
    th_p = np.zeros((B, N))
    th_e = np.zeros((B, N))
    sweeps = np.zeros(B, dtype=int)
    conv = np.zeros(B, dtype=bool)
    for b in range(B):
        sub = info[b : b + 1]
        te = _heading(sub["x_p"], sub["x_e"]).unsqueeze(-1).expand(1, N).clone()
        tp = None
        for j in range(1, opts.max_sweeps + 1):
            xe_end = plan_positions(sub["x_e"], te, sub["v_c"], sub["dt"])[:, -1]
            pp = pursuer_problem(sub, xe_end, opts, with_risk=deciding == "pursuer")
            st = fan_starts(_heading(sub["x_p"], xe_end), opts.n_starts, math.pi / 2, N) if j == 1 else tp.unsqueeze(1)
            tp_new = torch.as_tensor(slsqp_solve(pp, st).theta, dtype=te.dtype)
            xp_end = plan_positions(sub["x_p"], tp_new, sub["u_c"], sub["dt"])[:, -1]
            pe = evader_problem(sub, xp_end, opts, true_world=deciding == "evader")
            st = torch.cat([te.unsqueeze(1), fan_starts(_heading(xp_end, sub["x_e"]), opts.n_starts, 2 * math.pi / 3, N)],
                           1) if j == 1 else te.unsqueeze(1)
            te_new = torch.as_tensor(slsqp_solve(pe, st).theta, dtype=te.dtype)
            done = j >= 2 and bool(
                (_seq_change(tp_new, tp, sub["u_c"]) <= opts.tol).all() & (_seq_change(te_new, te, sub["v_c"]) <= opts.tol).all()
            )
            tp, te = tp_new, te_new
            sweeps[b] = j
            if done:
                conv[b] = True
                break
        th_p[b], th_e[b] = tp[0].numpy(), te[0].numpy()
    return {"theta_p": th_p, "theta_e": th_e, "sweeps": sweeps, "converged": conv}


def slsqp_deceptive(info: TensorDict, opts: GSOptions, alpha_o: float, alpha_d: float, n_random: int = 0) -> SLSQPResult:
    """E_d decisions by SLSQP from the torch solver's starts (plus ``n_random`` random ones)."""
    B, N = info.shape[0], opts.N
    dt_ = info["x_e"].dtype
    prob = deceptive_problem(info, opts, torch.full((B,), float(alpha_o), dtype=dt_),
                             torch.full((B,), float(alpha_d), dtype=dt_))
    flee = _heading(info["x_p"], info["x_e"])
    to_obs = _heading(info["x_e"], prob.w_end)
    starts = torch.cat([reference_starts(flee, N, opts.n_starts, 2 * math.pi / 3, n_random),
                        fan_starts(to_obs, 3, math.pi / 4, N)], 1)
    return slsqp_solve(prob, starts)


GAMES = ("P_o", "P_r_cartesian", "P_r_polar", "E_o", "E_d")


def random_info(game: str, B: int, seed: int = 0, dtype: torch.dtype = torch.float64) -> TensorDict:
    """Random decision instances for ``game``: scenarios from ``sample_params`` (default
    :class:`DistributionConfig`, its uncertainty model / Q restricted per game), current time uniform in
    ``[0, 5]``, current positions uniform in the start boxes and clear of the obstacle the deciding
    player's constraint uses (rejection), the evader info set (it holds everything; the pursuer's
    problems only read his keys)."""
    from learngame.config import DistributionConfig, ScenarioConfig
    from learngame.game.dynamics import nominal_obstacle as nom
    from learngame.game.dynamics import true_obstacle as tru
    from learngame.scenario import sample_params

    models = {"P_r_cartesian": [["rho_1", "rho_2"], ["rho_1"], ["rho_2"]], "P_r_polar": [["speed"], ["heading"],
              ["speed", "heading"]]}.get(game, [["rho_1", "rho_2"]])
    dist = DistributionConfig(uncertainty_models=models, Q_zero_prob=1.0 if game == "P_o" else 0.0, Q=(0.2, 2.0))
    g = torch.Generator().manual_seed(seed)
    p = sample_params(dist, ScenarioConfig(), B, g, dtype=dtype)
    t = 5 * torch.rand(B, generator=g, dtype=dtype)
    x_p = torch.empty(B, 2, dtype=dtype)
    x_e = torch.empty(B, 2, dtype=dtype)
    todo = torch.ones(B, dtype=torch.bool)
    w_p = nom(p["x_w0"], p["rho_bar"], t)
    w_e = tru(p["x_w0"], p["rho"], t)
    lo_p, hi_p = torch.tensor([-1.0, -2.0], dtype=dtype), torch.tensor([3.0, 2.0], dtype=dtype)
    lo_e, hi_e = torch.tensor([0.5, -2.0], dtype=dtype), torch.tensor([5.0, 2.0], dtype=dtype)
    for _ in range(1000):
        cp = lo_p + (hi_p - lo_p) * torch.rand(B, 2, generator=g, dtype=dtype)
        ce = lo_e + (hi_e - lo_e) * torch.rand(B, 2, generator=g, dtype=dtype)
        r = p["r_o"] + 0.05
        ok = (
            ((cp - w_p).norm(dim=-1) > r) & ((cp - w_e).norm(dim=-1) > r) & ((ce - w_e).norm(dim=-1) > r)
            & ((ce - w_p).norm(dim=-1) > r) & ((cp - ce).norm(dim=-1) > p["eps"])
        )
        take = todo & ok
        x_p = torch.where(take.unsqueeze(-1), cp, x_p)
        x_e = torch.where(take.unsqueeze(-1), ce, x_e)
        todo &= ~ok
        if not bool(todo.any()):
            break
    keys = ("x_w0", "rho_bar", "u_c", "v_c", "eps", "r_o", "dt", "Q", "polar", "rho")
    data = {k: p[k] for k in keys}
    data.update({"x_p": x_p, "x_e": x_e, "t": t})
    return TensorDict(data, batch_size=[B])


def random_inner_problems(game: str, B: int, N: int = 10, seed: int = 0, dtype: torch.dtype = torch.float64,
                          objective: str = "paper"):
    """``(problem, base heading)`` for ``B`` random single optimisations of ``game`` (see :data:`GAMES`):
    the opponent's planned endpoint is drawn uniformly within his reach; with ``objective="capture"`` (pursuer
    and evader kinds) his planned path is a random heading sequence from his position instead."""
    info = random_info(game, B, seed, dtype)
    opts = GSOptions(N=N, objective=objective)
    g = torch.Generator().manual_seed(seed + 1)
    ang = 2 * math.pi * torch.rand(B, generator=g, dtype=dtype)
    rad = torch.rand(B, generator=g, dtype=dtype).sqrt()
    unit = torch.stack([torch.cos(ang), torch.sin(ang)], -1) * rad.unsqueeze(-1)
    if game.startswith("P"):
        target = info["x_e"] + unit * (info["v_c"] * info["dt"] * N).unsqueeze(-1)
        prob = pursuer_problem(info, target, opts, with_risk=True)
        base = _heading(info["x_p"], target)
    elif game == "E_o":
        target = info["x_p"] + unit * (info["u_c"] * info["dt"] * N).unsqueeze(-1)
        prob = evader_problem(info, target, opts, true_world=True)
        base = _heading(target, info["x_e"])
    elif game == "E_d":
        prob = deceptive_problem(info, opts, torch.zeros(B, dtype=dtype), torch.ones(B, dtype=dtype))
        base = _heading(info["x_p"], info["x_e"])
    else:
        raise ValueError(f"unknown game {game!r}; choose from {GAMES}")
    if prob.path is not None:  # the capture payoff: a random opponent path (heading sequence) near the line of sight
        opp, speed = (info["x_e"], info["v_c"]) if game.startswith("P") else (info["x_p"], info["u_c"])
        head = _heading(opp, prob.x0) + math.pi * (game.startswith("P"))
        th = head.unsqueeze(-1) + 0.8 * torch.randn(B, N, generator=g, dtype=dtype)
        prob.path = plan_positions(opp, th, speed, info["dt"])
        prob.target = prob.path[:, -1]
        base = _heading(prob.x0, prob.target) if game.startswith("P") else _heading(prob.target, prob.x0)
    return prob, base
