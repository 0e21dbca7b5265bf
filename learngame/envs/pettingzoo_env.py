"""PettingZoo ``ParallelEnv`` view of the two-player game: agents ``pursuer`` and ``evader`` (the ``marl`` extra).

Every PettingZoo-speaking library (and torchrl's ``PettingZooWrapper``) can train on it. One game, both
players act at once, advanced by the same step as the batched torchrl env
(:func:`learngame.envs.game_env.game_transition`: projection onto the speed circle, the referee, the zero-sum
reward of :mod:`learngame.envs.game_env`); ``tests/envs/test_pettingzoo.py`` checks that the two agree step for step
and runs ``pettingzoo.test.parallel_api_test``.

- observation of each agent: ONLY its information set (:mod:`learngame.game.info`), packed in the layout of
  :mod:`learngame.policies.packing` (``observation="info"``, pursuer 19 columns, evader 16; the pursuer's
  never holds the true ``rho``), or the learned policies' features (``"world"`` / ``"los"``); a
  ``Box(-inf, inf)`` of ``obs_dtype`` (float32 by default);
- action: ``Box(-1, 1, (2,), float32)``, a heading command projected onto ``|u| = u_c`` / ``|v| = v_c`` (a zero
  or non-finite command is refused by the referee);
- both agents terminate together on capture or a collision, are truncated together at ``t_max``, and then
  leave ``agents`` (PettingZoo's convention); ``infos[agent]`` holds the outcome, ``t`` and ``t_event``.

Scenarios: the fixed ``scenario``, or a draw from ``distribution`` seeded by ``reset(seed=...)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from pettingzoo import ParallelEnv

from learngame.envs.game_env import game_setup, game_transition
from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.info import info_for
from learngame.game.referee import initial_state
from learngame.game.scenario import dtype_of, sample_params, scenario_params
from learngame.infra.threads import small_tensor_threads
from learngame.policies.features import FEATURE_KINDS, feature_dim, features_for
from learngame.policies.packing import info_dim, pack_info

AGENTS = ("pursuer", "evader")


class PursuitEvasionParallelEnv(ParallelEnv):
    """The game for two agents acting simultaneously (see the module docstring).

    Args:
        scenario: a :class:`ScenarioConfig` or a mapping of its fields; default ``ScenarioConfig()``.
        distribution: optional :class:`DistributionConfig` (or mapping): each reset draws a new scenario.
        observation: ``"info"`` (the packed information set) or a feature kind, ``"world"`` / ``"los"``.
        event_mode: ``"discrete"`` / ``"continuous"``; default the scenario's.
        time_cost: the pursuer's per-step time-cost weight (:mod:`learngame.envs.game_env`).
        obs_dtype: numpy dtype of the observations (``"float32"`` or ``"float64"``).
        dtype: torch dtype of the simulation. device: torch device of the simulation.
    """

    metadata = {"name": "learngame_pursuit_evasion_v0", "render_modes": [], "is_parallelizable": True}

    def __init__(
        self,
        scenario: ScenarioConfig | dict[str, Any] | None = None,
        distribution: DistributionConfig | dict[str, Any] | None = None,
        observation: str = "info",
        event_mode: str | None = None,
        time_cost: float = 1.0,
        obs_dtype: str = "float32",
        dtype: torch.dtype | str = torch.float64,
        device: str | torch.device = "cpu",
        render_mode: str | None = None,
    ) -> None:
        self.scenario, self.distribution, event_mode = game_setup(scenario, distribution, event_mode)
        if observation != "info" and observation not in FEATURE_KINDS:
            raise ValueError(f"observation: must be 'info' or one of {FEATURE_KINDS}, got {observation!r}")
        if render_mode is not None:
            raise ValueError("render_mode: this view has no renderer (use learngame.envs.gym_env's rgb_array views)")
        self.render_mode = None
        self.observation = observation
        self.event_mode = event_mode
        self.time_cost = float(time_cost)
        if obs_dtype not in ("float32", "float64"):
            raise ValueError(f"obs_dtype: must be 'float32' or 'float64', got {obs_dtype!r}")
        self.obs_dtype = np.dtype(obs_dtype)
        self.dtype = dtype_of(dtype) if isinstance(dtype, str) else dtype
        self.device = torch.device(device)
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        dims = {a: info_dim(a) if observation == "info" else feature_dim(a, observation) for a in AGENTS}
        self.observation_spaces = {a: spaces.Box(-np.inf, np.inf, (dims[a],), self.obs_dtype) for a in AGENTS}
        self.action_spaces = {a: spaces.Box(-1.0, 1.0, (2,), np.float32) for a in AGENTS}
        self._fixed = scenario_params(self.scenario, 1, self.device, self.dtype) if distribution is None else None
        self._gen = torch.Generator(device="cpu")
        self._rng = np.random.default_rng()
        self.params = None
        self.state = None

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self.action_spaces[agent]

    # ----------------------------------------------------------------------------------------------
    def _observe(self, agent: str) -> np.ndarray:
        info = info_for(agent, self.state, self.params)  # the agent's information set only
        x = pack_info(agent, info) if self.observation == "info" else features_for(agent, info, self.observation)
        return x[0].cpu().numpy().astype(self.obs_dtype)

    def _infos(self) -> dict[str, dict[str, Any]]:
        code = int(self.state["outcome"][0])
        info = {"outcome": Outcome.name_of(code), "t": float(self.state["t"][0]),
                "t_event": float(self.state["t_event"][0])}
        return {a: dict(info) for a in self.agents}

    @small_tensor_threads()
    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if self.distribution is not None:
            self._gen.manual_seed(int(self._rng.integers(2**62)))
            self.params = sample_params(self.distribution, self.scenario, 1, self._gen, self.device, self.dtype)
        else:
            self.params = self._fixed
        self.state = initial_state(self.params)
        self.agents = list(AGENTS)
        return {a: self._observe(a) for a in self.agents}, self._infos()

    @small_tensor_threads()
    def step(self, actions: dict[str, Any]):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the game is over: call reset()")
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step: actions lack {', '.join(missing)}")
        u, v = (torch.as_tensor(np.asarray(actions[a], dtype=np.float64), dtype=self.dtype, device=self.device)
                .reshape(1, 2) for a in AGENTS)
        with torch.no_grad():
            self.state, r_p = game_transition(self.state, self.params, u, v, self.event_mode, self.time_cost)
        code = int(self.state["outcome"][0])
        ended = code in (Outcome.capture, Outcome.pursuer_collision, Outcome.evader_collision)
        timeout = code == Outcome.timeout
        r = float(r_p[0])
        obs = {a: self._observe(a) for a in self.agents}
        rewards = {"pursuer": r, "evader": -r}
        terminations = {a: ended for a in self.agents}
        truncations = {a: timeout for a in self.agents}
        infos = self._infos()
        if ended or timeout:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass


def parallel_env(**kwargs: Any) -> PursuitEvasionParallelEnv:
    """PettingZoo's conventional constructor name."""
    return PursuitEvasionParallelEnv(**kwargs)
