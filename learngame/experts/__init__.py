"""RHC game experts of the paper (Algorithm 1, Sec. 5.1): batched torch solvers and their strategies.

- :mod:`~learngame.experts.spec`: every constant and shared option (the game's settings) once.
- :mod:`~learngame.experts.problems`: the inner problems (P/E argmin/argmax, E_d) with closed-form derivatives.
- :mod:`~learngame.experts.linalg`: batched modified Cholesky and Steihaug-Toint CG.
- :mod:`~learngame.experts.linear_model`: an opponent model linear in the plan (a target linearised along a nominal
  plan, the planned best responses of :mod:`learngame.exploit.planned`) with closed-form derivatives of E_d's payoff.
- :mod:`~learngame.experts.torch_backend.solver`: batched augmented-Lagrangian trust-region Newton solver with multi-start.
- :mod:`~learngame.experts.torch_backend.gauss_seidel`: Pursuer_Game / Evader_Game (Gauss-Seidel) and E_d.
- :mod:`~learngame.experts.numba_backend.kernels`, :mod:`~learngame.experts.numba_backend.games`: the same solver and loop compiled
  for the CPU with numba.
- :mod:`~learngame.experts.strategies`: Strategy classes and the registry factories.

(The SciPy SLSQP reference that the tests use lives in ``tests/fixtures/slsqp.py``.)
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
