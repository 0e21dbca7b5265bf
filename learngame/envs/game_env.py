"""Batched two-player torchrl environment of the pursuit-evasion game (Sec. 5, eqs. pegame_dyn, ter_cond).

:class:`PursuitEvasionEnv` is a *stateless* :class:`torchrl.envs.EnvBase` in the style of torchrl's
``PendulumEnv``: the scenario parameters live in the TensorDict under ``("referee", "params")`` (see
:mod:`learngame.game.scenario`) and the referee state under ``("referee", "state")``, so a batch of ``B`` different games
(e.g. sampled from a :class:`~learngame.game.config.DistributionConfig`) steps at once. Dynamics, events and
information sets are never re-implemented here: every step calls :func:`learngame.game.referee.referee_step`
and the observations are built from :func:`learngame.game.info.pursuer_info` / :func:`learngame.game.info.evader_info`.

TensorDict layout (batch ``[B]``; :attr:`PursuitEvasionEnv.group_map` names the two player groups)::

    ("pursuer", "action")       [B, 2]  heading command in [-1, 1]^2 (the spec is Bounded, like the gymnasium
                                        Box); projected onto |u| = u_c (a zero or non-finite command of a
                                        running game is refused: referee ActionError)
    ("evader", "action")        [B, 2]  same, onto |v| = v_c
    ("pursuer", "observation")  [B, F_P] flat vector from I_P only (the policies' features, FEATURE_NAMES)
    ("evader", "observation")   [B, F_E] flat vector from I_E only
    ("pursuer", "info", k)      the pursuer's information set, k in learngame.game.info.PURSUER_KEYS (never rho)
    ("evader", "info", k)       the evader's information set, k in learngame.game.info.EVADER_KEYS
    ("pursuer", "reward")       [B, 1]  zero-sum: ("evader", "reward") == -("pursuer", "reward")
    "done" / "terminated" / "truncated"  [B, 1] shared by both players
    "outcome" [B] long (learngame.game.events.Outcome), "t_event" [B] (event time, exact in continuous mode)
    ("referee", "state")   the referee state (learngame.game.referee.STATE_KEYS; holds the TRUE obstacle x_w)
    ("referee", "params")  the scenario (holds the TRUE rho)

What a policy may read (:func:`policy_keys`): its own group's ``observation`` and ``info`` plus the shared
``done``/``terminated``/``truncated``/``outcome``/``t_event``, never the other group and never the
``"referee"`` group, which carries the truth the pursuer must not see. A torchrl module for the pursuer is
``TensorDictModule(net, in_keys=[("pursuer", "observation")], out_keys=[("pursuer", "action")])``; the leak
test in ``tests/envs/test_envs.py`` checks that every key in ``policy_keys("pursuer")`` is bit-identical when only
the true ``rho`` changes. Each group holds one agent, so its tensors carry no agent dimension (torchrl's
multi-agent modules with ``n_agents=1`` need an ``unsqueeze(-2)``).

Reward (per player, zero-sum). The paper's payoff is the capture time ``J = t_cap`` (eq. tc_cost), which
the pursuer minimises. The pursuer is charged ``-time_cost * h / t_max`` for every step it plays
(``h`` = the step's duration, shorter than ``dt`` when a continuous-mode event ends it inside the step) and
gets a terminal reward when the game ends: ``+1`` for capture, ``-1`` for his own collision with the true
obstacle, ``+1`` when the evader collides, ``0`` on timeout. The evader receives the negative. With the
default ``time_cost = 1`` the pursuer's return is ``terminal(outcome) - t_end / t_max``: capture beats
timeout (``-1``), which beats any pursuer collision (``< -1``). Finished (frozen) games earn ``0``.

Resets: ``reset()`` draws fresh scenarios (from the distribution when one is given, otherwise the fixed
scenario); ``reset(td)`` with a ``("referee", "params")`` entry and no ``"_reset"`` mask starts those
scenarios instead (stateless style). A ``"_reset"`` mask ``[B, 1]`` (batched auto-reset in ``rollout``/collectors, or a
manual partial reset) restarts only the masked games, with fresh draws (or the fixed scenario), leaving the
other games untouched. Every update is out of place, so a rollout can be differentiated
from its final state back to the first actions.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
from tensordict import TensorDict, TensorDictBase
from torch import Tensor
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, TensorSpec, Unbounded
from torchrl.envs.common import EnvBase

from learngame.game.config import DistributionConfig, GameConfig, ScenarioConfig
from learngame.game.events import Outcome
from learngame.game.info import EVADER_KEYS, PLAYERS, PURSUER_KEYS, evader_info, pursuer_info
from learngame.game.referee import check_strategy_action, initial_state, referee_step
from learngame.game.scenario import dtype_of, sample_params, scenario_params
from learngame.infra.config import from_dict
from learngame.infra.threads import small_tensor_threads
from learngame.policies.features import FEATURE_KINDS, feature_dim, features_for
from learngame.strategies.base import Strategy, unit_heading

REFEREE = "referee"
"""Group of the referee's private entries (true state and scenario): no policy reads it."""
SHARED_KEYS = ("done", "terminated", "truncated", "outcome", "t_event")
"""Root entries both players may read: the game is over for both at the same time."""


def policy_keys(player: str) -> list:
    """Every TensorDict key a ``player``'s policy may read: its observation, its information set, the shared flags.

    The information-set keys are those of :mod:`learngame.game.info` (``PURSUER_KEYS`` never holds ``rho``).
    """
    if player not in PLAYERS:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    info = PURSUER_KEYS if player == "pursuer" else EVADER_KEYS
    return [(player, "observation"), *((player, "info", k) for k in info), *SHARED_KEYS]

OUTCOME_REWARD = {
    Outcome.running: 0.0,
    Outcome.capture: 1.0,
    Outcome.pursuer_collision: -1.0,
    Outcome.evader_collision: 1.0,
    Outcome.timeout: 0.0,
}
"""The pursuer's terminal reward per outcome (the evader gets the negative)."""

OBS_DIM = {p: feature_dim(p) for p in PLAYERS}
"""Length of each player's flat observation: the learned policies' features, so env and policy agree."""


def observation_from_info(player: str, info: TensorDictBase) -> Tensor:
    """Flat observation ``[B, OBS_DIM[player]]`` computed from the player's information set ONLY.

    It is exactly the learned policies' input, :func:`learngame.policies.features.features_for` (column
    names in :data:`learngame.policies.features.FEATURE_NAMES`), so a policy trained on expert data acts
    on env observations unchanged. Nothing but ``info`` is read, so the pursuer's vector cannot depend
    on the true ``rho`` (see the leak test).
    """
    return features_for(player, info)


def project_action(action: Tensor, speed: Tensor) -> Tensor:
    """Project a 2-D command onto the speed circle ``|a| = speed`` (players choose headings, eq. pegame_dyn).

    Differentiable away from ``a = 0``. A zero command has no heading: it maps to zero velocity, which the
    referee refuses for a running game (:class:`learngame.game.referee.ActionError`), as it refuses NaN/inf.
    """
    return unit_heading(action, speed)


@functools.lru_cache(maxsize=16)
def _reward_table(dtype: torch.dtype, device: torch.device) -> Tensor:
    return torch.tensor([OUTCOME_REWARD[Outcome(i)] for i in range(len(Outcome))], dtype=dtype, device=device)


def pursuer_reward(state: TensorDictBase, new_state: TensorDictBase, params: TensorDictBase,
                   time_cost: float = 1.0) -> Tensor:
    """The pursuer's reward ``[B]`` for the step ``state -> new_state`` (the evader's is its negative).

    ``-time_cost * h / t_max`` for a step played (``h = t_new - t``) plus ``OUTCOME_REWARD`` when the game
    ends in this step; zero for games that had already ended.
    """
    running = state["outcome"] == Outcome.running
    terminal = _reward_table(params["dt"].dtype, params["dt"].device)[new_state["outcome"]]
    h = new_state["t"] - state["t"]
    r = terminal - time_cost * h / params["t_max"]
    return torch.where(running, r, torch.zeros_like(r))


def game_setup(
    scenario: ScenarioConfig | dict | None, distribution: DistributionConfig | dict | None, event_mode: str | None,
) -> tuple[ScenarioConfig, DistributionConfig | None, str]:
    """The scenario (default :class:`ScenarioConfig`), the distribution (``None``: the fixed scenario) and the
    referee's event mode of a gymnasium / PettingZoo view, mappings read as configs and all of them checked."""
    if isinstance(scenario, dict):
        scenario = from_dict(ScenarioConfig, scenario, "scenario")
    scenario = scenario if scenario is not None else ScenarioConfig()
    scenario.validate("scenario")
    if isinstance(distribution, dict):
        distribution = from_dict(DistributionConfig, distribution, "distribution")
    if distribution is not None:
        distribution.validate("distribution")
    mode = event_mode if event_mode is not None else scenario.event_mode
    if mode not in ("discrete", "continuous"):
        raise ValueError(f"event_mode: must be 'discrete' or 'continuous', got {mode!r}")
    return scenario, distribution, mode


def game_transition(
    state: TensorDictBase, params: TensorDictBase, u_cmd: Tensor, v_cmd: Tensor, mode: str = "discrete",
    time_cost: float = 1.0,
) -> tuple[TensorDictBase, Tensor]:
    """One step shared by the torchrl env and the gymnasium views: project, referee, reward.

    Returns ``(new_state, pursuer_reward [B])``.
    """
    u = project_action(u_cmd, params["u_c"])
    v = project_action(v_cmd, params["v_c"])
    new_state = referee_step(state, params, u, v, mode)
    return new_state, pursuer_reward(state, new_state, params, time_cost)


def _leaf_spec(x: Tensor) -> TensorSpec:
    if x.dtype == torch.bool:
        return Categorical(2, shape=x.shape, dtype=torch.bool, device=x.device)
    return Unbounded(shape=x.shape, dtype=x.dtype, device=x.device)


def _spec_from_td(td: TensorDictBase) -> Composite:
    """Unbounded specs (Categorical for booleans) mirroring a TensorDict's structure."""
    return Composite(
        {k: _spec_from_td(v) if isinstance(v, TensorDictBase) else _leaf_spec(v) for k, v in td.items()},
        shape=td.batch_size, device=td.device,
    )


class PursuitEvasionEnv(EnvBase):
    """Batched two-player pursuit-evasion game with an uncertain moving obstacle (module docstring: layout).

    Args:
        scenario: the game instance (also the base of a distribution's draws); default ``ScenarioConfig()``.
        batch_size: number of games ``B`` stepped at once (an int or ``[B]``).
        distribution: if given, every reset draws scenarios with :func:`learngame.game.scenario.sample_params`
            from the env's own ``torch.Generator`` (seeded by ``seed`` / :meth:`set_seed`).
        params: an explicit params TensorDict ``[B]`` to use instead of ``scenario`` (no distribution);
            its floating dtype overrides ``dtype``.
        event_mode: ``"discrete"`` or ``"continuous"``; default the scenario's ``event_mode``.
        time_cost: weight of the pursuer's per-step time cost (``1`` -> the full horizon costs 1).
        seed: seed of the env's generator (drawn from torch's global RNG when ``None``).
        device: where specs and tensors live. Sampling happens on a CPU generator and is moved to
            ``device``, so the same seed gives the same scenarios on every device.

    ``reset`` and ``step`` run under the library's thread policy (:func:`learngame.infra.threads.small_tensor_threads`:
    one intra-op thread, the caller's setting restored on return). For very large batches on an idle
    machine more threads can pay: ``LEARNGAME_THREADS=N`` or ``with small_tensor_threads(N):`` around the loop.
        dtype: floating dtype of params, state and observations (``torch.float32`` or ``"float64"``).
        observation_kind: feature kind of ``(player, "observation")``, ``"world"`` (default) or ``"los"``
            (:mod:`learngame.policies.features`): match a checkpoint's ``features`` to feed it the
            observation (``PolicyStrategy.as_tensordict_module(source="observation")``).
    """

    batch_locked = True  # the params hold B games: every TensorDict in and out is [B]
    _supports_set_state = False
    rng: torch.Generator | None = None

    def __init__(
        self,
        scenario: ScenarioConfig | None = None,
        *,
        batch_size: int | Sequence[int] = 1,
        distribution: DistributionConfig | None = None,
        params: TensorDictBase | None = None,
        event_mode: str | None = None,
        time_cost: float = 1.0,
        seed: int | None = None,
        device: str | torch.device | None = None,
        dtype: torch.dtype | str = torch.float32,
        observation_kind: str = "world",
    ) -> None:
        if observation_kind not in FEATURE_KINDS:
            raise ValueError(f"observation_kind: must be one of {FEATURE_KINDS}, got {observation_kind!r}")
        self.observation_kind = observation_kind
        device = torch.device(device if device is not None else "cpu")
        self.scenario = scenario if scenario is not None else ScenarioConfig()
        self.scenario.validate("scenario")
        if distribution is not None:
            distribution.validate("distribution")
            if params is not None:
                raise ValueError("params: give either explicit params or a distribution, not both")
        self.distribution = distribution
        self.dtype = dtype_of(dtype) if isinstance(dtype, str) else dtype
        if params is not None:
            B = int(params.batch_size[0])
            params = params.to(device)
            self.dtype = params["dt"].dtype
        else:
            B = int(batch_size) if isinstance(batch_size, int) else int(tuple(batch_size)[0])
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.event_mode = event_mode if event_mode is not None else self.scenario.event_mode
        if self.event_mode not in ("discrete", "continuous"):
            raise ValueError(f"event_mode: must be 'discrete' or 'continuous', got {self.event_mode!r}")
        self.time_cost = float(time_cost)
        self._fixed_params = params if params is not None else (
            scenario_params(self.scenario, B, device, self.dtype) if distribution is None else None
        )
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)
        # specs from a throwaway draw, so the first reset is the seed's first draw
        self._make_specs(self._fixed_params if self._fixed_params is not None else sample_params(
            distribution, self.scenario, B, torch.Generator().manual_seed(0), device, self.dtype))

    @classmethod
    def from_config(cls, cfg: GameConfig, batch_size: int = 1, **kwargs) -> PursuitEvasionEnv:
        """Env of a :class:`~learngame.game.config.GameConfig` (scenario, distribution, seed, device, dtype)."""
        kw = dict(distribution=cfg.distribution, seed=cfg.seed, device=cfg.device, dtype=cfg.dtype)
        kw.update(kwargs)
        return cls(cfg.scenario, batch_size=batch_size, **kw)

    @property
    def group_map(self) -> dict[str, list[str]]:
        """torchrl's multi-agent grouping: one group per player, each holding that single agent."""
        return {p: [p] for p in PLAYERS}

    def rand_action(self, tensordict: TensorDictBase | None = None) -> TensorDictBase:
        """Uniform heading commands in ``[-1, 1]^2`` for both players (written into ``tensordict`` if given)."""
        r = self.full_action_spec.rand()
        if tensordict is None:
            return r
        tensordict.update(r)
        return tensordict

    # ----------------------------------------------------------------------------------------------
    def _new_params(self, mask: Tensor | None = None) -> TensorDict:
        """Fresh params ``[B]``; with a reset ``mask`` only the masked rows are drawn (others are filler)."""
        if self.distribution is None:
            return self._fixed_params.clone()
        B = self.batch_size[0]
        if mask is None:
            return sample_params(self.distribution, self.scenario, B, self.rng, self.device, self.dtype)
        mask = mask.reshape(B)
        n = int(mask.sum())
        if n in (0, B):
            return sample_params(self.distribution, self.scenario, B, self.rng, self.device, self.dtype)
        drawn = sample_params(self.distribution, self.scenario, n, self.rng, self.device, self.dtype)
        # row b takes draw number (#masked rows before b): masked rows get distinct draws, in order
        idx = (torch.cumsum(mask.long(), 0) - 1).clamp_min(0)
        return drawn[idx]

    def _observe(self, state: TensorDictBase, params: TensorDictBase) -> dict:
        p_info = pursuer_info(state, params)
        e_info = evader_info(state, params)
        return {
            (REFEREE, "state"): state,
            (REFEREE, "params"): params,
            "outcome": state["outcome"],
            "t_event": state["t_event"],
            ("pursuer", "info"): p_info,
            ("pursuer", "observation"): features_for("pursuer", p_info, self.observation_kind),
            ("evader", "info"): e_info,
            ("evader", "observation"): features_for("evader", e_info, self.observation_kind),
        }

    def _make_specs(self, params: TensorDictBase) -> None:
        B = self.batch_size
        sample = TensorDict(self._observe(initial_state(params), params), batch_size=B, device=self.device)
        obs_spec = _spec_from_td(sample)
        n_out = len(Outcome)
        obs_spec["outcome"] = Categorical(n_out, shape=B, dtype=torch.long, device=self.device)
        obs_spec[REFEREE, "state", "outcome"] = Categorical(n_out, shape=B, dtype=torch.long, device=self.device)
        self.observation_spec = obs_spec
        self.state_spec = Composite({REFEREE: obs_spec[REFEREE].clone()}, shape=B, device=self.device)
        heading = Bounded(-1.0, 1.0, shape=(*B, 2), dtype=self.dtype, device=self.device)
        self.full_action_spec = Composite(
            {p: Composite(action=heading.clone(), shape=B, device=self.device) for p in PLAYERS},
            shape=B, device=self.device,
        )
        self.full_reward_spec = Composite(
            {p: Composite(reward=Unbounded(shape=(*B, 1), dtype=self.dtype, device=self.device), shape=B,
                          device=self.device) for p in PLAYERS},
            shape=B, device=self.device,
        )
        done = Categorical(2, shape=(*B, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = Composite(done=done, terminated=done.clone(), truncated=done.clone(), shape=B,
                                        device=self.device)

    def _set_seed(self, seed: int | None) -> None:
        rng = torch.Generator(device="cpu")
        if seed is None:  # a draw from torch's global RNG (which is left otherwise untouched)
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        rng.manual_seed(int(seed))
        self.rng = rng

    # ----------------------------------------------------------------------------------------------
    @small_tensor_threads()
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        keys = tensordict.keys(include_nested=True) if tensordict is not None else ()
        if (REFEREE, "params") in keys and "_reset" not in keys:
            params = tensordict.get((REFEREE, "params"))
        else:
            params = self._new_params(tensordict.get("_reset") if "_reset" in keys else None)
        state = initial_state(params)
        out = self._observe(state, params)
        false = torch.zeros((*self.batch_size, 1), dtype=torch.bool, device=self.device)
        out.update(done=false, terminated=false.clone(), truncated=false.clone())
        return TensorDict(out, batch_size=self.batch_size, device=self.device)

    @small_tensor_threads()
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        params = tensordict.get((REFEREE, "params"))
        state = tensordict.get((REFEREE, "state"))
        new_state, r_p = game_transition(
            state, params, tensordict.get(("pursuer", "action")), tensordict.get(("evader", "action")),
            self.event_mode, self.time_cost,
        )
        outcome = new_state["outcome"]
        truncated = (outcome == Outcome.timeout).unsqueeze(-1)
        done = (outcome != Outcome.running).unsqueeze(-1)
        out = self._observe(new_state, params)
        r_p = r_p.unsqueeze(-1)
        out.update({("pursuer", "reward"): r_p, ("evader", "reward"): -r_p,
                    "done": done, "terminated": done & ~truncated, "truncated": truncated})
        return TensorDict(out, batch_size=tensordict.batch_size, device=self.device)


class StrategyPolicy:
    """Drive both players of a :class:`PursuitEvasionEnv` TensorDict with :class:`Strategy` objects.

    Each strategy sees only its own ``(player, "info")`` entry; games that were just (re)started
    (``state.step == 0``) trigger ``strategy.reset(info, mask)`` so warm starts are cleared. The strategies'
    velocities are written as unit headings (inside the Bounded action spec; the env scales them back to the
    player's speed). Runs under the library's thread policy (:mod:`learngame.infra.threads`). Usable as
    ``env.rollout(n, policy=StrategyPolicy(p, e))``.
    """

    def __init__(self, pursuer: Strategy, evader: Strategy) -> None:
        self.strategies = {"pursuer": pursuer, "evader": evader}

    @small_tensor_threads()
    def __call__(self, tensordict: TensorDictBase) -> TensorDictBase:
        fresh = tensordict.get((REFEREE, "state", "step")) == 0
        any_fresh = bool(fresh.any())
        running = tensordict.get((REFEREE, "state", "outcome")) == Outcome.running
        for player, strat in self.strategies.items():
            info = tensordict.get((player, "info"))
            if any_fresh:
                strat.reset(info, mask=fresh)
            out = check_strategy_action(strat, info, strat.act(info), running)  # errors name the strategy
            tensordict.set((player, "action"), unit_heading(out["action"], torch.ones_like(info["t"])))
        return tensordict
