"""Every constant and shared option of the RHC experts, once.

:class:`GameFields` holds the settings of Algorithm 1 that shape the problems and the Gauss-Seidel loop; the
solver options (:class:`~learngame.experts.torch_backend.gauss_seidel.GSOptions`), the strategies' YAML settings
(:class:`~learngame.experts.strategies.RHCSettings`) and the benchmark peers (``benchmarks/peers``) all extend or
use this one class, so a field is defined, defaulted and documented here only. The constants below are read by
both solver backends (torch: :mod:`learngame.experts.torch_backend.solver`, :mod:`learngame.experts.torch_backend.gauss_seidel`; numba:
:mod:`learngame.experts.numba_backend.kernels`, :mod:`learngame.experts.numba_backend.games`) and by the peers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple


@dataclass
class GameFields:
    """The settings of the RHC games (Algorithm 1, Sec. 5.1) that the problems and the Gauss-Seidel loop read."""

    N: int = 10
    """Horizon length in steps (paper: 10, or 5 with dt = 0.2)."""
    tol: float = 5e-3
    """Gauss-Seidel convergence threshold: Frobenius norm of the change of both players' N-step velocity
    sequences (paper: 5e-3)."""
    max_sweeps: int = 20
    """Iteration cap of the Gauss-Seidel loop."""
    n_starts: int = 5
    """Constant-heading starts (fans) per single optimisation at the first sweep (besides the warm start)."""
    risk_starts: int = 8
    """Scattered starts (:func:`scatter_offsets` around the fan's base) added to the pursuer's first-sweep fans
    where his risk is on (``Q != 0``) and the model obstacle is within the horizon's reach: the risk near the
    rim makes the problem rugged (back-and-forth 'hover' plans in many sign patterns), which the
    constant-heading fans do not sample. Measured on held-out near-obstacle P_r problems against the best of
    SLSQP and IPOPT from the same starts: 95-98% within 1e-3 without them, 100% with 8 (N = 5 and 10,
    Cartesian and polar)."""
    margin: float = 0.0
    """Extra clearance added to ``r_o`` in the player's own sample constraints."""
    safe_segments: bool = False
    """Enlarge the sample constraint so that the straight segments between samples stay clear too (safe under
    the ``continuous`` referee against the modelled obstacle): ``r^2 = r_o^2 + (L/2)^2`` with
    ``L = (s + |rho_model|) dt`` the longest possible relative displacement in one step."""
    relevance: str | None = "logistic"
    """Relevance function of the pursuer's risk (``learngame.game.sensitivity.RELEVANCE_FUNCTIONS``)."""
    risk_time: str = "absolute"
    """Time in the sensitivity ``S_g = 2 t (x_p - x_w)``: ``absolute`` = ``t_k + i dt`` since ``t_0`` (the obstacle
    is never observed, so uncertainty grows from the start); ``horizon`` = ``i dt`` (sensitivity restarted at
    every RHC step) -- an alternative reading of Sec. 5.1, for experiments."""
    viol_tol: float = 1e-6
    """A plan counts as feasible when its largest sample violation is ``<= viol_tol`` (the constraint is
    tightened by it, so an accepted plan satisfies the referee's strict ``g <= 0``)."""
    tie_tol: float = 1e-6
    """Game values of visited Gauss-Seidel iterates within ``tie_tol (1 + |v|)`` of the best count as equal; the
    tie goes to the plan pair that is closer on average over the horizon (pursuer; farther for the evader),
    then to the later sweep. Exact ties are common: once the evader's reachable disc lies inside the
    pursuer's, Gauss-Seidel 2-cycles between landing on her flee endpoint and landing behind her, both worth
    ``J = |x_p - x_e| + 2 v_c N dt``; without a tie-break the choice fell to rounding noise (issue 22). 0: the
    later sweep wins (the rule before)."""
    objective: str = "paper"
    """The players' RHC payoff in Pursuer_Game / Evader_Game: ``paper`` (``J = |x_p^{k+N} - x_e^{k+N}|``, Sec. 5.1)
    or ``capture`` (:func:`learngame.experts.problems.capture_payoff` of the two planned paths: a soft count of
    the not-yet-captured samples plus the distance to go, so that capturing early beats arriving at step N).
    E_d keeps the paper's payoff."""

    def game_fields(self) -> dict:
        """The :class:`GameFields` part of any subclass as keyword arguments."""
        return {f.name: getattr(self, f.name) for f in fields(GameFields)}


GAME_FIELDS = tuple(f.name for f in fields(GameFields))

LEAN_CLEARANCE = 0.25
"""A plan "leans on" the obstacle when a sample passes within this distance of the circle (``cold_fans``)."""

SMOOTHING = (1e-2, 1e-3, 1e-5)
"""Continuation of the payoff-norm smoothing ``delta``: every row is solved with the first value; rows whose
norm argument ends below ``100 delta_next`` (near the kink at 0, e.g. a reachable target) are re-solved,
warm, with the next. Elsewhere the smoothing error ``~delta^2 / (2 |d|)`` is already negligible. Starting
at 1e-2 matters where the target is reachable: the optimum then lies on the kink's manifold, which Newton
follows well only when it is smooth on the scale of a step (at 1e-3 from the outset P_r took 60-150
iterations on such instances)."""

PP_SMOOTHING = (1e-3, 1e-4, 1e-5)
"""The same continuation for the pure-pursuit model's direction ``d / sqrt(|d|^2 + delta_pp^2)`` (E_d): the
model pursuer's path has a kink where he reaches the evader inside the horizon. Measured on 100 held-out E_d
instances (N = 10) against the best of the numpy-SLSQP and IPOPT peers: no smoothing 86% within 1e-3,
(1e-2, 1e-4) 96%, (1e-3, 1e-4, 1e-5) 100%."""


class TrustRegion(NamedTuple):
    """Constants of the trust-region step (:func:`learngame.experts.torch_backend.solver._tr_iteration`)."""

    eta: float = 0.05
    """Accept a step at ``rho >= eta``."""
    low: float = 0.25
    """Below ``rho = low`` shrink the radius to ``f |p|``, ``f`` the minimiser of the quadratic through ``L_A(0)``,
    the slope and ``L_A(p)``, clamped to ``[f_min, SolverOptions.tr_shrink]``."""
    high: float = 0.75
    """Double the radius above ``rho = high`` when the step is on the boundary."""
    r_min: float = 1e-9
    """A radius below this with no acceptable step is a stall."""
    f_min: float = 0.0625


TR = TrustRegion()


class LineSearch(NamedTuple):
    """The candidates of ``SolverOptions.method = line_search``: the Newton ladder ``alphas`` and the moves along
    the negative-curvature direction ``nc`` (times ``step_cap``)."""

    alphas: tuple = (1.0, 0.5, 0.25, 0.1, 0.03, 0.01, 1e-3)
    nc: tuple = (0.5, 0.15, 0.05)


LINE_SEARCH = LineSearch()


def _primes(n: int) -> list[int]:
    out, k = [], 2
    while len(out) < n:
        if all(k % p for p in out if p * p <= k):
            out.append(k)
        k += 1
    return out


def scatter_offsets(K: int, N: int) -> list[list[float]]:
    """``K`` heading-offset sequences ``[K][N]`` spread over ``[-pi, pi)^N`` (``GameFields.risk_starts``): the Weyl
    sequence ``2 pi frac(1/2 + k sqrt(p_j)) - pi`` (``p_j`` the j-th prime), deterministic and the same numbers in
    every backend and in the peers."""
    alpha = [math.sqrt(p) % 1.0 for p in _primes(N)]
    return [[2 * math.pi * ((0.5 + k * a) % 1.0) - math.pi for a in alpha] for k in range(1, K + 1)]
