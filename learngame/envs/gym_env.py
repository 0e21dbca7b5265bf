"""gymnasium single-agent views of the game: ``learngame/Pursuer-v0`` and ``learngame/Evader-v0``.

The agent plays one side; the other side is a configured :class:`~learngame.strategies.base.Strategy`
(default: the pursuer env plays against ``"flee"``, the evader env against ``"pure_pursuit"``). One game
(batch of 1) is advanced by the same shared step as the batched torchrl env
(:func:`learngame.envs.game_env.game_transition`, i.e. :func:`learngame.game.referee.referee_step`), with
numpy in and out:

- observation: ``Box(-inf, inf, (OBS_DIM[player],), float32)``, built only from the agent's information
  set (:func:`learngame.envs.game_env.observation_from_info`, columns ``FEATURE_NAMES[player]``);
- action: ``Box(-1, 1, (2,), float32)``, a heading command projected onto the speed circle ``|u| = u_c``
  (``|v| = v_c``); a zero or non-finite command is refused (``learngame.game.referee.ActionError``);
- reward: the agent's side of the zero-sum reward documented in :mod:`learngame.envs.game_env`;
- ``terminated`` on capture/collision, ``truncated`` on timeout (``t_max``; no extra TimeLimit);
- ``render_mode="rgb_array"``: a 320 x 320 frame of :func:`learngame.plotting.scene.render_frame` with the paper's
  colours (pursuer blue, evader red, nominal obstacle blue circle, true obstacle red circle, initial obstacle
  dashed black), the paths so far, the time and the outcome.

The simulation runs on ``device`` (``gym.make(..., device="cuda")``); numpy crosses the boundary on the CPU.
One game per step means tiny tensors, so ``reset`` and ``step`` run under the library's thread policy
(:func:`learngame.infra.threads.small_tensor_threads`: one intra-op thread, restored on return).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from learngame.envs.game_env import OBS_DIM, game_setup, game_transition, observation_from_info
from learngame.game.config import DistributionConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.info import info_for
from learngame.game.referee import check_strategy_action, initial_state, obstacles
from learngame.game.scenario import dtype_of, sample_params, scenario_params
from learngame.infra.threads import small_tensor_threads
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy

OPPONENT = {"pursuer": "evader", "evader": "pursuer"}


class GameViewEnv(gym.Env):
    """One player's view of the game against a fixed opponent strategy (base of the two registered envs).

    Args:
        scenario: a :class:`ScenarioConfig` or a mapping of its fields (``gym.make(..., scenario={...})``).
        distribution: optional :class:`DistributionConfig` (or mapping): each reset draws a new scenario,
            seeded from the env's ``np_random`` (so ``reset(seed=s)`` is reproducible).
        opponent: registry spec (``"flee"``, ``"pure_pursuit"``, ``"rhc"``, ``"checkpoint:PATH"``...) or a
            :class:`Strategy` instance for the other player.
        opponent_settings: settings mapping for the opponent spec.
        event_mode: ``"discrete"``/``"continuous"``; default the scenario's.
        time_cost: the pursuer's per-step time-cost weight (see :mod:`learngame.envs.game_env`).
        render_mode: ``None`` or ``"rgb_array"``.
        dtype: torch dtype of the internal simulation (observations are always float32).
        device: torch device of the internal simulation and of the opponent strategy (default CPU).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}
    player: ClassVar[str]
    default_opponent: ClassVar[str]

    def __init__(
        self,
        scenario: ScenarioConfig | dict[str, Any] | None = None,
        distribution: DistributionConfig | dict[str, Any] | None = None,
        opponent: str | Strategy | None = None,
        opponent_settings: dict[str, Any] | None = None,
        event_mode: str | None = None,
        time_cost: float = 1.0,
        render_mode: str | None = None,
        dtype: torch.dtype | str = torch.float64,
        device: str | torch.device = "cpu",
    ) -> None:
        self.device = torch.device(device)
        self.scenario, self.distribution, event_mode = game_setup(scenario, distribution, event_mode)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: must be one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.render_mode = render_mode
        self.event_mode = event_mode
        self.time_cost = float(time_cost)
        self.dtype = dtype_of(dtype) if isinstance(dtype, str) else dtype
        self.opponent_player = OPPONENT[self.player]
        if isinstance(opponent, Strategy):
            if opponent.player != self.opponent_player:
                raise ValueError(f"opponent: expected a {self.opponent_player} strategy, got a {opponent.player} one")
            self.opponent = opponent
        else:
            self.opponent = make_strategy(self.opponent_player, opponent or self.default_opponent,
                                          opponent_settings, self.scenario, device=str(self.device))
        self._sign = 1.0 if self.player == "pursuer" else -1.0
        self._fixed_params = scenario_params(self.scenario, 1, self.device, self.dtype) if distribution is None else None
        self._gen = torch.Generator(device="cpu")
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(OBS_DIM[self.player],), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.params = None
        self.state = None
        self._trail: list[tuple[np.ndarray, np.ndarray]] = []

    # ----------------------------------------------------------------------------------------------
    def _obs(self) -> np.ndarray:
        info = info_for(self.player, self.state, self.params)
        return observation_from_info(self.player, info)[0].cpu().numpy().astype(np.float32)

    def _info(self) -> dict[str, Any]:
        code = int(self.state["outcome"][0])  # one device sync per step for the whole info dict
        return {
            "outcome": Outcome.name_of(code),
            "t": float(self.state["t"][0]),
            "t_event": float(self.state["t_event"][0]),
        }

    def _record(self) -> None:
        self._trail.append((self.state["x_p"][0].cpu().numpy().copy(), self.state["x_e"][0].cpu().numpy().copy()))

    @small_tensor_threads()
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if self.distribution is not None:
            self._gen.manual_seed(int(self.np_random.integers(2**62)))
            self.params = sample_params(self.distribution, self.scenario, 1, self._gen, self.device, self.dtype)
        else:
            self.params = self._fixed_params
        self.state = initial_state(self.params)
        self.opponent.reset(info_for(self.opponent_player, self.state, self.params))
        self._trail = []
        self._record()
        return self._obs(), self._info()

    @small_tensor_threads()
    def step(self, action: np.ndarray):
        if self.state is None:
            raise RuntimeError("call reset() before step()")
        a = torch.as_tensor(np.asarray(action, dtype=np.float64), dtype=self.dtype, device=self.device).reshape(1, 2)
        with torch.no_grad():
            o_info = info_for(self.opponent_player, self.state, self.params)
            b = check_strategy_action(self.opponent, o_info, self.opponent.act(o_info))["action"]
            u, v = (a, b) if self.player == "pursuer" else (b, a)
            self.state, r_p = game_transition(self.state, self.params, u, v, self.event_mode, self.time_cost)
        self._record()
        code = int(self.state["outcome"][0])
        terminated = code in (Outcome.capture, Outcome.pursuer_collision, Outcome.evader_collision)
        truncated = code == Outcome.timeout
        return self._obs(), self._sign * float(r_p[0]), terminated, truncated, self._info()

    # ----------------------------------------------------------------------------------------------
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode; use render_mode='rgb_array'")
            return None
        if self.state is None:
            raise RuntimeError("call reset() before render()")
        from learngame.plotting.scene import render_frame

        p = self.params
        w_nom, w_true = (w[0] for w in obstacles(self.state, p))
        xp = np.stack([a for a, _ in self._trail])
        xe = np.stack([b for _, b in self._trail])
        label = f"t = {float(self.state['t'][0]):.2f}  {self._info()['outcome']}"
        return render_frame(xp[-1], xe[-1], w_nom, w_true, float(p["r_o"][0]), p["x_w0"][0], path_p=xp[:-1],
                            path_e=xe[:-1], size=320, label=label)


class PursuerEnv(GameViewEnv):
    """``learngame/Pursuer-v0``: the agent is the pursuer (information set I_P), the evader a strategy."""

    player = "pursuer"
    default_opponent = "flee"


class EvaderEnv(GameViewEnv):
    """``learngame/Evader-v0``: the agent is the evader (information set I_E), the pursuer a strategy."""

    player = "evader"
    default_opponent = "pure_pursuit"
