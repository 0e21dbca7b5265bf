"""RHC game experts of the paper (Algorithm 1, Sec. 5.1): batched torch solvers and their strategies.

- :mod:`~learngame.experts.problems`: the inner problems (P/E argmin/argmax, E_d) with closed-form derivatives.
- :mod:`~learngame.experts.solver`: batched augmented-Lagrangian Newton solver with multi-start.
- :mod:`~learngame.experts.gauss_seidel`: Pursuer_Game / Evader_Game (Gauss-Seidel) and E_d.
- :mod:`~learngame.experts.strategies`: Strategy classes and the registry factories.
- :mod:`~learngame.experts.slsqp`: SciPy SLSQP reference solving the same inner problems (lazy scipy import).
"""

from learngame.experts.strategies import (
    DeceptiveEvader,
    DeceptiveSettings,
    RHCEvader,
    RHCPursuer,
    RHCSettings,
    make_deceptive_evader,
    make_rhc_evader,
    make_rhc_pursuer,
)

__all__ = [
    "DeceptiveEvader",
    "DeceptiveSettings",
    "RHCEvader",
    "RHCPursuer",
    "RHCSettings",
    "make_deceptive_evader",
    "make_rhc_evader",
    "make_rhc_pursuer",
]
