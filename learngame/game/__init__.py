"""The pursuit-evasion game of the paper (Sec. 5): dynamics, constraints, events, sensitivities, risk.

Everything here is pure torch, batched over any leading shape and differentiable; it is the one place
where the paper's formulas live. Solvers, environments, jobs and plots call these functions. The game's
schemas (:mod:`learngame.game.config`) are torch-free, so the names below load on first use (PEP 562
``__getattr__``): a config error is answered before torch is imported.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {
    **{name: "learngame.game.dynamics" for name in (
        "capture_distance", "constraint_g", "constraint_h", "nominal_obstacle", "obstacle_position",
        "rollout_positions", "step_positions", "true_obstacle")},
    **{name: "learngame.game.events" for name in ("EVENTS", "Outcome", "detect_events", "first_crossing_time")},
    **{name: "learngame.game.sensitivity" for name in (
        "RELEVANCE_FUNCTIONS", "S_g_cartesian", "S_g_polar", "constraint_sensitivity", "integrate_sensitivity",
        "rcs", "relevance", "rhc_risk", "risk_integral", "risk_rate")},
}
"""Attribute -> module it is imported from on first access."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'learngame.game' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = sorted(_LAZY)
