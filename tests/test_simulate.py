"""Batched simulation: reproducible, and a batch equals its episodes run one by one."""

from __future__ import annotations

import torch

from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.scenario import sample_params
from learngame.simulate import simulate, summarize
from learngame.strategies.base import Flee, PurePursuit


def _params(seed: int, B: int = 32):
    return sample_params(DistributionConfig(), ScenarioConfig(), B, torch.Generator().manual_seed(seed))


def test_same_seed_same_rollout_and_different_seed_differs():
    a = simulate(_params(1), PurePursuit(), Flee(), mode="continuous")
    b = simulate(_params(1), PurePursuit(), Flee(), mode="continuous")
    c = simulate(_params(2), PurePursuit(), Flee(), mode="continuous")
    assert torch.equal(a["x_p"], b["x_p"]) and a["x_p"].sum() == b["x_p"].sum()
    assert not torch.equal(a[:, 0]["x_e"], c[:, 0]["x_e"])


def test_batch_equals_episodes_run_as_batches_of_one():
    params = _params(3, 6)
    batched = summarize(simulate(params, PurePursuit(), Flee()))
    single = [summarize(simulate(params[i : i + 1], PurePursuit(), Flee()))[0] for i in range(6)]
    assert batched == single


def test_sampled_scenarios_start_clear_and_games_end():
    params = _params(4, 256)
    for who in ("x_p0", "x_e0"):
        clear = torch.linalg.vector_norm(params[who] - params["x_w0"], dim=-1) - params["r_o"]
        assert bool((clear > 0).all()), who
    assert bool((torch.linalg.vector_norm(params["x_p0"] - params["x_e0"], dim=-1) > params["eps"]).all())
    final = simulate(params, PurePursuit(), Flee())[:, -1]
    assert bool((final["outcome"] != Outcome.running).all())
    # pure pursuit is faster than a fleeing evader: every game ends by capture or a collision
    assert bool((final["outcome"] != Outcome.timeout).all())


class CountingPursuer(PurePursuit):
    """Pure pursuit that counts, per episode row, how often it was asked to decide."""

    def reset(self, info, mask=None):
        self.calls = torch.zeros(info.batch_size[0], dtype=torch.long)

    def act_rows(self, info, rows):
        idx = torch.arange(self.calls.shape[0]) if rows is None else rows
        assert info.batch_size[0] == idx.shape[0]
        self.calls = self.calls.index_add(0, idx, torch.ones_like(idx))
        return self.act(info)


def test_finished_games_are_not_handed_to_the_strategies():
    params = _params(5, 16)
    pursuer = CountingPursuer()
    final = simulate(params, pursuer, Flee())[:, -1]
    assert int(final["step"].min()) < int(final["step"].max()), "games should end at different times"
    assert torch.equal(pursuer.calls, final["step"])


def test_summary_intervals_only_for_independent_draws():
    """simulate --episodes: a distribution's draws get Wilson intervals (the evaluation package's); N copies of one
    scenario are one deterministic game, said so instead of an interval."""
    from learngame.commands.simulate import aggregate
    from learngame.evaluation.stats import rate

    params = _params(4, 5)
    rows = summarize(simulate(params, PurePursuit(), Flee()))
    drawn = aggregate(rows, independent=True)
    k = drawn["counts"]["capture"]
    r = rate(torch.arange(5).numpy() < k)
    assert drawn["rates"]["capture"]["ci95"] == [r["lo"], r["hi"]]
    copies = summarize(simulate(params[[0] * 4], PurePursuit(), Flee()))
    same = aggregate(copies, independent=False)
    assert same["interval"] == "deterministic: 4 copies of one game"
    assert all(v["ci95"] is None for v in same["rates"].values()) and sum(same["counts"].values()) == 4
