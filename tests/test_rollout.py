"""The rollout engine: it reproduces the four old loops bit for bit, hands only running games to the
strategies, keeps per-row memory across shrinking batches, splits rows among strategies exactly, and the
torchrl env plays a learned policy through its ``as_tensordict_module``."""

from __future__ import annotations

import pytest
import reference_loops as old
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

import learngame.jobs.generate as gen_mod
from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.info import PURSUER_KEYS
from learngame.game.scenario import sample_params
from learngame.policies.features import policy_input_dim
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy
from learngame.rollout import ExpertMixture, Latency, Record, RowSplit, rollout
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit, Strategy
from learngame.strategies.registry import make_strategy
from learngame.training.dagger import rollout_relabel

TINY_RHC = {"N": 4, "n_starts": 1, "max_sweeps": 3, "max_iter": 12}
"""A cheap RHC expert: still a warm-started, per-row stateful planner, which is what the tests need."""


def _params(B: int, seed: int, t_max: float = 2.0) -> TensorDict:
    """Sampled scenarios; row 1 starts close to capture, so its game ends early and batches shrink."""
    p = sample_params(DistributionConfig(), ScenarioConfig(t_max=t_max), B, torch.Generator().manual_seed(seed))
    p["x_e0"][1] = p["x_p0"][1] + torch.tensor([0.36, 0.0], dtype=torch.float64)
    return p


def _memory_policy(player: str) -> PolicyStrategy:
    torch.manual_seed(3)
    cfg = PolicyConfig(hidden=(16,), activation="tanh", features="los", memory=True)
    return PolicyStrategy(HeadingPolicy(policy_input_dim(player, "los", True), cfg).double(), player)


def _assert_identical(a: TensorDict, b: TensorDict) -> None:
    assert a.batch_size == b.batch_size
    ka, kb = set(a.keys(True, True)), set(b.keys(True, True))
    assert ka == kb, ka ^ kb
    for k in ka:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=0, equal_nan=True, msg=f"{k} differs")


def _rhc(player: str, name: str = "rhc"):
    return lambda: make_strategy(player, name, TINY_RHC)


def closed_loop(params, pursuer, evader, mode, record=None):
    """The engine's one-player view (what the old distillation evaluation's ``closed_loop`` returned):
    outcome, end time, the player's information sets, commands and episode rows (episode-major)."""
    from types import SimpleNamespace

    from learngame.rollout import Record, rollout

    keep = Record(info=(record,), outputs=(record,)) if record is not None else None
    res = rollout(params, pursuer, evader, mode=mode, record=keep)
    if record is not None:
        dec = res.episode_major()
        info, action, row = dec[record, "info"], dec[record, "out", "action"], dec["row"]
    else:
        info, action, row = TensorDict({}, batch_size=[0]), torch.zeros(0, 2), torch.zeros(0, dtype=torch.long)
    return SimpleNamespace(outcome=res.final["outcome"].clone(), t_end=res.final["t"].clone(), info=info,
                           action=action, row=row)


CHEAP_PAIRS = [(PurePursuit, Flee), (lambda: _memory_policy("pursuer"), Flee), (PurePursuit, lambda: _memory_policy("evader"))]
"""Memoryless strategies and policies with per-row memory."""
PLANNER_PAIRS = [(_rhc("pursuer"), Flee), (PurePursuit, _rhc("evader")), (PurePursuit, _rhc("evader", "deceptive"))]
"""Warm-started RHC experts (per-row memory across shrinking batches), kept short: they are slow."""


@pytest.mark.parametrize("mode", ["discrete", "continuous"])
def test_engine_reproduces_simulate_and_closed_loop(mode):
    cheap, planners = _params(5, 11, t_max=2.5), _params(3, 11, t_max=0.8)
    for params, pairs in ((cheap, CHEAP_PAIRS), (planners, PLANNER_PAIRS if mode == "discrete" else [])):
        for i, (make_p, make_e) in enumerate(pairs):
            _assert_identical(simulate(params, make_p(), make_e(), mode=mode),
                              old.simulate(params, make_p(), make_e(), mode=mode))
            if pairs is PLANNER_PAIRS and i > 0:
                continue  # closed_loop is checked on one planner; simulate on all
            for who in ((None, "pursuer", "evader") if i == 0 else ("evader" if i == 2 else "pursuer",)):
                new = closed_loop(params, make_p(), make_e(), mode, record=who)
                ref = old.closed_loop(params, make_p(), make_e(), mode, record=who)
                for a, b in zip((new.outcome, new.t_end, new.action, new.row), ref[:2] + ref[3:]):
                    torch.testing.assert_close(a, b, rtol=0, atol=0)
                if who is not None:
                    _assert_identical(new.info, ref[2])


def test_engine_reproduces_rollout_relabel():
    cheap, planners = _params(5, 12, t_max=2.5), _params(3, 12, t_max=0.8)
    cases = [  # params, player, expert, opponent, learner, beta, memory, kind
        (cheap, "pursuer", PurePursuit, Flee, None, 1.0, False, "world"),
        (cheap, "pursuer", PurePursuit, Flee, _memory_policy, 0.5, True, "los"),
        (cheap, "evader", Flee, PurePursuit, _memory_policy, 0.0, True, "los"),
        (planners, "pursuer", _rhc("pursuer"), Flee, _memory_policy, 0.5, True, "los"),
        (planners, "evader", _rhc("evader"), PurePursuit, None, 1.0, False, "world"),
    ]
    for params, player, expert, opponent, learner, beta, memory, kind in cases:
        run = {}
        for name, fn in (("new", rollout_relabel), ("old", old.rollout_relabel)):
            gen = torch.Generator().manual_seed(7)
            run[name] = fn(params, player, expert(), opponent(), learner(player) if learner else None, beta, gen,
                           kind=kind, memory=memory)
        _assert_identical(run["new"][0], run["old"][0])
        assert torch.equal(run["new"][1], run["old"][1])


class _Planning(PurePursuit):
    """Pure pursuit that reports a plan and a solver-like diagnostic (extras for the dataset)."""

    def act(self, info):
        out = super().act(info)
        out["lookahead"] = info["x_p"].unsqueeze(1) + out["action"].unsqueeze(1) * torch.ones(1, 3, 1, dtype=torch.float64)
        out["converged"] = torch.ones(info.batch_size[0], dtype=torch.bool)
        return out


def test_engine_reproduces_rollout_chunk():
    cheap, planners = _params(5, 13, t_max=2.5), _params(3, 17, t_max=0.8)
    for params, make_p, make_e, variants in ((cheap, _Planning, Flee, (True, False)),
                                             (planners, _rhc("pursuer"), Flee, (True,))):
        for extras in variants:
            ticks = {"new": [], "old": []}
            s_new, e_new = gen_mod.rollout_chunk(params, make_p(), make_e(), "discrete", extras,
                                                 lambda t=ticks["new"]: t.append(1))
            s_old, e_old = old.rollout_chunk(params, make_p(), make_e(), "discrete", extras,
                                             lambda t=ticks["old"]: t.append(1))
            _assert_identical(s_new, s_old)
            _assert_identical(e_new, e_old)
            assert len(ticks["new"]) == len(ticks["old"]) > 0


# ------------------------------------------------------------------------------------------ engine behaviour


class Spy(Strategy):
    """Pure pursuit that records the rows and batch sizes it is handed."""

    player = "pursuer"

    def __init__(self):
        self.calls = []

    def act_rows(self, info, rows):
        self.calls.append((None if rows is None else rows.clone(), info.batch_size[0]))
        return self.act(info)

    def act(self, info):
        return PurePursuit().act(info)


def test_finished_games_are_not_handed_to_strategies_and_latency_counts_every_call():
    params = _params(6, 14, t_max=4.0)
    spy = Spy()
    res = rollout(params, spy, Flee(), record=Record(state=True))
    assert int(res.outcome[1]) == Outcome.capture and res.steps > int(res.final["step"][1])
    for k, (rows, n) in enumerate(spy.calls):
        running = (res.final["step"] > k)
        assert n == int(running.sum())
        if rows is None:
            assert bool(running.all())
        else:
            assert torch.equal(rows, running.nonzero()[:, 0])
    assert spy.calls[-1][1] < 6  # the batch shrank
    lat = res.latency["pursuer"]
    assert lat.calls == res.steps == len(spy.calls)
    assert lat.decisions == int(res.final["step"].sum()) == res.decisions.batch_size[0]
    s = lat.summary()
    assert s["decisions"] == lat.decisions and 0 < s["decision_s_median"] <= s["call_s_p95"]


def test_frames_keep_the_frozen_final_state_and_external_progress_reaches_the_total():
    class Bar:
        n = 0

        def update(self, k):
            self.n += k

    params = _params(3, 15)
    bar = Bar()
    res = rollout(params, PurePursuit(), Flee(), record=Record(state=True, outputs=("pursuer",)), progress=bar)
    assert bar.n == 3 * 20  # B * max_steps, whatever ended early
    fr = res.frames(rows=[1])
    n1 = int(res.final["step"][1])
    assert fr.batch_size == (1, res.steps + 1)
    assert bool(fr["valid"][0, :n1].all()) and not bool(fr["valid"][0, n1:].any())
    assert torch.equal(fr["x_p"][0, n1:], res.final["x_p"][1].expand(res.steps + 1 - n1, 2))
    assert bool((fr["pursuer", "action"][0, n1:] == 0).all())


def test_pursuer_view_changes_only_his_risk_settings():
    params = _params(3, 16)
    view = params.clone()
    view["Q"] = torch.eye(2, dtype=torch.float64).expand(3, 2, 2) * 2.5
    rec = Record(info=("pursuer", "evader"))
    res = rollout(params, PurePursuit(), Flee(), record=rec, pursuer_view=view)
    assert bool((res.decisions["pursuer", "info", "Q"] == 2.5 * torch.eye(2, dtype=torch.float64)).all())
    assert set(res.decisions["pursuer", "info"].keys()) == set(PURSUER_KEYS)
    informed = view.clone()
    informed["rho_bar"] = params["rho"]  # the oracle: told the true rho as his nominal one
    res = rollout(params, PurePursuit(), Flee(), record=rec, pursuer_view=informed)
    torch.testing.assert_close(res.decisions["pursuer", "info", "rho_bar"], params["rho"][res.decisions["row"]])
    torch.testing.assert_close(res.decisions["evader", "info", "rho_bar"], params["rho_bar"][res.decisions["row"]])
    bad = params.clone()
    bad["x_p0"] = bad["x_p0"] + 1.0
    with pytest.raises(ValueError, match="x_p0"):
        rollout(params, PurePursuit(), Flee(), pursuer_view=bad)


def test_row_split_equals_separate_rollouts():
    """Two pairings in one batch (planner and policy with memory on the pursuer side) give the separate runs."""
    params = _params(3, 17, t_max=0.8)
    both = torch.cat([params, params])
    rows_a, rows_b = torch.arange(3), torch.arange(3, 6)
    p = RowSplit("pursuer", [("rhc", make_strategy("pursuer", "rhc", TINY_RHC), rows_a),
                             ("mem", _memory_policy("pursuer"), rows_b)])
    e = RowSplit("evader", [("flee", Flee(), rows_a), ("rhc", make_strategy("evader", "rhc", TINY_RHC), rows_b)])
    joint = rollout(both, p, e, record=Record(state=True))
    sep_a = rollout(params, make_strategy("pursuer", "rhc", TINY_RHC), Flee(), record=Record(state=True))
    sep_b = rollout(params, _memory_policy("pursuer"), make_strategy("evader", "rhc", TINY_RHC), record=Record(state=True))
    _assert_identical(joint.final[rows_a], sep_a.final)
    _assert_identical(joint.final[rows_b], sep_b.final)
    assert p.latency["rhc"].decisions == int(sep_a.final["step"].sum())
    with pytest.raises(ValueError, match="partition"):
        RowSplit("pursuer", [("a", PurePursuit(), torch.arange(3)), ("b", PurePursuit(), torch.arange(2, 5))])


def test_expert_mixture_draws_once_per_step():
    params = _params(5, 18)
    gen = torch.Generator().manual_seed(0)
    res = rollout(params, ExpertMixture(PurePursuit(), None, 0.5, gen), Flee())
    expect = torch.Generator().manual_seed(0)
    for _ in range(res.steps):
        torch.rand(5, generator=expect)
    assert torch.equal(torch.rand(3, generator=gen), torch.rand(3, generator=expect))


def test_latency_summary_is_per_decision():
    lat = Latency()
    for rows, s in ((1, 0.1), (10, 0.5), (100, 1.0)):
        lat.add(rows, s)
    s = lat.summary()
    assert s["decisions"] == 111 and s["call_s_median"] == pytest.approx(0.5)
    assert s["decision_s_median"] == pytest.approx(0.05) and s["decisions_per_s"] == pytest.approx(111 / 1.6)


# --------------------------------------------------------------------------------- torchrl env, learned policy


@pytest.mark.parametrize("source", ["info", "observation"])
def test_env_plays_a_learned_policy_like_the_engine(source):
    from pathlib import Path

    from learngame.envs.game_env import PursuitEvasionEnv
    from learngame.policies.checkpoint import load_policy

    ckpt = Path(__file__).resolve().parents[1] / "checkpoints"
    pol_p = load_policy(ckpt / "pursuer_risk_dagger.pt")
    pol_e = load_policy(ckpt / "evader_eo_dagger.pt")
    params = _params(6, 19, t_max=6.0)
    env = PursuitEvasionEnv(params=params, observation_kind=pol_p.net.cfg.features, dtype=torch.float64)
    policy = TensorDictSequential(pol_p.as_tensordict_module(source), pol_e.as_tensordict_module(source))
    td = env.rollout(60, policy=policy, tensordict=env.reset(TensorDict({("referee", "params"): params}, [6])),
                     break_when_any_done=True)
    ref = rollout(params, pol_p, pol_e, record=Record(state=True, outputs=("pursuer", "evader")))
    fr = ref.frames()
    T = td.batch_size[1]
    # float32 networks: the env's projection onto |u| = u_c moves the inputs by ~1e-16, the outputs by ~1e-8
    torch.testing.assert_close(td["pursuer", "action"], fr["pursuer", "action"][:, :T], rtol=0, atol=1e-6)
    torch.testing.assert_close(td["next", "referee", "state", "x_e"], fr["x_e"][:, 1 : T + 1], rtol=0, atol=1e-6)
    first_done = td["next", "done"].squeeze(-1)[:, -1]
    torch.testing.assert_close(td["next", "outcome"][first_done, -1], ref.outcome[first_done])
    if source == "observation":
        wrong = PursuitEvasionEnv(params=params, observation_kind="world", dtype=torch.float64)
        with pytest.raises(ValueError, match="observation_kind='los'"):
            pol_p.as_tensordict_module("observation")(wrong.reset(TensorDict({("referee", "params"): params}, [6])))


def test_rollout_is_differentiable_through_a_policy():
    """Gradients flow from the final state through the referee and the engine to a policy's weights
    (what fine-tuning builds on); they match central finite differences in float64."""
    torch.manual_seed(0)
    cfg = PolicyConfig(hidden=(8,), activation="tanh", features="los")
    net = HeadingPolicy(policy_input_dim("pursuer", "los"), cfg).double()
    pol = PolicyStrategy(net, "pursuer", differentiable=True)
    params = _params(3, 21, t_max=1.0)

    def loss() -> torch.Tensor:
        res = rollout(params, pol, Flee())
        return torch.linalg.vector_norm(res.final["x_p"] - res.final["x_e"], dim=-1).sum()

    w = net.mlp[0].weight
    g = torch.autograd.grad(loss(), w)[0]
    assert float(g.abs().max()) > 0
    h = 1e-6
    for idx in ((0, 0), (3, 5), (7, 2)):
        with torch.no_grad():
            w[idx] += h
            up = float(loss())
            w[idx] -= 2 * h
            down = float(loss())
            w[idx] += h
        assert float(g[idx]) == pytest.approx((up - down) / (2 * h), rel=1e-5, abs=1e-8)
