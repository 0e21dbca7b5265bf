"""The inner solver: modified Newton, the numba CPU backend against the torch one, pruning, warm starts,
honest diagnostics, the compilable iteration, and Gauss-Seidel's choice of the best visited iterate."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from learngame.experts.linalg import modified_newton
from learngame.experts.numba_backend import kernels as ck
from learngame.experts.problems import derivs
from learngame.experts.strategies import DeceptiveSettings, RHCSettings
from learngame.experts.torch_backend.gauss_seidel import GSOptions, inner_problem_starts, solve_game
from learngame.experts.torch_backend.solver import SolverOptions, _iteration_fn, numba_rows, solve_multistart

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.fixtures.slsqp import GAMES, random_info, random_inner_problems  # noqa: E402

D = torch.float64
TORCH = SolverOptions(backend="torch", compile=False)
NUMBA = SolverOptions(backend="numba")


def _starts(game, prob, base):
    return inner_problem_starts(prob, base, (DeceptiveSettings() if game == "E_d" else RHCSettings()).n_starts)


def test_modified_newton_is_newton_on_positive_definite_and_descends_with_negative_curvature():
    g = torch.Generator().manual_seed(0)
    A = torch.randn(64, 8, 8, generator=g, dtype=D)
    grad = torch.randn(64, 8, generator=g, dtype=D)
    H = A @ A.transpose(-1, -2) + 0.5 * torch.eye(8, dtype=D)
    step, ncv = modified_newton(grad, H)
    torch.testing.assert_close(step, -torch.linalg.solve(H, grad), rtol=1e-10, atol=1e-12)
    assert bool((ncv == 0).all())
    Hs = A + A.transpose(-1, -2)  # indefinite
    step, ncv = modified_newton(grad, Hs)
    assert bool(((step * grad).sum(-1) < 0).all())  # a descent direction everywhere
    has = (ncv != 0).any(-1)
    assert bool(has.all())
    curv = (ncv.unsqueeze(-2) @ Hs @ ncv.unsqueeze(-1)).squeeze()
    assert bool((curv < 0).all()) and bool(((ncv * grad).sum(-1) <= 0).all())
    torch.testing.assert_close(torch.linalg.vector_norm(ncv, dim=-1), torch.ones(64, dtype=D))


CAPTURE = ("P_r_cartesian", "E_o")
"""Games also checked with the capture-aware payoff (``objective: capture``)."""
KERNEL_CASES = [(g, "paper") for g in GAMES] + [(g, "capture") for g in CAPTURE]


@pytest.mark.parametrize("game,objective", KERNEL_CASES)
def test_numba_kernels_equal_the_torch_problem_functions(game, objective):
    """Objective, gradient, Hessian and the modified Newton step of the numba backend == the torch closed
    forms (which tests/experts/test_experts.py checks against autograd of learngame.game)."""
    M, N = 16, 7
    prob, base = random_inner_problems(game, M, N=N, seed=3, objective=objective)
    prob.smooth = torch.full((M,), 1e-3, dtype=D)
    if game == "E_d":
        prob.alpha_o = torch.rand(M, generator=torch.Generator().manual_seed(1), dtype=D)
        prob.pp_smooth = torch.full((M,), 1e-2, dtype=D)
    g = torch.Generator().manual_seed(4)
    theta = base.unsqueeze(-1) + 0.8 * torch.randn(M, N, generator=g, dtype=D)
    lam = torch.rand(M, N, generator=g, dtype=D)
    mu = torch.full((M,), 30.0, dtype=D)
    # torch: L_A = F + AL penalty, derivatives by the solver's own pieces
    from learngame.experts.torch_backend.solver import _al_terms

    T = prob.tensors()
    alv, GX, HX, _ = _al_terms(T, prob.positions(theta), lam, mu, prob.r2)
    f, grad, hess = derivs(prob.spec, T, theta, GX, HX)
    step, ncv = modified_newton(grad, hess)
    data = numba_rows(prob)
    out = [np.zeros(M), np.zeros((M, N)), np.zeros((M, N, N)), np.zeros((M, N)), np.zeros((M, N))]
    ck.derivs_rows(ck.KIND_CODES[prob.kind], prob.spec.risk, ck.RELEVANCE_CODES[prob.relevance_name], data,
                   prob.smooth.numpy(), prob.pp_smooth.numpy(), data.r2, lam.numpy(), mu.numpy(), theta.numpy(), *out)
    L, gr, he, st, nc = (torch.from_numpy(x) for x in out)
    torch.testing.assert_close(L, f + alv, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(gr, grad, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(he, hess, rtol=1e-9, atol=1e-9)
    torch.testing.assert_close(st, step, rtol=1e-7, atol=1e-8)
    torch.testing.assert_close(nc, ncv, rtol=1e-7, atol=1e-8)
    # exact objective and violation
    ex, sm, vi, kink, chase = (np.zeros(M) for _ in range(5))
    ck._evaluate_rows(ck.KIND_CODES[prob.kind], prob.spec.risk, ck.RELEVANCE_CODES[prob.relevance_name], np.arange(M),
                      data, prob.smooth.numpy(), prob.pp_smooth.numpy(), theta.numpy(), ex, sm, vi, kink, chase)
    torch.testing.assert_close(torch.from_numpy(ex), prob.objective(theta), rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(torch.from_numpy(sm), prob.value(theta) * (1.0 if game.startswith("P") else 1.0),
                               rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(torch.from_numpy(kink), prob.kink_distance(theta), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("game,objective", KERNEL_CASES)
def test_numba_and_torch_backends_find_the_same_solutions(game, objective):
    """The same algorithm: the same optima (up to rounding) and nearly the same iteration counts."""
    prob, base = random_inner_problems(game, 24, N=8, seed=21, objective=objective)
    starts = _starts(game, prob, base)
    rt, ft = solve_multistart(prob, starts, TORCH)
    rn, fn = solve_multistart(prob, starts, NUMBA)
    assert bool((ft == fn).all())
    ot, on = prob.objective(rt.theta), prob.objective(rn.theta)
    same = (ot - on).abs() <= 1e-7 * (1 + ot.abs())
    assert int(same.sum()) >= 22, (ot - on)
    assert float((rt.iters == rn.iters).double().mean()) >= 0.8
    assert float(rn.violation.max()) <= 1e-6


def test_duplicate_starts_are_pruned_and_cost_nothing_more():
    prob, base = random_inner_problems("E_o", 6, N=8, seed=2)
    one = _starts("E_o", prob, base)[:, :1]
    r1, _ = solve_multistart(prob, one, NUMBA)
    r4, _ = solve_multistart(prob, one.expand(-1, 4, -1).contiguous(), NUMBA)
    torch.testing.assert_close(r4.theta, r1.theta)
    assert bool((r4.pruned == 3).all())
    assert bool((r4.iters <= r1.iters + 3 * SolverOptions().check_every).all())
    # absent starts (start_mask) are never solved
    mask = torch.tensor([[True, False, False, False]]).expand(6, -1)
    rm, _ = solve_multistart(prob, one.expand(-1, 4, -1).contiguous(), NUMBA, start_mask=mask)
    torch.testing.assert_close(rm.theta, r1.theta)
    assert bool((rm.iters == r1.iters).all())
    for opts in (TORCH,):
        rt, _ = solve_multistart(prob, one.expand(-1, 4, -1).contiguous(), opts, start_mask=mask)
        torch.testing.assert_close(prob.objective(rt.theta), prob.objective(r1.theta))


def test_warm_multipliers_and_penalties_make_a_resolve_cheap():
    prob, base = random_inner_problems("P_r_cartesian", 32, N=10, seed=8)
    starts = _starts("P_r_cartesian", prob, base)
    cold, _ = solve_multistart(prob, starts, NUMBA)
    warm, _ = solve_multistart(prob, cold.theta.unsqueeze(1), NUMBA, lam0=cold.lam, mu0=cold.mu)
    assert float(warm.iters.double().mean()) < 0.25 * float(cold.iters.double().mean())
    oc, ow = prob.objective(cold.theta), prob.objective(warm.theta)
    assert bool((ow <= oc + 1e-8 * (1 + oc.abs())).all())  # the same point, or a little further down
    assert float(((ow - oc).abs() <= 1e-6 * (1 + oc.abs())).double().mean()) >= 0.9


def test_diagnostics_are_honest():
    """converged = certified KKT; a stall and the iteration cap are reported as such, never as converged."""
    prob, base = random_inner_problems("E_d", 40, N=10, seed=13)
    starts = _starts("E_d", prob, base)
    res, _ = solve_multistart(prob, starts, NUMBA)
    assert not bool((res.converged & res.stalled).any())
    capped, _ = solve_multistart(prob, starts, SolverOptions(backend="numba", max_iter=3))
    assert bool((capped.capped > 0).all())  # every instance had starts cut short, and says so
    assert float(capped.converged.double().mean()) < float(res.converged.double().mean())


@pytest.mark.parametrize("method", ["trust_region", "line_search"])
def test_the_torch_iteration_is_one_graph(method):
    """fullgraph tracing (no graph break: no host sync, no data-dependent control flow in the iteration);
    the traced iteration computes what the eager one does."""
    prob, base = random_inner_problems("P_r_cartesian", 3, N=4, seed=5)
    starts = _starts("P_r_cartesian", prob, base)
    K = starts.shape[1]
    big = prob.repeat(K)
    M = big.M
    S = {"theta": starts.reshape(M, 4).clone(), "lam": torch.zeros(M, 4, dtype=D), "mu": torch.full((M,), 10.0, dtype=D),
         "prev_viol": torch.full((M,), math.inf, dtype=D), "omega": torch.full((M,), 1e-2, dtype=D),
         "stall": torch.zeros(M, dtype=torch.long), "iters": torch.zeros(M, dtype=torch.long),
         "converged": torch.zeros(M, dtype=torch.bool), "stalled": torch.zeros(M, dtype=torch.bool),
         "active": torch.ones(M, dtype=torch.bool), "pruned": torch.zeros(M, dtype=torch.bool),
         "radius": torch.ones(M, dtype=D)}
    extra = (3.0, 1e9, 0.1) if method == "trust_region" else (1.0, 1e9)
    args = (big.spec, big.tensors(), big.r2 + 1e-7, S, 1.5e-7, 1e-10, *extra)
    eager = _iteration_fn(big.spec, False, torch.device("cpu"), method=method)(*args)
    traced = _iteration_fn(big.spec, True, torch.device("cpu"), backend="aot_eager", method=method)(*args)
    for k in eager:
        torch.testing.assert_close(traced[k], eager[k], rtol=1e-12, atol=1e-12)


def _cycling_instance():
    """A P_r decision on which Gauss-Seidel runs into a 2-cycle (found among random decision states)."""
    info = random_info("P_r_cartesian", 256, seed=0)
    sol = solve_game(info, GSOptions(N=10), "pursuer")
    idx = (sol.cycled & (sol.sweeps >= 6)).nonzero().squeeze(-1)
    assert idx.numel() > 0
    return info[idx[:1]], int(sol.sweeps[idx[0]])


def test_best_visited_iterate_does_not_depend_on_the_parity_of_the_sweep_cap():
    info, j_cycle = _cycling_instance()
    caps = (j_cycle - 2, j_cycle - 1)  # both stop before the cycle is detected, inside the cycle
    last = [solve_game(info, GSOptions(N=10, max_sweeps=c, select="last"), "pursuer").theta_p for c in caps]
    best = [solve_game(info, GSOptions(N=10, max_sweeps=c), "pursuer") for c in caps]
    assert float((last[0] - last[1]).abs().max()) > 1e-3  # the literal rule flips with the cap's parity
    torch.testing.assert_close(best[0].theta_p, best[1].theta_p)  # the game's value does not
    # and the returned plan is at least as good, by the game's value, as every visited iterate
    sol = solve_game(info, GSOptions(N=10), "pursuer")
    lit = solve_game(info, GSOptions(N=10, select="last"), "pursuer")
    assert float(sol.value[0]) <= float(lit.value[0]) + 1e-12


@pytest.mark.parametrize("game,deciding", [("P_r_cartesian", "pursuer"), ("E_o", "evader")])
def test_gauss_seidel_on_numba_equals_the_torch_loop(game, deciding):
    """The compiled decision loop (numba_backend.games) makes the same decisions as the torch Gauss-Seidel loop."""
    B, N = 24, 8
    info = random_info(game, B, seed=7)
    g = torch.Generator().manual_seed(2)
    warm_p = torch.randn(B, N, generator=g, dtype=D)
    warm_p[::3] = float("nan")
    warm_e = torch.randn(B, N, generator=g, dtype=D)
    warm_e[1::4] = float("nan")
    for wp, we in ((None, None), (warm_p, warm_e)):
        a = solve_game(info, GSOptions(N=N, solver=TORCH), deciding, wp, we)
        b = solve_game(info, GSOptions(N=N, solver=NUMBA), deciding, wp, we)
        same = ((a.theta_p - b.theta_p).abs().amax(-1) < 1e-6) & ((a.theta_e - b.theta_e).abs().amax(-1) < 1e-6)
        assert int(same.sum()) >= B - 2
        assert bool((a.sweeps == b.sweeps)[same].all()) and bool((a.chosen_sweep == b.chosen_sweep)[same].all())
        torch.testing.assert_close(a.value[same], b.value[same], rtol=1e-9, atol=1e-9)
        assert bool((a.feasible == b.feasible).all())


def test_both_backends_reproduce_the_stored_parity_set():
    """The parity contract (``tests/fixtures/parity.py``): on a stored set over all five inner games and the
    Gauss-Seidel loop (P_o, P_r Cartesian and polar, E_o; cold and warm) and E_d, the numba backend reproduces the
    stored decisions and the torch backend makes the same ones: equal values everywhere, and equal plans except
    where the optimum is a continuum of equal-value plans (E_d's pure deception; P_o's reachable targets)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
    from tests.fixtures import parity

    stored = parity.load()
    assert max(parity.compare(parity.compute("numba"), stored).values()) <= 1e-9
    torch_now = parity.compute("torch")
    diff = parity.compare(torch_now, stored)
    for key, d in diff.items():
        if key.endswith(("_objective", "_value")):
            assert d <= 1e-7, (key, d)
        elif "theta" in key and "E_d" not in key and not key.startswith("inner_P_o"):
            assert d <= 1e-5, (key, d)
