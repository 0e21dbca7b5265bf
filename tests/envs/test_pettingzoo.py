"""The PettingZoo ParallelEnv view: PettingZoo's API test, information sets only, and step-for-step equality
with the batched torchrl env."""

from __future__ import annotations

import numpy as np
import pytest
import torch

pytest.importorskip("pettingzoo")

from pettingzoo.test import parallel_api_test  # noqa: E402

from learngame.envs.game_env import PursuitEvasionEnv  # noqa: E402
from learngame.envs.pettingzoo_env import PursuitEvasionParallelEnv  # noqa: E402
from learngame.game.config import DistributionConfig, ScenarioConfig  # noqa: E402
from learngame.policies.packing import info_columns, pack_info  # noqa: E402


@pytest.mark.parametrize("observation", ["info", "los"])
def test_parallel_api_test(observation):
    env = PursuitEvasionParallelEnv(distribution=DistributionConfig(), observation=observation)
    parallel_api_test(env, num_cycles=400)


def test_agents_observe_only_their_information_sets():
    env = PursuitEvasionParallelEnv(distribution=DistributionConfig(), obs_dtype="float64")
    obs, _ = env.reset(seed=3)
    assert env.observation_space("pursuer").shape == (len(info_columns("pursuer")),)
    assert env.observation_space("evader").shape == (len(info_columns("evader")),)
    rho = env.params["rho"][0].numpy()
    assert np.allclose(obs["evader"][-2:], rho)
    # the pursuer's observation is the same whatever the true rho
    other = PursuitEvasionParallelEnv(distribution=DistributionConfig(), obs_dtype="float64")
    other.reset(seed=3)
    other.params = other.params.clone()
    other.params["rho"] = other.params["rho"] + 0.25
    acts = {"pursuer": np.array([1.0, 0.2], np.float32), "evader": np.array([0.5, -1.0], np.float32)}
    for _ in range(5):
        a, b = env.step(acts)[0], other.step(acts)[0]
        assert np.array_equal(a["pursuer"], b["pursuer"])
        assert not np.array_equal(a["evader"], b["evader"])


def test_equals_the_torchrl_env_step_for_step():
    """Same scenario, same actions: same observations (the packed info sets), rewards, flags, outcome."""
    pz = PursuitEvasionParallelEnv(distribution=DistributionConfig(), obs_dtype="float64")
    rng = np.random.default_rng(0)
    games = 0
    for seed in range(6):
        obs, _ = pz.reset(seed=seed)
        env = PursuitEvasionEnv(ScenarioConfig(), params=pz.params.clone())
        td = env.reset()
        for step in range(400):
            for a in ("pursuer", "evader"):
                assert np.array_equal(obs[a], pack_info(a, td[a, "info"])[0].numpy()), (seed, step, a)
            acts = {a: rng.uniform(-1, 1, 2).astype(np.float32) for a in ("pursuer", "evader")}
            if step % 3 == 0:  # sometimes chase / flee along the line of sight, so games end in every way
                d = (obs["evader"][2:4] - obs["evader"][0:2]).astype(np.float32)
                acts = {"pursuer": d, "evader": d}
            obs, rew, term, trunc, infos = pz.step(acts)
            for a in ("pursuer", "evader"):
                td[a, "action"] = torch.as_tensor(acts[a], dtype=torch.float64).reshape(1, 2)
            td = env.step(td)
            nxt = td["next"]
            assert rew["pursuer"] == float(nxt["pursuer", "reward"]) and rew["evader"] == float(nxt["evader", "reward"])
            assert term["pursuer"] == bool(nxt["terminated"]) and trunc["evader"] == bool(nxt["truncated"])
            if term["pursuer"] or trunc["pursuer"]:
                assert pz.agents == [] and infos["pursuer"]["outcome"] != "running"
                games += 1
                break
            td = nxt
    assert games == 6
