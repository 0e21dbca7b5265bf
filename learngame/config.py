"""Typed configuration: dataclass schemas, YAML loading, ``key=value`` overrides, validation.

Every field carries a docstring-style comment under it. Errors raise :class:`ConfigError` whose message
starts with the offending key (``scenario.Q: ...``) so the CLI can print one clear line.
"""

from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration value is unknown, malformed or out of range; the message names the key.

    The message is one line of at most :data:`MESSAGE_LIMIT` characters (values in it are quoted with
    :func:`quote`, so a huge or alias-expanded value never floods a terminal).
    """

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message, MESSAGE_LIMIT))


QUOTE_LIMIT = 200
"""Most characters of a value quoted in an error message."""
MESSAGE_LIMIT = 1000
"""Most characters of a :class:`ConfigError` message."""
MAX_YAML_VALUES = 100_000
"""Most values (scalars, lists, mappings) a YAML document may hold, every alias counted at each use: a
larger document is refused, so a few-hundred-byte alias bomb cannot expand to gigabytes."""
MAX_YAML_DEPTH = 64
"""Deepest nesting of lists/mappings a YAML document may have (aliases followed)."""
MAX_INHERIT_DEPTH = 32
"""Longest ``inherit:`` chain."""
MAX_CONFIG_BYTES = 10_000_000
"""Largest config file read."""
INT_RANGE = (-(2**63), 2**63)
"""Integers in configs must fit in a signed 64-bit integer (seeds, counts): ``[lo, hi)``."""


def one_line(text: Any, limit: int = MESSAGE_LIMIT) -> str:
    """``text`` on one line (whitespace runs collapsed), shortened to ``limit`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= limit else line[: limit - 3] + "..."


_REPR = reprlib.Repr()
_REPR.maxstring = QUOTE_LIMIT
_REPR.maxother = QUOTE_LIMIT
_REPR.maxlong = 60
_REPR.maxlist = _REPR.maxtuple = _REPR.maxdict = _REPR.maxset = 12
_REPR.maxlevel = 4


def quote(value: Any, limit: int = QUOTE_LIMIT) -> str:
    """``repr(value)`` for an error message, at most ``limit`` characters.

    Built with :mod:`reprlib`, which stops early, so quoting a huge value costs no more than a short one.
    """
    return one_line(_REPR.repr(value), limit)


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
            _finite(val, f"{prefix}.{name}")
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
                _finite(v, f"{prefix}.{name}")
        for name in ("rho_bar", "rho"):
            _validate_velocity(getattr(self, name), f"{prefix}.{name}")
        unc = tuple(self.uncertainty)
        if len(set(unc)) != len(unc) or not (set(unc) <= set(CARTESIAN) or set(unc) <= set(POLAR)):
            raise ConfigError(
                f"{prefix}.uncertainty: must be distinct names from {list(CARTESIAN)} or from {list(POLAR)}"
                f" (not mixed), got {quote(list(unc))}"
            )
        _validate_Q(self.Q, len(unc), f"{prefix}.Q")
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
class PlayerSpec:
    """A player's strategy by registry name (see ``learngame.strategies.registry``) and its settings."""

    strategy: str = "pure_pursuit"
    """Registry name, or ``checkpoint:PATH`` for a learned policy."""
    settings: dict[str, Any] = field(default_factory=dict)
    """Strategy-specific settings, validated by the strategy's own settings dataclass."""


@dataclass
class RangeBox:
    """Axis-aligned box ``[[lo_1, hi_1], [lo_2, hi_2]]`` to sample a 2-D point from."""

    low: tuple[float, float] = (0.0, 0.0)
    """Lower corner."""
    high: tuple[float, float] = (0.0, 0.0)
    """Upper corner."""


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
                    _finite(v, f"{prefix}.{name}.{corner}")
            if any(lo > hi for lo, hi in zip(box.low, box.high)):
                raise ConfigError(f"{prefix}.{name}: low must be <= high, got {quote(box.low)} > {quote(box.high)}")
        for name in ("rho_bar_speed", "rho_bar_heading_deg", "rho_dev", "Q"):
            lo, hi = getattr(self, name)
            _finite(lo, f"{prefix}.{name}")
            _finite(hi, f"{prefix}.{name}")
            if lo > hi:
                raise ConfigError(f"{prefix}.{name}: low must be <= high, got [{lo}, {hi}]")
        for name, what in (("rho_bar_speed", "speeds"), ("rho_dev", "deviations"), ("Q", "risk weights (Q is PSD)")):
            lo = getattr(self, name)[0]
            if lo < 0:
                raise ConfigError(f"{prefix}.{name}: {what} must be >= 0, got low = {lo}")
        _finite(self.Q_zero_prob, f"{prefix}.Q_zero_prob")
        if not 0.0 <= self.Q_zero_prob <= 1.0:
            raise ConfigError(f"{prefix}.Q_zero_prob: must lie in [0, 1], got {self.Q_zero_prob}")
        _finite(self.min_separation, f"{prefix}.min_separation")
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
    pursuer: PlayerSpec = field(default_factory=lambda: PlayerSpec("pure_pursuit"))
    """Pursuer strategy."""
    evader: PlayerSpec = field(default_factory=lambda: PlayerSpec("flee"))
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
        _int64(self.seed, "seed")


# --------------------------------------------------------------------------------------------------
# Generic dataclass <-> dict machinery
# --------------------------------------------------------------------------------------------------


def _finite(val: Any, key: str) -> None:
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        raise ConfigError(f"{key}: must be a finite number, got {quote(val)}")


def _int64(val: Any, key: str) -> None:
    if isinstance(val, bool) or not isinstance(val, int):
        raise ConfigError(f"{key}: expected an integer, got {quote(val)}")
    if not INT_RANGE[0] <= val < INT_RANGE[1]:
        raise ConfigError(f"{key}: integer out of range (must fit in 64 bits: [-2**63, 2**63)), got {quote(val)}")


def _validate_velocity(spec: VelocitySpec, key: str) -> None:
    if spec.value is not None:
        if spec.speed is not None or spec.heading_deg is not None:
            raise ConfigError(f"{key}: give either [rho_1, rho_2] or speed+heading_deg, not both")
        if len(spec.value) != 2:
            raise ConfigError(f"{key}: expected 2 numbers, got {quote(list(spec.value))}")
        for v in spec.value:
            _finite(v, key)
    else:
        if spec.speed is None or spec.heading_deg is None:
            raise ConfigError(f"{key}: needs both speed and heading_deg (or a [rho_1, rho_2] list)")
        _finite(spec.speed, f"{key}.speed")
        _finite(spec.heading_deg, f"{key}.heading_deg")
        if spec.speed < 0:
            raise ConfigError(f"{key}.speed: must be >= 0, got {spec.speed}")


def _validate_Q(Q: Any, k: int, key: str) -> None:
    if isinstance(Q, (int, float)):
        _finite(Q, key)
        if Q < 0:
            raise ConfigError(f"{key}: must be >= 0 (Q is PSD), got {Q}")
        return
    rows = list(Q)
    if len(rows) != k or any(not isinstance(r, (list, tuple)) or len(r) != k for r in rows):
        raise ConfigError(f"{key}: must be a scalar or a {k}x{k} matrix (one row per uncertain parameter)")
    for r in rows:
        for v in r:
            _finite(v, key)
    import numpy as np

    m = np.asarray(rows, dtype=float)
    if not np.allclose(m, m.T, atol=1e-12):
        raise ConfigError(f"{key}: must be symmetric")
    if np.linalg.eigvalsh(m).min() < -1e-10:
        raise ConfigError(f"{key}: must be positive semi-definite (eigenvalues {quote(np.linalg.eigvalsh(m).tolist())})")


def _coerce(tp: Any, value: Any, key: str) -> Any:
    """Convert a YAML value to the annotated type ``tp``, raising ConfigError naming ``key``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(a, value, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if len(errors) == 1 else f"{key}: cannot interpret {quote(value)}")
    if dataclasses.is_dataclass(tp):
        if tp is VelocitySpec and isinstance(value, (list, tuple)):
            return VelocitySpec(value=_coerce(tuple[float, float], value, key))
        if tp is RangeBox and isinstance(value, (list, tuple)) and len(value) == 2:
            return RangeBox(*(_coerce(tuple[float, float], v, key) for v in value))
        if isinstance(value, tp):
            return value
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {quote(value)}")
        return from_dict(tp, value, key)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {quote(value)}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is list:
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: expected a list, got {quote(value)}")
        return [_coerce(args[0], v, f"{key}[{i}]") for i, v in enumerate(value)] if args else list(value)
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key}: expected a mapping, got {quote(value)}")
        return dict(value)
    if tp is float:
        if isinstance(value, str):  # YAML 1.1 reads "1e-6" (no dot) as a string
            try:
                value = float(value)
            except ValueError:
                raise ConfigError(f"{key}: expected a number, got {quote(value)}") from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: expected a number, got {quote(value)}")
        return float(value)
    if tp is int:
        _int64(value, key)
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected true/false, got {quote(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {quote(value)}")
        return value
    return value


def from_dict(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    """Build dataclass ``cls`` from a mapping; unknown keys raise ConfigError naming the full key."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if k not in names:
            raise ConfigError(f"{key}: unknown key (known: {', '.join(sorted(names))})")
        kwargs[k] = _coerce(hints[k], v, key)
    return cls(**kwargs)


def to_dict(obj: Any) -> Any:
    """JSON/YAML-able plain data from a (nested) dataclass."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def parse_override(text: str) -> tuple[list[str], Any]:
    """``a.b.c=value`` -> (["a", "b", "c"], yaml-parsed value)."""
    if "=" not in text:
        raise ConfigError(f"{quote(text)}: override must look like key=value")
    key, raw = text.split("=", 1)
    if not key.strip():
        raise ConfigError(f"{quote(text)}: empty key in override")
    key = key.strip()
    value = _parse_yaml(raw, key)
    return key.split("."), value


def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply dotted ``key=value`` overrides to a nested plain mapping (copy)."""
    import copy

    data = copy.deepcopy(data)
    for text in overrides:
        path, value = parse_override(text)
        node = data
        for i, part in enumerate(path[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"{'.'.join(path[: i + 1])}: is not a mapping, cannot set {'.'.join(path)}")
            node = nxt
        node[path[-1]] = value
    return data


def override_subtree(overrides: list[str], key: str) -> Any:
    """What the ``key=value`` overrides set at dotted ``key`` (``None`` if none of them touches it).

    ``override_subtree(["pursuer.settings.N=5"], "pursuer.settings") == {"N": 5}``.
    """
    parts = key.split(".")
    picked = [o for o in overrides if "=" in o and o.split("=", 1)[0].strip().split(".")[: len(parts)] == parts]
    if not picked:
        return None
    node: Any = apply_overrides({}, picked)
    for p in parts:
        node = node.get(p) if isinstance(node, dict) else None
    return node


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader that measures the document while composing it.

    Every node's size (values below it, aliases counted at each use) and depth are computed from its
    children's as it is composed, so an alias bomb or a 20000-deep list is refused with one line before
    anything is expanded, and nothing recurses deeper than :data:`MAX_YAML_DEPTH` levels.
    """

    def __init__(self, stream: str, where: str) -> None:
        super().__init__(stream)
        self._where = where
        self._level = 0
        self._measure: dict[int, tuple[int, int]] = {}

    def _fail(self, what: str, mark: Any) -> None:
        at = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{self._where}: {what}{at}")

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._level += 1
        try:
            if self._level > MAX_YAML_DEPTH:
                self._fail(f"YAML nested deeper than {MAX_YAML_DEPTH} levels", self.peek_event().start_mark)
            node = super().compose_node(parent, index)
        finally:
            self._level -= 1
        if id(node) not in self._measure:  # an alias returns its anchor's node, measured already
            if isinstance(node, yaml.SequenceNode):
                kids = node.value
            elif isinstance(node, yaml.MappingNode):
                kids = [x for kv in node.value for x in kv]
            else:
                kids = []
            size = 1 + sum(self._measure[id(k)][0] for k in kids)
            depth = 1 + max((self._measure[id(k)][1] for k in kids), default=0)
            self._measure[id(node)] = (min(size, MAX_YAML_VALUES + 1), depth)
            if size > MAX_YAML_VALUES:
                self._fail(f"YAML expands to more than {MAX_YAML_VALUES} values (aliases counted at each use); refused",
                           node.start_mark)
            if depth > MAX_YAML_DEPTH:
                self._fail(f"YAML nested deeper than {MAX_YAML_DEPTH} levels (aliases followed)", node.start_mark)
        return node


def _parse_yaml(text: str, where: str) -> Any:
    """Parse one YAML document with :class:`_BoundedLoader`; every failure is one ConfigError line."""
    loader = None
    try:
        loader = _BoundedLoader(text, where)  # the reader already checks the characters here
        return loader.get_single_data()
    except yaml.MarkedYAMLError as e:
        mark = e.problem_mark or e.context_mark
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = e.problem or e.context or e.__class__.__name__
        raise ConfigError(f"{where}: invalid YAML{at}: {what}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{where}: invalid YAML ({one_line(e, QUOTE_LIMIT)})") from None
    except RecursionError:  # defence in depth: the loader's own limits should make this unreachable
        raise ConfigError(f"{where}: YAML nested too deeply") from None
    finally:
        if loader is not None:
            loader.dispose()


def load_yaml(path: str | Path, _chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a YAML config file (``inherit: base.yaml`` merges a base file beneath it, recursively).

    Refuses, with one line naming the file: missing, unreadable, binary or oversized files, invalid or
    oversized YAML, a top level that is not a mapping, ``inherit:`` cycles and chains deeper than
    :data:`MAX_INHERIT_DEPTH`.
    """
    path = Path(path)
    if not path.exists():  # a shipped config by name (paper/DOC_colli) or by its configs/... path
        from learngame.resources import find

        path = find("configs", path) or path
    if path.is_dir():
        raise ConfigError(f"{path}: is a folder, not a config file")
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    resolved = path.resolve()
    if resolved in _chain:
        cycle = " -> ".join(p.name for p in (*_chain[_chain.index(resolved):], resolved))
        raise ConfigError(f"{path}: inherit cycle ({cycle})")
    if len(_chain) >= MAX_INHERIT_DEPTH:
        raise ConfigError(f"{path}: inherit chain longer than {MAX_INHERIT_DEPTH} files")
    try:
        if path.stat().st_size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{path}: config file larger than {MAX_CONFIG_BYTES} bytes; refused")
        raw = path.read_bytes()
    except OSError as e:
        raise ConfigError(f"{path}: cannot read config file ({e.strerror or e.__class__.__name__})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(
            f"{path}: not a UTF-8 text (YAML) file (byte 0x{raw[e.start]:02x} at offset {e.start})"
        ) from None
    data = _parse_yaml(text, str(path))
    data = {} if data is None else data
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping, got {type(data).__name__}")
    inherit = data.pop("inherit", None)
    if inherit is not None:
        if not isinstance(inherit, str) or not inherit:
            raise ConfigError(f"{path}: inherit: expected a file name, got {quote(inherit)}")
        base = load_yaml((path.parent / inherit).resolve(), (*_chain, resolved))
        data = _deep_merge(base, data)
    return data


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def load_config(cls: type, path: str | Path | None = None, overrides: list[str] | None = None) -> Any:
    """Load dataclass ``cls`` from YAML (``inherit: other.yaml`` merges a base file) plus overrides."""
    data = load_yaml(path) if path is not None else {}
    data = apply_overrides(data, overrides or [])
    cfg = from_dict(cls, data)
    if hasattr(cfg, "validate"):
        cfg.validate()
    return cfg


def check_device(value: Any, key: str = "device") -> str | None:
    """``value`` if torch can allocate on it here, else ConfigError naming ``key``: a typo (``banana``), a
    device this build or machine lacks (``cuda`` on a CPU box, ``cuda:7`` on a one-GPU machine).

    Imports torch (only commands that are about to use it call this). ``None`` passes (the default device).
    """
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(f"{key}: expected a torch device name such as cpu or cuda, got {quote(value)}")
    import torch

    try:
        dev = torch.device(value)
    except (RuntimeError, ValueError, TypeError):
        raise ConfigError(f"{key}: {quote(value)} is not a torch device (e.g. cpu, cuda, cuda:1)") from None
    try:
        torch.empty(0, device=dev)
    except (RuntimeError, AssertionError, ValueError) as e:
        first = one_line(str(e).splitlines()[0] if str(e) else type(e).__name__, QUOTE_LIMIT)
        raise ConfigError(f"{key}: cannot use device {quote(value)} on this machine ({first})") from None
    return value


def load_game_config(path: str | Path | None = None, overrides: list[str] | None = None) -> GameConfig:
    return load_config(GameConfig, path, overrides)
