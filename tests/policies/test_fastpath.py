"""The fast inference path: packed information sets, the game's scalar kernels, and parity with ``act``.

``PolicyStrategy.act`` is the reference. The torch module (:class:`FusedPolicy`, also what ``learngame export``
traces) runs the same ops and must agree to 1e-6 (it agrees bit for bit). The numba kernel computes the same
float32 network with a different BLAS summation order, so it can only agree with ``act`` up to float32
rounding: it is checked to be as close to the float64 evaluation of the network as ``act`` itself is (plus
1e-6), and within :data:`FP32_TOL` of ``act`` -- the size of ``act``'s own batch-size dependence (a row's
answer at batch 1 and inside a batch of 256 differ by up to ~8e-6 for the shipped pursuers).
"""

from __future__ import annotations

import copy
import glob
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from learngame.game import scalar as gs
from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.dynamics import constraint_g, obstacle_position
from learngame.game.info import evader_info, pursuer_info
from learngame.game.referee import initial_state, referee_step
from learngame.game.scenario import sample_params
from learngame.game.sensitivity import RELEVANCE_FUNCTIONS, S_g_cartesian, S_g_polar, pursuer_rcs, relevance, risk_rate
from learngame.policies import HeadingPolicy, PolicyConfig, PolicyStrategy, load_policy
from learngame.policies.fast import FastPolicy, FusedPolicy, load_fast_policy
from learngame.policies.features import from_frame, policy_frame, policy_input_dim
from learngame.policies.packing import info_columns, info_dim, pack_info, unpack_info
from learngame.strategies.base import Flee, PurePursuit

ROOT = Path(__file__).resolve().parents[2]
CHECKPOINTS = sorted(glob.glob(str(ROOT / "checkpoints" / "*.pt")))
INFO = {"pursuer": pursuer_info, "evader": evader_info}
FP32_TOL = 2e-5
"""Bound on |numba - act| for the 256^3 networks: float32 rounding of a different summation order."""


def _held_out(B: int = 192, seed: int = 20260) -> tuple[TensorDict, TensorDict]:
    """Held-out information sets: a seed no training run used, every uncertainty model (Cartesian and polar),
    Q in [0, 2], mid-game states at several times (pure pursuit vs flee), a few exactly at t = 0."""
    dist = DistributionConfig(Q=(0.0, 2.5))
    params = sample_params(dist, ScenarioConfig(), B, torch.Generator().manual_seed(seed))
    states = [initial_state(params)]
    state = states[0]
    for _ in range(24):
        state = referee_step(state, params, PurePursuit()(pursuer_info(state, params)), Flee()(evader_info(state, params)))
        states.append(state)
    # row b is taken at step (b mod 25): times from 0 to 24 dt
    idx = torch.arange(B) % len(states)
    state = torch.stack([states[int(k)][b] for b, k in enumerate(idx)])
    return state, params


def _reference64(pol: PolicyStrategy, info: TensorDict, prev: torch.Tensor | None = None) -> torch.Tensor:
    """``act``'s unit heading with the network evaluated in float64 after ``act``'s own float32 input cast and
    standardisation: the value both float32 implementations approximate."""
    net = pol.net
    x = (pol.features(info, prev).to(torch.float32) - net.obs_mean) / net.obs_std
    y = copy.deepcopy(net.mlp).double()(x.double())
    h = (y / torch.linalg.vector_norm(y, dim=-1, keepdim=True)).to(info["x_p"].dtype)
    frame = policy_frame(pol.player, info, net.cfg.features)
    return from_frame(h, frame) if frame is not None else h


# ------------------------------------------------------------------------------------------------
# the game's scalar twins
# ------------------------------------------------------------------------------------------------


def test_scalar_game_kernels_equal_the_torch_functions():
    g = torch.Generator().manual_seed(3)
    n = 200
    x_p, x_w, x_w0, rho = (torch.randn(n, 2, generator=g, dtype=torch.float64) for _ in range(4))
    t = torch.rand(n, generator=g, dtype=torch.float64) * 10
    r_o = 0.3 + torch.rand(n, generator=g, dtype=torch.float64)
    Q = torch.randn(n, 2, 2, generator=g, dtype=torch.float64)
    x_w[::7] = x_p[::7]  # at the obstacle centre
    rho[::11] = 0.0  # atan2(0, 0)
    cart, pol = S_g_cartesian(x_p, x_w, t)[:, 0], S_g_polar(x_p, x_w, rho, t)[:, 0]
    for b in range(n):
        a = [float(v) for v in (*x_p[b], *x_w[b])]
        assert gs.constraint_g(*a, float(r_o[b])) == pytest.approx(float(constraint_g(x_p[b], x_w[b], r_o[b])), abs=1e-12)
        assert np.allclose(gs.obstacle_position(*x_w0[b].tolist(), *rho[b].tolist(), float(t[b])),
                           obstacle_position(x_w0[b], rho[b], t[b]).numpy(), atol=1e-12, rtol=0)
        assert np.allclose(gs.S_g_cartesian(*a, float(t[b])), cart[b].numpy(), atol=1e-12, rtol=1e-13)
        assert np.allclose(gs.S_g_polar(*a, *rho[b].tolist(), float(t[b])), pol[b].numpy(), atol=1e-12, rtol=1e-13)
        S = torch.randn(2, generator=g, dtype=torch.float64)
        assert gs.risk_rate(*S.tolist(), *Q[b].flatten().tolist()) == pytest.approx(
            float(risk_rate(S.view(1, 2), Q[b])), rel=1e-13, abs=1e-12)
    z = torch.linspace(-8, 3, 111, dtype=torch.float64)
    for name, code in gs.RELEVANCE_CODES.items():
        assert name in RELEVANCE_FUNCTIONS
        want = relevance(z, name).numpy()
        assert np.allclose([gs.relevance(float(v), code) for v in z], want, atol=1e-14, rtol=1e-13)
        for polar in (False, True):
            S = pursuer_rcs(x_p, x_w, rho, t, r_o, torch.full((n,), polar), name)[:, 0]
            got = [gs.pursuer_rcs(*x_p[b].tolist(), *x_w[b].tolist(), *rho[b].tolist(), float(t[b]), float(r_o[b]),
                                  polar, code) for b in range(n)]
            assert np.allclose(got, S.numpy(), atol=1e-12, rtol=1e-12)


# ------------------------------------------------------------------------------------------------
# packing
# ------------------------------------------------------------------------------------------------


def test_pack_layout_roundtrip_and_checks():
    state, params = _held_out(12)
    assert info_dim("pursuer") == 19 and info_dim("evader") == 16 and info_dim("pursuer", memory=True) == 21
    assert info_columns("pursuer")[14:19] == ("Q_11", "Q_12", "Q_21", "Q_22", "polar")
    assert info_columns("evader")[-2:] == ("rho_1", "rho_2")
    for player in ("pursuer", "evader"):
        info = INFO[player](state, params)
        x = pack_info(player, info)
        assert x.shape == (12, info_dim(player)) and x.dtype == torch.float64
        back = unpack_info(player, x)
        for k, v in back.items():
            want = info[k]
            assert torch.equal(v, want.bool() if k == "polar" else want.to(torch.float64)), k
        with pytest.raises(ValueError, match="lacks 'x_e'"):
            pack_info(player, info.exclude("x_e"))
        bad = info.clone()
        bad["t"] = bad["t"].clone()
        bad["t"][3] = float("nan")
        with pytest.raises(ValueError, match="t holds non-finite"):
            pack_info(player, bad)
        with pytest.raises(ValueError, match="prev_action has shape"):
            pack_info(player, info, torch.zeros(12, 3))


def test_packed_pursuer_input_ignores_the_true_rho():
    state, params = _held_out(16)
    other = params.clone()
    other["rho"] = other["rho"] + 0.3
    a = pack_info("pursuer", pursuer_info(state, params).update({"rho": params["rho"]}))  # rho present, not read
    b = pack_info("pursuer", pursuer_info(state, other))
    assert torch.equal(a, b)
    assert torch.equal(pack_info("evader", evader_info(state, params))[:, :14],
                       pack_info("evader", evader_info(state, other))[:, :14])


# ------------------------------------------------------------------------------------------------
# parity with act
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", CHECKPOINTS, ids=lambda p: Path(p).stem)
def test_fast_path_equals_act_for_every_shipped_checkpoint(path):
    pol = load_policy(path)
    fast = FastPolicy(pol.net, pol.player, pol.header)
    state, params = _held_out()
    info = INFO[pol.player](state, params)
    speed = info["u_c" if pol.player == "pursuer" else "v_c"].unsqueeze(-1)
    want = pol.act(info)["action"] / speed  # today's act, as a unit heading
    x = pack_info(pol.player, info)
    with torch.no_grad():
        fused = fast.module(x)
    assert (fused - want).abs().max() <= 1e-6  # same ops: in fact bit for bit
    kernel = torch.from_numpy(fast.decide_numpy(x.numpy()))
    _check_kernel(kernel, want, _reference64(pol, info))
    # large CPU batches: the kernel's features, torch's network (the same float32 kernels as act)
    assert x.shape[0] > fast.small_batch
    assert (fast.decide(x) - want).abs().max() <= 1e-6
    # batch-1 decisions (the kernel) and the Strategy interface
    one = torch.cat([fast.decide(x[b: b + 1]) for b in range(0, 40)])
    assert torch.equal(one, kernel[:40])
    act = fast.act(info)["action"]
    assert act.dtype == info["x_p"].dtype and (act - want * speed).abs().max() <= FP32_TOL * 2
    assert torch.allclose(torch.linalg.vector_norm(kernel, dim=-1), torch.ones(len(kernel), dtype=kernel.dtype))


def _check_kernel(kernel: torch.Tensor, act: torch.Tensor, ref: torch.Tensor) -> None:
    """The kernel's float32 error against the float64 network is of ``act``'s order (at most 4x, +1e-6), and it is
    within FP32_TOL of ``act``. The kernel sums each 256-term product sequentially in float32 (rounding error
    growing like ``n eps``), BLAS in blocks (``log n``): on the shipped risk-off ablation arms its error is
    3.8e-6 against act's 0.9e-6, i.e. ~30 float32 ulps of a unit heading."""
    err_kernel, err_act = (kernel - ref).abs().max(), (act - ref).abs().max()
    assert err_kernel <= 4 * err_act + 1e-6, (float(err_kernel), float(err_act))
    assert (kernel - act).abs().max() <= FP32_TOL


def _random_policy(player: str, kind: str, memory: bool, activation: str, seed: int) -> PolicyStrategy:
    torch.manual_seed(seed)
    cfg = PolicyConfig((24, 16), activation, kind, memory)
    net = HeadingPolicy(policy_input_dim(player, kind, memory), cfg)
    net.set_normalization(torch.randn(net.in_dim) * 0.1, 1.0 + torch.rand(net.in_dim))
    return PolicyStrategy(net.eval(), player)


@pytest.mark.parametrize("player", ["pursuer", "evader"])
@pytest.mark.parametrize("kind", ["world", "los"])
def test_fast_path_covers_every_architecture(player, kind):
    """Both feature kinds, memory, every activation: the module and the kernel against act."""
    state, params = _held_out(64)
    info = INFO[player](state, params)
    speed = info["u_c" if player == "pursuer" else "v_c"].unsqueeze(-1)
    for i, activation in enumerate(("tanh", "relu", "elu", "gelu", "silu", "softplus")):
        memory = i % 2 == 1
        pol = _random_policy(player, kind, memory, activation, seed=i)
        fast = FastPolicy(pol.net, player)
        prev = torch.randn(64, 2, dtype=torch.float64)
        prev[::3] = torch.nan  # no previous command in those rows
        want = pol.act_given(info, prev if memory else None)["action"] / speed
        x = pack_info(player, info, prev if memory else None)
        with torch.no_grad():
            assert (fast.module(x) - want).abs().max() <= 1e-6, activation
        kernel = torch.from_numpy(fast.decide_numpy(x.numpy()))
        _check_kernel(kernel, want, _reference64(pol, info, prev if memory else None))


def test_fast_policy_keeps_its_memory_like_policy_strategy():
    state, params = _held_out(8, seed=5)
    pol = _random_policy("pursuer", "los", True, "tanh", seed=9)
    fast = FastPolicy(pol.net, "pursuer")
    s = initial_state(params)
    for step in range(6):
        info = pursuer_info(s, params)
        rows = torch.arange(8) if step < 3 else torch.tensor([0, 2, 5])
        sub = info[rows]
        a, b = pol.act_rows(sub, rows)["action"], fast.act_rows(sub, rows)["action"]
        assert (a - b).abs().max() <= 1e-6
        full_u = torch.zeros(8, 2, dtype=torch.float64)
        full_u[rows] = a
        full_u[~torch.isin(torch.arange(8), rows)] = PurePursuit()(info)[~torch.isin(torch.arange(8), rows)]
        s = referee_step(s, params, full_u, Flee()(evader_info(s, params)))
    fast.reset(pursuer_info(s, params))
    assert fast._prev is None


def test_fused_module_is_traceable_without_frozen_branches():
    """Traced with Cartesian-only rows, the program still computes polar rows right (the polar/Cartesian choice
    of learngame.game.sensitivity is not frozen into a trace)."""
    pol = load_policy(CHECKPOINTS[-1])
    state, params = _held_out(64)
    info = pursuer_info(state, params)
    x = pack_info("pursuer", info)
    cart = x[x[:, 18] == 0][:4]
    assert bool((x[:, 18] == 1).any())
    with torch.no_grad():
        traced = torch.jit.trace(FusedPolicy(pol.net, "pursuer"), cart, check_trace=False)
        got = traced(x)
    want = pol.act(info)["action"] / info["u_c"].unsqueeze(-1)
    assert (got - want).abs().max() <= 1e-6


def test_decide_checks_its_input_once():
    fast = load_fast_policy(CHECKPOINTS[0])
    with pytest.raises(ValueError, match=r"float64 tensor \[B, 16\]"):
        fast.decide(torch.zeros(2, 19, dtype=torch.float64))
    with pytest.raises(ValueError, match="float64"):
        fast.decide(torch.zeros(2, 16, dtype=torch.float32))
    with pytest.raises(ValueError, match="float64 array"):
        fast.decide_numpy(np.zeros((1, 17)))
    assert math.isfinite(float(fast.decide(torch.zeros(1, 16, dtype=torch.float64)).sum()))
