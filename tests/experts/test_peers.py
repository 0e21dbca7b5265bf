"""Truth checks of the benchmark peers (benchmarks/peers): the numpy closed forms are the torch problems
(to 1e-12) and their derivatives are the finite differences; the peers' starts are the expert's; the SLSQP
peer is feasible and no worse than a plain SLSQP run; CasADi/IPOPT agrees with it (skipped without casadi);
the peer plays a closed-loop game through ``simulate`` like the expert."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.peers import adapter  # noqa: E402
from benchmarks.peers.instances import INNER_GAMES, sample_inner  # noqa: E402
from benchmarks.peers.np_problems import (  # noqa: E402
    PeerOptions,
    deceptive_starts,
    expert_starts,
    fan_starts,
    risk_matrices,
    zigzag_start,
)

pytest.importorskip("scipy")


def _torch_problem(s, p):
    td = adapter.to_tensordict(s.info)
    target = None if s.target is None else torch.as_tensor(s.target)
    return adapter.torch_inner_problem(s.game, td, target, p, s.alpha_o, s.alpha_d)


@pytest.mark.parametrize("N", [5, 10])
@pytest.mark.parametrize("game", INNER_GAMES)
def test_numpy_objective_is_the_torch_objective(game, N):
    s = sample_inner(game, 12, N, seed=3)
    p = PeerOptions(N=N)
    tp = _torch_problem(s, p)
    rng = np.random.default_rng(0)
    # random plans plus plans aimed at the model obstacle (where the risk and the constraints matter)
    th = rng.uniform(-np.pi, np.pi, (s.M, N))
    for m in range(0, s.M, 2):
        pr = s.problem(m, p)
        th[m] = np.arctan2(*(pr.w[-1] - pr.x0)[::-1]) + 0.05 * rng.standard_normal(N)
    ours = np.array([s.problem(m, p).objective(th[m]) for m in range(s.M)])
    ref = adapter.torch_objective(tp, th)
    np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(np.array([s.problem(m, p).r2 for m in range(s.M)]), tp.r2.numpy())
    np.testing.assert_array_equal(np.stack([s.problem(m, p).w for m in range(s.M)]), tp.w.numpy())
    if game.startswith("P_r"):
        P = np.stack([s.problem(m, p).P for m in range(s.M)])
        np.testing.assert_allclose(P, tp.risk_P.numpy(), rtol=1e-12, atol=1e-12)
        risk = ours - np.array([np.hypot(*(s.problem(m, p).positions(th[m])[-1] - s.target[m])) for m in range(s.M)])
        assert risk.max() > 1e-3  # the check exercised the risk term, not only J


def test_risk_matrices_match_torch_for_both_parametrisations():
    rng = np.random.default_rng(1)
    t_h = 0.1 * np.arange(1, 11) + 2.0
    for polar in (False, True):
        rho_bar = rng.normal(size=2) * 0.3
        Q = np.array([[1.3, 0.2], [0.2, 0.7]])
        ours = risk_matrices(rho_bar, t_h, Q, polar)
        w = rng.normal(size=(1, 10, 2))
        ref = adapter.risk_matrices(torch.as_tensor(w), torch.as_tensor(rho_bar)[None], torch.as_tensor(t_h)[None],
                                    torch.as_tensor(Q)[None], torch.tensor([polar]))[0].numpy()
        np.testing.assert_allclose(ours, ref, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("game", INNER_GAMES)
def test_closed_form_derivatives_match_finite_differences(game):
    s = sample_inner(game, 6, 10, seed=4)
    p = PeerOptions(N=10)
    rng = np.random.default_rng(2)
    h = 1e-6
    E = np.eye(10)
    for m in range(s.M):
        pr = s.problem(m, p)
        th = rng.uniform(-np.pi, np.pi, 10)
        f, g = pr.fun_grad(th)
        assert f == pytest.approx(pr.sign * pr.objective(th), rel=1e-13, abs=1e-13)
        fd = np.array([(pr.fun_grad(th + h * e)[0] - pr.fun_grad(th - h * e)[0]) / (2 * h) for e in E])
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-7)
        J = pr.cons_jac(th)
        fdJ = np.stack([(pr.cons(th + h * e) - pr.cons(th - h * e)) / (2 * h) for e in E], 1)
        np.testing.assert_allclose(J, fdJ, rtol=1e-6, atol=1e-7)


def test_peer_starts_are_the_expert_starts():
    base = torch.tensor([0.3, -2.0], dtype=torch.float64)
    for K, spread, N in ((5, np.pi / 2, 10), (9, 2 * np.pi / 3, 5), (2, 1.0, 7), (1, 1.0, 4)):
        ref = adapter.fan_starts(base, K, spread, N).numpy()
        for b in range(2):
            np.testing.assert_allclose(fan_starts(float(base[b]), K, spread, N), ref[b], rtol=0, atol=1e-15)
    x0 = torch.tensor([[0.0, 0.0], [1.0, -1.0]], dtype=torch.float64)
    tgt = torch.tensor([[0.5, 0.2], [4.0, 3.0]], dtype=torch.float64)
    step = torch.tensor([0.1, 0.2], dtype=torch.float64)
    ref = adapter.zigzag_start(x0, tgt, step, 10).numpy()
    for b in range(2):
        np.testing.assert_allclose(zigzag_start(x0[b].numpy(), tgt[b].numpy(), float(step[b]), 10), ref[b], atol=1e-15)
    ref = adapter.deceptive_starts(base, base + 1.0, 9, 10).numpy()
    np.testing.assert_allclose(deceptive_starts(0.3, 1.3, 9, 10), ref[0], atol=1e-15)
    # whole inner start sets, P_r with the scattered starts (near the obstacle) and without (out of reach)
    for N in (5, 10):
        st = sample_inner("P_r_cartesian", 9, N, seed=8)
        p = PeerOptions(N=N)
        tp = adapter.torch_inner_problem("P_r_cartesian", adapter.to_tensordict(st.info), torch.as_tensor(st.target), p)
        base_t = torch.tensor([st.base_heading(m) for m in range(st.M)], dtype=torch.float64)
        ref = adapter.inner_problem_starts(tp, base_t, 5).numpy()
        assert ref.shape[1] == 5 + 1 + p.risk_starts
        for m in range(st.M):
            np.testing.assert_allclose(expert_starts(st.problem(m, p), st.base_heading(m), 5), ref[m], atol=1e-13)


@pytest.mark.parametrize("game", ["P_r_cartesian", "E_o", "E_d"])
def test_slsqp_peer_is_feasible_and_no_worse_than_plain_slsqp(game):
    from benchmarks.peers.numpy_slsqp import SlsqpInner, plain_slsqp

    s = sample_inner(game, 3, 5, seed=5)
    p = PeerOptions(N=5)
    peer = SlsqpInner()
    for m in range(s.M):
        pr = s.problem(m, p)
        r = peer.solve(pr, expert_starts(pr, s.base_heading(m), 9 if game == "E_d" else 5))
        assert r.feasible and r.violation <= p.viol_tol
        x = plain_slsqp(pr, np.full(5, s.base_heading(m)))
        if pr.violation(x) <= p.viol_tol:
            assert pr.sign * r.objective <= pr.sign * pr.objective(x) + 1e-9


def test_casadi_ipopt_agrees_with_numpy_peer():
    pytest.importorskip("casadi", reason="casadi not installed (pip install -e '.[bench]')")
    from benchmarks.peers.casadi_ipopt import IpoptInner
    from benchmarks.peers.numpy_slsqp import SlsqpInner

    ip, sl = IpoptInner(), SlsqpInner()
    for game, N in (("E_o", 10), ("P_o", 10), ("P_r_cartesian", 10), ("E_d", 5)):
        s = sample_inner(game, 3, N, seed=6)
        p = PeerOptions(N=N)
        for m in range(s.M):
            pr = s.problem(m, p)
            st = expert_starts(pr, s.base_heading(m), 9 if game == "E_d" else 5)
            a, b = sl.solve(pr, st), ip.solve(pr, st)
            assert a.feasible and b.feasible
            # the benchmarks' agreement measure: 1e-3 relative, floor 0.1
            assert abs(a.objective - b.objective) <= 1e-3 * max(0.1, abs(a.objective)), (game, m)


def test_peer_strategy_plays_like_the_expert_in_simulate():
    from benchmarks.peers.peer_strategy import PeerStrategy
    from learngame.game.config import load_game_config
    from learngame.game.info import pursuer_info
    from learngame.game.scenario import scenario_params
    from learngame.simulate import simulate

    cfg = load_game_config(Path(__file__).resolve().parents[2] / "configs" / "paper" / "DOC_colli.yaml",
                           ["scenario.t_max=0.3"])
    params = scenario_params(cfg.scenario, 2)
    peer = PeerStrategy("pursuer", "rhc", cfg.pursuer.settings, cfg.scenario)
    expert = adapter.make_expert("pursuer", "rhc", cfg.pursuer.settings, cfg.scenario)
    ev = adapter.make_expert("evader", "rhc", cfg.evader.settings, cfg.scenario)
    tr_peer = simulate(params, peer, ev)
    tr_exp = simulate(params, expert, adapter.make_expert("evader", "rhc", cfg.evader.settings, cfg.scenario))
    np.testing.assert_allclose(tr_peer["u"][:, :3].numpy(), tr_exp["u"][:, :3].numpy(), atol=1e-3)
    assert peer._warm_p is not None and peer._warm_p.shape == (2, 10)
    state = {"x_p": params["x_p0"], "x_e": params["x_e0"], "t": torch.zeros(2)}
    from tensordict import TensorDict

    info = pursuer_info(TensorDict(state, batch_size=[2]), params)
    info["rho"] = params["rho"]
    with pytest.raises(ValueError, match="outside I_P"):
        peer.act(info)
