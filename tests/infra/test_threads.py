"""The thread policy of the library's tiny-tensor loops: one thread inside, the caller's setting restored after."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import learngame  # noqa: F401  (registers the gymnasium ids)
from learngame.game.config import ScenarioConfig
from learngame.game.scenario import scenario_params
from learngame.infra import threads
from learngame.infra.threads import loop_threads, set_loop_threads, small_tensor_threads
from learngame.simulate import simulate
from learngame.strategies.base import Flee, PurePursuit


@pytest.fixture
def two_threads(monkeypatch):
    """A caller (say, a training script) that runs torch with 2 threads and set no environment variable."""
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv(threads.ENV_VAR, raising=False)
    threads.reset_loop_threads()
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    yield
    threads.reset_loop_threads()
    torch.set_num_threads(before)


class _Probe(PurePursuit):
    """Pure pursuit that records torch's thread count at every decision."""

    def __init__(self) -> None:
        self.seen: list[int] = []

    def act(self, info):
        self.seen.append(torch.get_num_threads())
        return super().act(info)


def test_simulate_runs_on_one_thread_and_restores(two_threads):
    probe = _Probe()
    simulate(scenario_params(ScenarioConfig(), 1), probe, Flee())
    assert probe.seen and set(probe.seen) == {1}
    assert torch.get_num_threads() == 2  # the caller's setting is back


def test_gym_view_steps_on_one_thread_and_restores(two_threads):
    probe = _Probe()
    env = gym.make("learngame/Evader-v0", opponent=probe).unwrapped
    env.reset(seed=0)
    env.step(np.array([1.0, 0.0], dtype=np.float32))
    assert probe.seen == [1] and torch.get_num_threads() == 2


def test_opt_outs_and_overrides(two_threads, monkeypatch):
    probe = _Probe()
    params = scenario_params(ScenarioConfig(t_max=0.3), 1)
    with small_tensor_threads(None):  # explicit: leave torch alone, also for nested library loops
        simulate(params, probe, Flee())
    assert set(probe.seen) == {2}
    probe.seen.clear()
    set_loop_threads(None)  # process-wide opt-out
    simulate(params, probe, Flee())
    assert set(probe.seen) == {2} and loop_threads() is None
    threads.reset_loop_threads()
    monkeypatch.setenv(threads.ENV_VAR, "off")
    assert loop_threads() is None
    monkeypatch.setenv(threads.ENV_VAR, "3")
    assert loop_threads() == 3
    monkeypatch.setenv(threads.ENV_VAR, "many")
    with pytest.raises(ValueError, match=threads.ENV_VAR):
        loop_threads()
    monkeypatch.delenv(threads.ENV_VAR)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")  # an explicit thread request is respected
    assert loop_threads() is None
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert loop_threads() == threads.DEFAULT_LOOP_THREADS == 1
    with pytest.raises(ValueError, match="small_tensor_threads"):
        with small_tensor_threads(0):
            pass


def test_restored_after_an_exception(two_threads):
    with pytest.raises(RuntimeError):
        with small_tensor_threads() as n:
            assert n == 1 and torch.get_num_threads() == 1
            raise RuntimeError("boom")
    assert torch.get_num_threads() == 2


def test_torchrl_env_steps_on_one_thread_and_restores(two_threads):
    from learngame.envs.game_env import PursuitEvasionEnv, StrategyPolicy

    probe = _Probe()
    env = PursuitEvasionEnv(batch_size=2, seed=0)
    env.rollout(3, policy=StrategyPolicy(probe, Flee()))
    assert probe.seen and set(probe.seen) == {1} and torch.get_num_threads() == 2
