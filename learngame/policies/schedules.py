"""DAgger mixing schedules: ``beta_i``, the probability that round ``i`` executes the expert's action.

DAgger (Ross et al., 2011) rolls out the mixture ``pi_i = beta_i pi* + (1 - beta_i) pi_hat_i``: at every
step of every episode the expert's command is executed with probability ``beta_i`` and the learner's
otherwise; every visited state is labelled with the expert's command either way. Rounds are counted
from 0 (the first DAgger round after the behaviour-cloning round). A schedule is a small callable
object ``schedule(i) -> float`` in ``[0, 1]``; build one from YAML with :class:`BetaScheduleConfig`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from learngame.infra.config import ConfigError


def _check_prob(value: float, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{key}: must be a finite number, got {value!r}")
    if not 0.0 <= value <= 1.0:
        raise ConfigError(f"{key}: must lie in [0, 1], got {value}")
    return float(value)


def _check_round(i: int) -> int:
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise ValueError(f"round index must be an integer >= 0, got {i!r}")
    return i


class BetaSchedule:
    """Base class: ``schedule(i)`` is ``beta`` for DAgger round ``i >= 0``."""

    def __call__(self, i: int) -> float:
        return self.beta(_check_round(i))

    def beta(self, i: int) -> float:  # pragma: no cover - overridden
        raise NotImplementedError


class ConstantBeta(BetaSchedule):
    """``beta_i = beta`` (``beta = 0``: pure learner rollouts, the common practical choice)."""

    def __init__(self, beta: float = 0.0) -> None:
        self.value = _check_prob(beta, "beta")

    def beta(self, i: int) -> float:
        return self.value

    def __repr__(self) -> str:
        return f"ConstantBeta({self.value})"


class LinearBeta(BetaSchedule):
    """``beta_i`` goes linearly from ``start`` (round 0) to ``end`` (round ``rounds - 1`` and after)."""

    def __init__(self, start: float = 1.0, end: float = 0.0, rounds: int = 5) -> None:
        self.start = _check_prob(start, "start")
        self.end = _check_prob(end, "end")
        if isinstance(rounds, bool) or not isinstance(rounds, int) or rounds < 1:
            raise ConfigError(f"rounds: must be an integer >= 1, got {rounds!r}")
        self.rounds = rounds

    def beta(self, i: int) -> float:
        if self.rounds == 1:
            return self.end
        frac = min(i, self.rounds - 1) / (self.rounds - 1)
        return self.start + (self.end - self.start) * frac

    def __repr__(self) -> str:
        return f"LinearBeta(start={self.start}, end={self.end}, rounds={self.rounds})"


class ExponentialBeta(BetaSchedule):
    """``beta_i = max(floor, start * decay**i)`` (Ross et al.'s ``beta_i = p^i`` with ``start = 1``)."""

    def __init__(self, start: float = 1.0, decay: float = 0.5, floor: float = 0.0) -> None:
        self.start = _check_prob(start, "start")
        self.decay = _check_prob(decay, "decay")
        self.floor = _check_prob(floor, "floor")
        if self.floor > self.start:
            raise ConfigError(f"floor: must be <= start, got floor={self.floor} > start={self.start}")

    def beta(self, i: int) -> float:
        return max(self.floor, self.start * self.decay**i)

    def __repr__(self) -> str:
        return f"ExponentialBeta(start={self.start}, decay={self.decay}, floor={self.floor})"


SCHEDULES = ("constant", "linear", "exponential")


@dataclass
class BetaScheduleConfig:
    """YAML form of a beta schedule; :meth:`build` returns the schedule object."""

    kind: str = "exponential"
    """One of ``constant``, ``linear``, ``exponential``."""
    start: float = 0.5
    """``beta`` of DAgger round 0 (the constant value for ``constant``)."""
    end: float = 0.0
    """``linear``: ``beta`` reached at round ``rounds - 1``."""
    rounds: int = 5
    """``linear``: number of rounds over which ``beta`` moves from ``start`` to ``end``."""
    decay: float = 0.5
    """``exponential``: factor per round."""
    floor: float = 0.0
    """``exponential``: lower bound on ``beta``."""

    def validate(self, prefix: str = "beta") -> None:
        try:
            self.build()
        except ConfigError as e:
            raise ConfigError(f"{prefix}.{e}") from None

    def build(self) -> BetaSchedule:
        if self.kind == "constant":
            _check_prob(self.start, "start")  # the constant value is the ``start`` field in YAML
            return ConstantBeta(self.start)
        if self.kind == "linear":
            return LinearBeta(self.start, self.end, self.rounds)
        if self.kind == "exponential":
            return ExponentialBeta(self.start, self.decay, self.floor)
        raise ConfigError(f"kind: unknown beta schedule {self.kind!r}; choose from {list(SCHEDULES)}")
