"""The pursuit-evasion game of the paper (Sec. 5): dynamics, constraints, events, sensitivities, risk.

Everything here is pure torch, batched over any leading shape and differentiable; it is the one place
where the paper's formulas live. Solvers, environments, trainers and plots call these functions.
"""

from learngame.game.dynamics import (
    capture_distance,
    constraint_g,
    constraint_h,
    nominal_obstacle,
    obstacle_position,
    rollout_positions,
    step_positions,
    true_obstacle,
)
from learngame.game.events import EVENTS, Outcome, detect_events, first_crossing_time
from learngame.game.sensitivity import (
    RELEVANCE_FUNCTIONS,
    S_g_cartesian,
    S_g_polar,
    constraint_sensitivity,
    integrate_sensitivity,
    rcs,
    relevance,
    rhc_risk,
    risk_integral,
    risk_rate,
)

__all__ = [
    "EVENTS",
    "Outcome",
    "RELEVANCE_FUNCTIONS",
    "S_g_cartesian",
    "S_g_polar",
    "capture_distance",
    "constraint_g",
    "constraint_h",
    "constraint_sensitivity",
    "detect_events",
    "first_crossing_time",
    "integrate_sensitivity",
    "nominal_obstacle",
    "obstacle_position",
    "rcs",
    "relevance",
    "rhc_risk",
    "risk_integral",
    "risk_rate",
    "rollout_positions",
    "step_positions",
    "true_obstacle",
]
