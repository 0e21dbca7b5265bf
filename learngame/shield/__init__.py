"""Safety shield for deployed strategies (issue 20): ``shielded:<spec>`` checks every command against the player's
own model of the obstacle over a look-ahead and replaces unsafe ones (docs/shield.md).

- :mod:`learngame.shield.geometry`: the closed-form safe-heading arcs, the projection, the max-min fallback and
  the pursuer's risk-budget search (torch, batched, differentiable where defined);
- :mod:`learngame.shield.kernels`: the projection compiled for the CPU (numba), for batch-1 latency;
- :mod:`learngame.shield.strategy`: the strategy wrapper, its settings and the intervention log;
- :mod:`learngame.shield.monitor`: a rollout observer of each player's clearance to his own obstacle model,
  and the split of collisions into their causes.
"""

from learngame.shield.geometry import Lookahead, lookahead_model, maxmin_heading, project_heading
from learngame.shield.monitor import ConstraintMonitor, collision_causes
from learngame.shield.strategy import (
    FALLBACK_NAMES,
    REASONS,
    InterventionLog,
    ShieldedStrategy,
    ShieldSettings,
    make_shielded,
    shield_action,
)

__all__ = [
    "FALLBACK_NAMES",
    "REASONS",
    "ConstraintMonitor",
    "InterventionLog",
    "Lookahead",
    "ShieldSettings",
    "ShieldedStrategy",
    "collision_causes",
    "lookahead_model",
    "make_shielded",
    "maxmin_heading",
    "project_heading",
    "shield_action",
]
