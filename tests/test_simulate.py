"""Batched simulation: reproducible, and a batch equals its episodes run one by one."""

from __future__ import annotations

import torch

from learngame.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.scenario import sample_params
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
    clear = torch.linalg.vector_norm(params["x_p0"] - params["x_w0"], dim=-1) - params["r_o"]
    assert bool((clear > 0).all())
    final = simulate(params, PurePursuit(), Flee())[:, -1]
    assert bool((final["outcome"] != Outcome.running).all())
    # pure pursuit is faster than a fleeing evader: every game ends by capture or a collision
    assert bool((final["outcome"] != Outcome.timeout).all())
