"""The game's typed schemas: a scenario (Sec. 5), a scenario distribution, a strategy spec, a simulation.

Plain dataclasses read by the generic typed-YAML engine (:mod:`learngame.infra.config`); every value is
checked in ``validate()`` with a one-line :class:`~learngame.infra.config.ConfigError` naming its key. No torch
here (only the relevance names are read from :mod:`learngame.game.sensitivity`, when a scenario is
validated), so a bad key fails before torch is imported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from learngame.infra.config import ConfigError, coerce, finite, int64, load_config, quote

CARTESIAN = ("rho_1", "rho_2")
POLAR = ("speed", "heading")


@dataclass
class VelocitySpec:
    """An obstacle velocity, given as Cartesian components or as speed and heading in degrees."""

    value: tuple[float, float] | None = None
    """Cartesian ``[rho_1, rho_2]``."""
    speed: float | None = None
    """Speed ``|rho|`` (with ``heading_deg``)."""
    heading_deg: float | None = None
    """Heading w.r.t. the x_1 axis, degrees."""

    @classmethod
    def from_yaml(cls, value: Any, key: str) -> VelocitySpec | None:
        """``[rho_1, rho_2]`` in YAML."""
        return cls(value=coerce(tuple[float, float], value, key)) if isinstance(value, (list, tuple)) else None

    def cartesian(self) -> tuple[float, float]:
        if self.value is not None:
            return (float(self.value[0]), float(self.value[1]))
        h = math.radians(self.heading_deg)  # type: ignore[arg-type]
        return (self.speed * math.cos(h), self.speed * math.sin(h))  # type: ignore[operator]


@dataclass
class ScenarioConfig:
    """One instance of the pursuit-evasion game of Sec. 5 (the names follow the paper)."""

    u_c: float = 1.0
    """Pursuer speed ``|u|``."""
    v_c: float = 0.6
    """Evader speed ``|v|``; the paper assumes ``u_c > v_c``."""
    eps: float = 0.3
    """Capture radius ``epsilon``."""
    r_o: float = 0.75
    """Obstacle radius."""
    dt: float = 0.1
    """Sampling interval ``Delta t``."""
    t_max: float = 20.0
    """Time limit; the game is truncated (``timeout``) when reached. Must be at least ``dt``."""
    max_steps: int = 10_000
    """Most steps a game may take: ``ceil(t_max / dt)`` above this is refused (a ``dt`` typo would otherwise
    run for hours without output). Raise it deliberately for long games."""
    x_p0: tuple[float, float] = (0.0, 0.0)
    """Pursuer initial position."""
    x_e0: tuple[float, float] = (3.0, 0.0)
    """Evader initial position."""
    x_w0: tuple[float, float] = (2.0, 1.15)
    """Obstacle initial centre (known to both players)."""
    rho_bar: VelocitySpec = field(default_factory=lambda: VelocitySpec(value=(0.0, -0.25)))
    """Nominal obstacle velocity: all the pursuer knows."""
    rho: VelocitySpec = field(default_factory=lambda: VelocitySpec(value=(0.0, -0.35)))
    """True obstacle velocity: known to the evader and the referee only."""
    uncertainty: tuple[str, ...] = ("rho_2",)
    """Parameters the pursuer treats as uncertain: a subset of (rho_1, rho_2) or of (speed, heading)."""
    Q: float | list[list[float]] = 1.0
    """Risk weight over the uncertain parameters: a scalar (times identity) or a square PSD matrix."""
    relevance: str = "logistic"
    """Relevance function gamma: logistic (paper), gaussian, hat or cauchy."""
    event_mode: str = "discrete"
    """Referee: ``discrete`` checks sample instants (paper); ``continuous`` detects in-step events."""

    def __post_init__(self) -> None:
        # Allow ScenarioConfig(rho=[0, -0.35]) in code, as YAML allows.
        for name in ("rho_bar", "rho"):
            val = getattr(self, name)
            if isinstance(val, (list, tuple)):
                setattr(self, name, VelocitySpec(value=tuple(val)))
        self.uncertainty = tuple(self.uncertainty)

    @property
    def polar(self) -> bool:
        return self.uncertainty[0] in POLAR if self.uncertainty else False

    def Q_matrix(self) -> list[list[float]]:
        """Q embedded in the full 2x2 parameter space (zeros for parameters treated as certain)."""
        names = POLAR if self.polar else CARTESIAN
        idx = [names.index(n) for n in self.uncertainty]
        q = self.Q
        if isinstance(q, (int, float)):
            small = [[float(q) if i == j else 0.0 for j in range(len(idx))] for i in range(len(idx))]
        else:
            small = [[float(x) for x in row] for row in q]
        full = [[0.0, 0.0], [0.0, 0.0]]
        for a, ia in enumerate(idx):
            for b, ib in enumerate(idx):
                full[ia][ib] = small[a][b]
        return full

    def validate(self, prefix: str = "scenario") -> None:
        for name in ("eps", "r_o", "dt", "t_max", "u_c", "v_c"):
            val = getattr(self, name)
            finite(val, f"{prefix}.{name}")
            if val <= 0:
                raise ConfigError(f"{prefix}.{name}: must be > 0, got {val}")
        if self.t_max < self.dt:
            raise ConfigError(
                f"{prefix}.t_max: must be >= dt (at least one step), got t_max={self.t_max} < dt={self.dt}"
            )
        if not isinstance(self.max_steps, int) or isinstance(self.max_steps, bool) or self.max_steps < 1:
            raise ConfigError(f"{prefix}.max_steps: must be an integer >= 1, got {quote(self.max_steps)}")
        n_steps = math.ceil(self.t_max / self.dt - 1e-6)
        if n_steps > self.max_steps:
            raise ConfigError(
                f"{prefix}.dt: t_max / dt = {self.t_max} / {self.dt} is {n_steps:.3g} steps, more than"
                f" {prefix}.max_steps = {self.max_steps}; raise {prefix}.max_steps if you mean it"
            )
        if self.u_c <= self.v_c:
            raise ConfigError(f"{prefix}.u_c: the paper assumes u_c > v_c, got u_c={self.u_c} <= v_c={self.v_c}")
        for name in ("x_p0", "x_e0", "x_w0"):
            val = getattr(self, name)
            if len(val) != 2:
                raise ConfigError(f"{prefix}.{name}: expected 2 numbers, got {quote(list(val))}")
            for v in val:
                finite(v, f"{prefix}.{name}")
        for name in ("rho_bar", "rho"):
            _validate_velocity(getattr(self, name), f"{prefix}.{name}")
        unc = tuple(self.uncertainty)
        if len(set(unc)) != len(unc) or not (set(unc) <= set(CARTESIAN) or set(unc) <= set(POLAR)):
            raise ConfigError(
                f"{prefix}.uncertainty: must be distinct names from {list(CARTESIAN)} or from {list(POLAR)}"
                f" (not mixed), got {quote(list(unc))}"
            )
        validate_Q(self.Q, len(unc), f"{prefix}.Q")
        from learngame.game.sensitivity import RELEVANCE_FUNCTIONS

        if self.relevance not in RELEVANCE_FUNCTIONS:
            raise ConfigError(f"{prefix}.relevance: unknown {quote(self.relevance)}; choose from {sorted(RELEVANCE_FUNCTIONS)}")
        if self.event_mode not in ("discrete", "continuous"):
            raise ConfigError(f"{prefix}.event_mode: must be 'discrete' or 'continuous', got {quote(self.event_mode)}")
        for who in ("x_p0", "x_e0"):
            p = getattr(self, who)
            d = math.dist(p, self.x_w0)
            if d < self.r_o:
                raise ConfigError(
                    f"{prefix}.{who}: player starts inside the obstacle (distance {d:.3g} < r_o={self.r_o})"
                )
        if math.dist(self.x_p0, self.x_e0) <= self.eps:
            raise ConfigError(f"{prefix}.x_e0: evader starts inside the capture radius eps={self.eps}")


@dataclass
class StrategySpec:
    """A strategy plus its settings: the one shape in which every config names a player's strategy.

    ``GameConfig.pursuer`` / ``evader`` and a distillation's ``expert`` / ``opponent`` are this; a fine-tuning side
    extends it (``SideConfig``: plus ``gradient``); an evaluation entry (``EntryConfig.spec`` / ``EntryConfig.of``)
    and the acceptance block (``opponent_spec`` / ``expert_spec``, over their flat YAML keys) hand it out. In YAML
    either a mapping ``{strategy: rhc, settings: {N: 5}}`` or just the spec string ``rhc``.
    """

    strategy: str = "pure_pursuit"
    """Registry spec (``learngame.strategies.registry``): ``rhc``, ``deceptive``, ``pure_pursuit``, ``flee``,
    ``checkpoint:PATH`` for a learned policy, ``shielded:SPEC`` ..."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Strategy-specific settings, validated by the strategy's own settings dataclass."""

    @classmethod
    def from_yaml(cls, value: Any, key: str) -> StrategySpec | None:
        """A bare spec string in YAML (``opponent: flee``)."""
        return cls(value) if isinstance(value, str) else None


@dataclass
class RangeBox:
    """Axis-aligned box ``[[lo_1, hi_1], [lo_2, hi_2]]`` to sample a 2-D point from."""

    low: tuple[float, float] = (0.0, 0.0)
    """Lower corner."""
    high: tuple[float, float] = (0.0, 0.0)
    """Upper corner."""

    @classmethod
    def from_yaml(cls, value: Any, key: str) -> RangeBox | None:
        """``[[lo_1, lo_2], [hi_1, hi_2]]`` in YAML."""
        if isinstance(value, (list, tuple)) and len(value) == 2:
            return cls(*(coerce(tuple[float, float], v, key) for v in value))
        return None


@dataclass
class DistributionConfig:
    """A distribution over scenarios, sampled batched by the environments and the data generator.

    Fields not sampled here (speeds, radii, dt, t_max, relevance, event mode) come from the base scenario.
    """

    x_p0: RangeBox = field(default_factory=lambda: RangeBox((-0.5, -0.5), (0.5, 0.5)))
    """Pursuer start box."""
    x_e0: RangeBox = field(default_factory=lambda: RangeBox((2.5, -1.0), (4.0, 1.0)))
    """Evader start box."""
    x_w0: RangeBox = field(default_factory=lambda: RangeBox((1.5, -1.5), (3.0, 1.5)))
    """Obstacle start box."""
    rho_bar_speed: tuple[float, float] = (0.1, 0.4)
    """Range of the nominal obstacle speed."""
    rho_bar_heading_deg: tuple[float, float] = (-180.0, 180.0)
    """Range of the nominal obstacle heading, degrees."""
    rho_dev: tuple[float, float] = (0.0, 0.15)
    """Range of ``|rho - rho_bar|``, deviation applied in a uniformly random direction."""
    uncertainty_models: list[list[str]] = field(
        default_factory=lambda: [["rho_1", "rho_2"], ["rho_1"], ["rho_2"], ["speed"], ["heading"]]
    )
    """Uncertainty models to draw from uniformly."""
    Q: tuple[float, float] = (0.0, 2.0)
    """Range of the scalar risk weight Q (uniform)."""
    Q_zero_prob: float = 0.2
    """Probability of Q = 0 (the original game P_o)."""
    min_separation: float = 0.1
    """Margin by which sampled players must clear the obstacle and the capture radius at t = 0."""

    def validate(self, prefix: str = "distribution") -> None:
        for name in ("x_p0", "x_e0", "x_w0"):
            box = getattr(self, name)
            for corner in ("low", "high"):
                val = getattr(box, corner)
                if len(val) != 2:
                    raise ConfigError(f"{prefix}.{name}.{corner}: expected 2 numbers, got {quote(list(val))}")
                for v in val:
                    finite(v, f"{prefix}.{name}.{corner}")
            if any(lo > hi for lo, hi in zip(box.low, box.high)):
                raise ConfigError(f"{prefix}.{name}: low must be <= high, got {quote(box.low)} > {quote(box.high)}")
        for name in ("rho_bar_speed", "rho_bar_heading_deg", "rho_dev", "Q"):
            lo, hi = getattr(self, name)
            finite(lo, f"{prefix}.{name}")
            finite(hi, f"{prefix}.{name}")
            if lo > hi:
                raise ConfigError(f"{prefix}.{name}: low must be <= high, got [{lo}, {hi}]")
        for name, what in (("rho_bar_speed", "speeds"), ("rho_dev", "deviations"), ("Q", "risk weights (Q is PSD)")):
            lo = getattr(self, name)[0]
            if lo < 0:
                raise ConfigError(f"{prefix}.{name}: {what} must be >= 0, got low = {lo}")
        finite(self.Q_zero_prob, f"{prefix}.Q_zero_prob")
        if not 0.0 <= self.Q_zero_prob <= 1.0:
            raise ConfigError(f"{prefix}.Q_zero_prob: must lie in [0, 1], got {self.Q_zero_prob}")
        finite(self.min_separation, f"{prefix}.min_separation")
        if self.min_separation < 0:
            raise ConfigError(
                f"{prefix}.min_separation: must be >= 0 (a negative margin lets players start inside the obstacle"
                f" or the capture radius), got {self.min_separation}"
            )
        if not self.uncertainty_models:
            raise ConfigError(f"{prefix}.uncertainty_models: needs at least one model")
        for i, m in enumerate(self.uncertainty_models):
            if not m or len(set(m)) != len(m) or not (set(m) <= set(CARTESIAN) or set(m) <= set(POLAR)):
                raise ConfigError(
                    f"{prefix}.uncertainty_models[{i}]: must be distinct names from {list(CARTESIAN)} or from"
                    f" {list(POLAR)} (not mixed), got {quote(m)}"
                )


@dataclass
class GameConfig:
    """Top-level config of a simulation: the scenario, both players, seeding and placement."""

    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """The game instance."""
    pursuer: StrategySpec = field(default_factory=lambda: StrategySpec("pure_pursuit"))
    """Pursuer strategy."""
    evader: StrategySpec = field(default_factory=lambda: StrategySpec("flee"))
    """Evader strategy."""
    distribution: DistributionConfig | None = None
    """If set, episodes sample scenarios from it instead of using ``scenario`` as is."""
    seed: int = 0
    """Seed of every random draw."""
    device: str = "cpu"
    """Torch device, e.g. ``cpu`` or ``cuda``."""
    dtype: str = "float64"
    """Torch dtype of the simulation (float32 or float64)."""

    def validate(self) -> None:
        self.scenario.validate("scenario")
        if self.distribution is not None:
            self.distribution.validate("distribution")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"dtype: must be float32 or float64, got {quote(self.dtype)}")
        int64(self.seed, "seed")

def _validate_velocity(spec: VelocitySpec, key: str) -> None:
    if spec.value is not None:
        if spec.speed is not None or spec.heading_deg is not None:
            raise ConfigError(f"{key}: give either [rho_1, rho_2] or speed+heading_deg, not both")
        if len(spec.value) != 2:
            raise ConfigError(f"{key}: expected 2 numbers, got {quote(list(spec.value))}")
        for v in spec.value:
            finite(v, key)
    else:
        if spec.speed is None or spec.heading_deg is None:
            raise ConfigError(f"{key}: needs both speed and heading_deg (or a [rho_1, rho_2] list)")
        finite(spec.speed, f"{key}.speed")
        finite(spec.heading_deg, f"{key}.heading_deg")
        if spec.speed < 0:
            raise ConfigError(f"{key}.speed: must be >= 0, got {spec.speed}")


def validate_Q(Q: Any, k: int, key: str) -> None:
    """``Q`` must be a finite scalar >= 0 or a symmetric PSD ``k x k`` matrix (ConfigError naming ``key``)."""
    if isinstance(Q, (int, float)):
        finite(Q, key)
        if Q < 0:
            raise ConfigError(f"{key}: must be >= 0 (Q is PSD), got {Q}")
        return
    rows = list(Q)
    if len(rows) != k or any(not isinstance(r, (list, tuple)) or len(r) != k for r in rows):
        raise ConfigError(f"{key}: must be a scalar or a {k}x{k} matrix (one row per uncertain parameter)")
    for r in rows:
        for v in r:
            finite(v, key)
    import numpy as np

    m = np.asarray(rows, dtype=float)
    if not np.allclose(m, m.T, atol=1e-12):
        raise ConfigError(f"{key}: must be symmetric")
    if np.linalg.eigvalsh(m).min() < -1e-10:
        raise ConfigError(f"{key}: must be positive semi-definite (eigenvalues {quote(np.linalg.eigvalsh(m).tolist())})")


def load_game_config(path: str | Path | None = None, overrides: list[str] | None = None) -> GameConfig:
    """A :class:`GameConfig` from YAML (a path or a shipped config's name) plus ``key=value`` overrides."""
    return load_config(GameConfig, path, overrides)
