"""RHC experts: closed-form derivatives vs autograd, torch solver vs SciPy SLSQP, Algorithm 1, strategies."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch

from learngame.experts.strategies import DeceptiveSettings, RHCSettings
from learngame.experts.torch_backend.gauss_seidel import (
    GSOptions,
    evader_problem,
    inner_problem_starts,
    plan_positions,
    pursuer_problem,
    solve_deceptive,
    solve_game,
)
from learngame.experts.torch_backend.solver import solve_multistart
from learngame.game.config import ScenarioConfig
from learngame.game.dynamics import heading_to_velocity, rollout_positions
from learngame.game.info import pursuer_info
from learngame.game.scenario import scenario_params
from learngame.game.sensitivity import rhc_risk
from learngame.infra.config import ConfigError
from learngame.simulate import simulate, summarize
from learngame.strategies.registry import make_strategy

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from tests.fixtures.slsqp import GAMES, random_info, random_inner_problems, reference_starts, slsqp_solve  # noqa: E402

D = torch.float64


def _autograd_derivs(fun, theta):
    th = theta.detach().requires_grad_(True)
    f = fun(th)
    (g,) = torch.autograd.grad(f.sum(), th, create_graph=True)
    H = torch.stack([torch.autograd.grad(g[:, j].sum(), th, retain_graph=True)[0] for j in range(th.shape[1])], 1)
    return f.detach(), g.detach(), H.detach()


@pytest.mark.parametrize("game,objective", [("P_r_cartesian", "paper"), ("P_r_polar", "paper"), ("E_o", "paper"),
                                            ("E_d", "paper"), ("P_r_cartesian", "capture"), ("E_o", "capture")])
def test_closed_form_derivatives_match_autograd_of_game_functions(game, objective):
    """Heading gradient/Hessian (closed form) == autograd of the exact objective (rhc_risk, rollouts)."""
    prob, base = random_inner_problems(game, 12, N=6, seed=5, objective=objective)
    prob.smooth = torch.zeros(12, dtype=D)
    if game == "E_d":
        prob.alpha_o = torch.rand(12, dtype=D)
    theta = base.unsqueeze(-1) + 0.7 * torch.randn(12, 6, dtype=D)
    sign = -1.0 if prob.maximise else 1.0
    f_ref, g_ref, H_ref = _autograd_derivs(lambda th: sign * prob.objective(th), theta)
    zeros = torch.zeros(12, 6, 2, dtype=D)
    f, g, H = prob.derivs(theta, zeros, torch.zeros(12, 6, 2, 2, dtype=D))
    torch.testing.assert_close(f, f_ref, rtol=1e-10, atol=1e-12)
    torch.testing.assert_close(g, g_ref, rtol=1e-8, atol=1e-10)
    torch.testing.assert_close(H, H_ref, rtol=1e-7, atol=1e-9)
    if game.startswith("P"):
        # the solver's risk value is the shared rhc_risk
        X = prob.positions(theta)
        R = rhc_risk(X, prob.w, prob.rho_bar, prob.t_h, prob.r_o, prob.Q, prob.polar, prob.relevance_name)
        torch.testing.assert_close(prob.risk(X), R)


@pytest.mark.parametrize("game", GAMES)
def test_torch_solver_matches_slsqp(game):
    """Best-of-starts objective within 1e-3 (relative, floor 0.1) of SLSQP's best, feasible to 1e-6."""
    M, N = 8, 6
    prob, base = random_inner_problems(game, M, N=N, seed=11)
    spread = math.pi / 2 if game.startswith("P") else 2 * math.pi / 3
    # the experts' own cold starts (their default counts)
    starts = inner_problem_starts(prob, base, (DeceptiveSettings() if game == "E_d" else RHCSettings()).n_starts)
    res, feas = solve_multistart(prob, starts)
    ours = prob.objective(res.theta)
    ref = slsqp_solve(prob, reference_starts(base, N, 3, spread, 2, seed=3), maxiter=100)
    assert bool(feas.all()) and float(res.violation.max()) <= 1e-6
    refv = torch.as_tensor(ref.objective, dtype=D)
    sgn = 1.0 if game.startswith("P") else -1.0
    gap = sgn * (ours - refv) / refv.abs().clamp_min(0.1)
    assert int((gap > 1e-3).sum()) <= 1, gap


def test_gauss_seidel_returns_a_fixed_point():
    """Converged decisions: one more pair of best responses moves neither plan by more than tol."""
    info = random_info("P_r_cartesian", 6, seed=2)
    opts = GSOptions(N=6, n_starts=3)
    sol = solve_game(info, opts, "pursuer")
    assert bool(sol.converged.all()) and bool(sol.feasible.all())
    assert bool((sol.sweeps >= 2).all()) and bool((sol.sweeps <= opts.max_sweeps).all())
    xe_end = plan_positions(info["x_e"], sol.theta_e, info["v_c"], info["dt"])[:, -1]
    res_p, _ = solve_multistart(pursuer_problem(info, xe_end, opts, True), sol.theta_p.unsqueeze(1))
    xp_end = plan_positions(info["x_p"], res_p.theta, info["u_c"], info["dt"])[:, -1]
    res_e, _ = solve_multistart(evader_problem(info, xp_end, opts, False), sol.theta_e.unsqueeze(1))
    for new, old, s in ((res_p.theta, sol.theta_p, info["u_c"]), (res_e.theta, sol.theta_e, info["v_c"])):
        dv = heading_to_velocity(new, s) - heading_to_velocity(old, s)
        assert float(dv.flatten(1).norm(dim=-1).max()) <= 2 * opts.tol


def test_infeasible_decision_is_flagged():
    info = random_info("E_o", 3, seed=4)
    t = info["t"]
    # put the evader at the centre of the true obstacle: no plan can be feasible
    info["x_e"] = info["x_w0"] + info["rho"] * t.unsqueeze(-1)
    sol = solve_game(info, GSOptions(N=4, n_starts=1, max_sweeps=2), "evader")
    assert not bool(sol.feasible.any())
    assert bool((sol.violation > 1e-3).all())


def test_plans_accepted_as_feasible_satisfy_the_strict_constraint():
    """The referee's collision test is strict (|x - x_w| < r_o): an accepted plan may not touch it."""
    from learngame.experts.torch_backend.solver import SolverOptions
    from learngame.game.dynamics import constraint_g, true_obstacle

    # An iteration cap leaves some solves unconverged, slightly outside the solver's internal tightening.
    info = random_info("E_o", 64, seed=9)
    opts = GSOptions(N=6, n_starts=2, solver=SolverOptions(max_iter=20))
    sol = solve_deceptive(info, opts, 0.0, 1.0)
    t_h = info["t"].unsqueeze(-1) + info["dt"].unsqueeze(-1) * torch.arange(1, 7, dtype=D)
    w = true_obstacle(info["x_w0"].unsqueeze(1), info["rho"].unsqueeze(1), t_h)
    g = constraint_g(sol.lookahead_e, w, info["r_o"].unsqueeze(-1))
    assert bool(sol.feasible.any())
    assert float(g[sol.feasible].max()) <= 0.0


def test_safe_segments_keep_segments_clear():
    info = random_info("E_o", 16, seed=6)
    sol = solve_deceptive(info, GSOptions(N=6, n_starts=3, safe_segments=True), 0.0, 1.0)
    assert bool(sol.feasible.all())
    assert float(sol.seg_violation.max()) <= 1e-9
    X = rollout_positions(info["x_e"], heading_to_velocity(sol.theta_e, info["v_c"]), info["dt"])
    torch.testing.assert_close(X, sol.lookahead_e)


def test_factories_validate_settings_and_respect_information_sets():
    cfg = ScenarioConfig()
    with pytest.raises(ConfigError, match="pursuer.settings.bogus"):
        make_strategy("pursuer", "rhc", {"bogus": 1}, cfg)
    with pytest.raises(ConfigError, match="evader.settings.N"):
        make_strategy("evader", "deceptive", {"N": 0}, cfg)
    P = make_strategy("pursuer", "rhc", {"N": 5, "n_starts": 3}, cfg)
    params = scenario_params(cfg, 2)
    from learngame.game.info import evader_info
    from learngame.game.referee import initial_state

    state = initial_state(params)
    with pytest.raises(ValueError, match="rho"):
        P.act(evader_info(state, params))  # holds the true rho: not his information set
    out = P.act(pursuer_info(state, params))
    assert out["action"].shape == (2, 2) and out["lookahead"].shape == (2, 5, 2)
    assert out["lookahead_opponent"].shape == (2, 5, 2)
    torch.testing.assert_close(out["action"].norm(dim=-1), params["u_c"])
    assert P.last_stats["converged"].shape == (2,)
    P.reset(pursuer_info(state, params), torch.tensor([True, False]))
    assert bool(torch.isnan(P._warm_p[0]).all()) and not bool(torch.isnan(P._warm_p[1]).any())


def test_paper_case_doc_colli_pursuer_collides():
    """Fig. DOC_colli (scenario defaults, Q = 0, P_o vs E_o): the pursuer hits the true obstacle."""
    cfg = ScenarioConfig(Q=0.0, t_max=2.5)
    P = make_strategy("pursuer", "rhc", {"n_starts": 3}, cfg)
    E = make_strategy("evader", "rhc", {"n_starts": 3}, cfg)
    row = summarize(simulate(scenario_params(cfg, 1), P, E))[0]
    assert row["outcome"] == "pursuer_collision"
    assert 1.0 < row["t_end"] < 2.5
