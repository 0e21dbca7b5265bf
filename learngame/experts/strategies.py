"""RHC expert strategies (Algorithm 1 and E_d) behind the :class:`Strategy` interface, and their factories.

Registry specs (``learngame.strategies.registry``): pursuer ``rhc`` -> :func:`make_rhc_pursuer` (P_o when
his ``Q = 0``, else P_r; Q and the uncertainty parametrisation come from his information set), evader
``rhc`` -> :func:`make_rhc_evader` (E_o), evader ``deceptive`` -> :func:`make_deceptive_evader` (E_d).

Each strategy keeps per-row warm starts (its previous plan shifted by one step, last heading
repeated) for both players, cleared by :meth:`reset` or automatically for rows at ``t == 0``. ``act``
returns ``action [B, 2]``, ``lookahead [B, N, 2]`` (own plan), ``lookahead_opponent [B, N, 2]`` and the
per-decision diagnostics (also kept in ``last_stats``): ``converged, sweeps, violation, feasible,
seg_violation, objective, wall_time``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.experts.spec import GameFields
from learngame.experts.torch_backend.gauss_seidel import GameSolution, GSOptions, solve_deceptive, solve_game
from learngame.experts.torch_backend.solver import SolverOptions
from learngame.game.config import ScenarioConfig
from learngame.game.dynamics import heading_to_velocity
from learngame.game.info import PURSUER_KEYS
from learngame.game.sensitivity import RELEVANCE_FUNCTIONS
from learngame.infra.config import ConfigError
from learngame.infra.threads import small_tensor_threads
from learngame.strategies.base import Strategy, settings_from


@dataclass
class RHCSettings(GameFields):
    """Settings of the RHC experts (``<player>.settings`` in YAML): the game's settings
    (:class:`~learngame.experts.spec.GameFields`: horizon, Gauss-Seidel test, starts, constraints, risk time,
    tie rule, payoff) and how this strategy runs them."""

    relevance: str | None = None
    """Relevance function of the pursuer's risk; default: the scenario's."""
    warm_start: bool = True
    """Reuse the previous decision's plans (shifted one step)."""
    max_iter: int = 100
    """Newton iterations per single optimisation (per start)."""
    backend: str = "auto"
    """Inner solver: ``numba`` (compiled scalar code, CPU), ``torch`` (batched tensor ops, any device) or
    ``auto`` (numba for CPU float64 work when installed, else torch)."""
    device: str | None = None
    """Solve on this device (default: the information set's)."""
    dtype: str | None = None
    """Solve in this dtype (float32/float64; default: the information set's)."""

    def validate(self, prefix: str) -> None:
        if self.N < 1:
            raise ConfigError(f"{prefix}.N: must be >= 1, got {self.N}")
        if self.tol <= 0:
            raise ConfigError(f"{prefix}.tol: must be > 0, got {self.tol}")
        if self.max_sweeps < 1:
            raise ConfigError(f"{prefix}.max_sweeps: must be >= 1, got {self.max_sweeps}")
        if self.n_starts < 1:
            raise ConfigError(f"{prefix}.n_starts: must be >= 1, got {self.n_starts}")
        if self.risk_starts < 0:
            raise ConfigError(f"{prefix}.risk_starts: must be >= 0, got {self.risk_starts}")
        if self.max_iter < 1:
            raise ConfigError(f"{prefix}.max_iter: must be >= 1, got {self.max_iter}")
        if self.margin < 0:
            raise ConfigError(f"{prefix}.margin: must be >= 0, got {self.margin}")
        if not 0 < self.viol_tol < 1e-2:
            raise ConfigError(f"{prefix}.viol_tol: must be in (0, 1e-2), got {self.viol_tol}")
        if self.objective not in ("paper", "capture"):
            raise ConfigError(f"{prefix}.objective: must be 'paper' or 'capture', got {self.objective!r}")
        if not 0 <= self.tie_tol < 1e-2:
            raise ConfigError(f"{prefix}.tie_tol: must be in [0, 1e-2), got {self.tie_tol}")
        if self.relevance is not None and self.relevance not in RELEVANCE_FUNCTIONS:
            raise ConfigError(f"{prefix}.relevance: unknown {self.relevance!r}; choose from {sorted(RELEVANCE_FUNCTIONS)}")
        if self.risk_time not in ("absolute", "horizon"):
            raise ConfigError(f"{prefix}.risk_time: must be 'absolute' or 'horizon', got {self.risk_time!r}")
        if self.backend not in ("auto", "numba", "torch"):
            raise ConfigError(f"{prefix}.backend: must be auto, numba or torch, got {self.backend!r}")
        if self.dtype is not None and self.dtype not in ("float32", "float64"):
            raise ConfigError(f"{prefix}.dtype: must be float32 or float64, got {self.dtype!r}")


@dataclass
class DeceptiveSettings(RHCSettings):
    """Settings of the deceptive evader E_d (paper: pure deception, alpha_o = 0, alpha_d = 1)."""

    n_starts: int = 9
    """Constant-heading starts around fleeing (plus half as many towards the obstacle): E_d's single
    optimisation is cheap but has more local optima than the Gauss-Seidel games."""

    alpha_o: float = 0.0
    """Weight of the original payoff J."""
    alpha_d: float = 1.0
    """Weight of the deception payoff D."""
    pursuer_model: str = "pure_pursuit"
    """The evader's model of the pursuer's feedback law (``pure_pursuit``, or ``module:function`` with the
    signature of ``learngame.game.dynamics.pure_pursuit_rollout``)."""

    def validate(self, prefix: str) -> None:
        super().validate(prefix)
        if self.alpha_o < 0 or self.alpha_d < 0 or self.alpha_o + self.alpha_d == 0:
            raise ConfigError(f"{prefix}.alpha_o: alpha_o, alpha_d must be >= 0 and not both 0")
        if self.pursuer_model != "pure_pursuit" and ":" not in self.pursuer_model:
            raise ConfigError(f"{prefix}.pursuer_model: 'pure_pursuit' or 'module:function', got {self.pursuer_model!r}")


def _resolve_model(name: str):
    from learngame.game.dynamics import pure_pursuit_rollout

    if name == "pure_pursuit":
        return pure_pursuit_rollout
    import importlib

    mod, fn = name.split(":", 1)
    return getattr(importlib.import_module(mod), fn)


class _RHCBase(Strategy):
    """Shared machinery: settings -> options, device/dtype moves, warm starts, outputs."""

    def __init__(self, settings: RHCSettings, scenario: ScenarioConfig):
        self.settings = settings
        self.opts = GSOptions(**{**settings.game_fields(), "relevance": settings.relevance or scenario.relevance},
                              solver=SolverOptions(max_iter=settings.max_iter, backend=settings.backend))
        self._warm_p: Tensor | None = None
        self._warm_e: Tensor | None = None
        self.last_stats: TensorDict | None = None

    # -- state ------------------------------------------------------------------------------------
    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:
        if mask is None or self._warm_p is None:
            self._warm_p = self._warm_e = None
            return
        m = mask.to(self._warm_p.device).unsqueeze(-1)
        self._warm_p = torch.where(m, torch.nan, self._warm_p)
        self._warm_e = torch.where(m, torch.nan, self._warm_e)

    def _warm(self, info: TensorDict, rows: Tensor | None) -> tuple[Tensor | None, Tensor | None]:
        """Previous plans of these rows, shifted one step (NaN rows start cold: new episodes, t == 0)."""
        if not self.settings.warm_start or self._warm_p is None:
            return None, None
        if rows is None:
            if self._warm_p.shape[0] != info.shape[0]:
                return None, None
            wp, we = self._warm_p, self._warm_e
        else:
            if int(rows.max()) >= self._warm_p.shape[0]:
                return None, None
            r = rows.to(self._warm_p.device)
            wp, we = self._warm_p[r], self._warm_e[r]
        fresh = (info["t"] == 0).unsqueeze(-1).to(wp.device)
        return torch.where(fresh, torch.nan, wp), torch.where(fresh, torch.nan, we)

    def _store(self, sol: GameSolution, rows: Tensor | None) -> None:
        def shift(th: Tensor) -> Tensor:
            return torch.cat([th[:, 1:], th[:, -1:]], 1)

        wp, we = shift(sol.theta_p), shift(sol.theta_e)
        if rows is None:
            self._warm_p, self._warm_e = wp, we
            return
        size = int(rows.max()) + 1
        if self._warm_p is None or self._warm_p.shape[0] < size or self._warm_p.shape[1] != wp.shape[1]:
            n = size if self._warm_p is None else max(size, self._warm_p.shape[0])
            self._warm_p = torch.full((n, wp.shape[1]), torch.nan, dtype=wp.dtype, device=wp.device)
            self._warm_e = torch.full((n, we.shape[1]), torch.nan, dtype=we.dtype, device=we.device)
        r = rows.to(wp.device)
        self._warm_p = self._warm_p.index_copy(0, r, wp)
        self._warm_e = self._warm_e.index_copy(0, r, we)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    @small_tensor_threads()
    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        self._check_info(info)
        t0 = time.perf_counter()
        x = self._prepare(info)
        wp, we = self._warm(x, rows)
        sol = self._solve(x, wp, we)
        self._store(sol, rows)
        return self._output(info, sol, self.player, time.perf_counter() - t0)

    def _check_info(self, info: TensorDict) -> None:
        """Hook: refuse information the player must not have."""

    def _solve(self, x: TensorDict, wp: Tensor | None, we: Tensor | None) -> GameSolution:
        raise NotImplementedError

    def _prepare(self, info: TensorDict) -> TensorDict:
        dev = torch.device(self.settings.device) if self.settings.device else info.device or info["x_p"].device
        out = info.to(dev)
        if self.settings.dtype is not None:
            dt = {"float32": torch.float32, "float64": torch.float64}[self.settings.dtype]
            out = out.apply(lambda x: x.to(dt) if x.is_floating_point() else x)
        return out

    def _output(self, info: TensorDict, sol: GameSolution, own: str, wall: float) -> TensorDict:
        like = info["x_p"]
        if own == "pursuer":
            th, speed, look, opp = sol.theta_p, info["u_c"], sol.lookahead_p, sol.lookahead_e
        else:
            th, speed, look, opp = sol.theta_e, info["v_c"], sol.lookahead_e, sol.lookahead_p
        act = heading_to_velocity(th[:, :1], speed.to(th.dtype).to(th.device))[:, 0]
        stats = sol.stats()
        B = info.shape[0]
        stats["wall_time"] = torch.full((B,), wall / max(B, 1), dtype=torch.float64, device=stats.device)
        self.last_stats = stats
        cast = lambda x: x.to(dtype=like.dtype, device=like.device)  # noqa: E731
        out = TensorDict(
            {"action": cast(act), "lookahead": cast(look), "lookahead_opponent": cast(opp)}, batch_size=info.batch_size
        )
        for k in ("converged", "sweeps", "violation", "feasible", "seg_violation", "cycled", "stalled",
                  "chosen_sweep", "tied"):
            out[k] = stats[k].to(like.device)
        return out


class RHCPursuer(_RHCBase):
    """Pursuer_Game of Algorithm 1: P_r with his RCS risk (``info["Q"]``), P_o where ``Q = 0``."""

    player = "pursuer"

    def _check_info(self, info: TensorDict) -> None:
        extra = set(info.keys()) - set(PURSUER_KEYS)
        if extra:
            raise ValueError(f"RHCPursuer: information set holds keys outside I_P: {sorted(extra)}")

    def _solve(self, x: TensorDict, wp: Tensor | None, we: Tensor | None) -> GameSolution:
        return solve_game(x, self.opts, "pursuer", wp, we)


class RHCEvader(_RHCBase):
    """Evader_Game of Algorithm 1 (E_o): her argmax against the TRUE obstacle."""

    player = "evader"

    def _solve(self, x: TensorDict, wp: Tensor | None, we: Tensor | None) -> GameSolution:
        return solve_game(x, self.opts, "evader", wp, we)


class DeceptiveEvader(_RHCBase):
    """E_d: maximise ``alpha_o J + alpha_d D`` against a pursuer model (pure pursuit by default)."""

    player = "evader"

    def __init__(self, settings: DeceptiveSettings, scenario: ScenarioConfig):
        super().__init__(settings, scenario)
        self.model = _resolve_model(settings.pursuer_model)

    def _solve(self, x: TensorDict, wp: Tensor | None, we: Tensor | None) -> GameSolution:
        s: DeceptiveSettings = self.settings  # type: ignore[assignment]
        return solve_deceptive(x, self.opts, s.alpha_o, s.alpha_d, we, self.model)


def _check_player(player: str, expected: str, name: str) -> None:
    if player != expected:
        raise ConfigError(f"{player}.strategy: {name!r} is a strategy of the {expected}, not of the {player}")


def make_rhc_pursuer(player: str, settings: dict[str, Any], scenario: ScenarioConfig) -> Strategy:
    """Registry factory of the pursuer ``rhc`` spec (:class:`RHCSettings`)."""
    _check_player(player, "pursuer", "rhc")
    return RHCPursuer(settings_from(RHCSettings, player, settings), scenario)


def make_rhc_evader(player: str, settings: dict[str, Any], scenario: ScenarioConfig) -> Strategy:
    """Registry factory of the evader ``rhc`` spec (E_o, :class:`RHCSettings`)."""
    _check_player(player, "evader", "rhc")
    return RHCEvader(settings_from(RHCSettings, player, settings), scenario)


def make_deceptive_evader(player: str, settings: dict[str, Any], scenario: ScenarioConfig) -> Strategy:
    """Registry factory of the evader ``deceptive`` spec (E_d, :class:`DeceptiveSettings`)."""
    _check_player(player, "evader", "deceptive")
    return DeceptiveEvader(settings_from(DeceptiveSettings, player, settings), scenario)
