"""What a shield can and cannot see, measured: the pursuer's clearance to HIS nominal obstacle along a game.

The referee judges collisions against the TRUE obstacle. A pursuer collision has one of two causes:

- ``nominal_constraint``: at the sample where he hit the true obstacle he was also inside his nominal one
  (``|x_p - x_w_nom| < r_o``, eq. p_constraint at ``rho_bar``): his own information set showed the danger, so
  a shield on his knowledge could have prevented it;
- ``rho_mismatch``: he was clear of his nominal obstacle there: only ``rho != rho_bar`` put the obstacle in
  his way, which nothing in his information set reveals (Sec. 5: he cannot observe it before hitting it).

:class:`ConstraintMonitor` is a :func:`learngame.rollout.rollout` observer that keeps his nominal clearance at
every referee sample; :func:`collision_causes` splits the collisions with it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import nominal_obstacle
from learngame.game.events import Outcome
from learngame.rollout import StepData


class ConstraintMonitor:
    """The pursuer's clearance ``|x_p - x_w_nom| - r_o`` to his nominal obstacle after every step he played.

    ``params``: the params his information set is built from (the rollout's ``pursuer_view``, or the scenario).
    ``nominal_min [B]``: the smallest over the samples of his game; ``nominal_last [B]``: at its last sample
    (where a collision ended it). Samples are those of the discrete referee (the states after each step).
    """

    def __init__(self, params: TensorDict) -> None:
        self.params = params
        B = params.batch_size[0]
        like = params["x_w0"]
        self.nominal_min = torch.full((B,), torch.inf, dtype=like.dtype, device=like.device)
        self.nominal_last = torch.full((B,), torch.nan, dtype=like.dtype, device=like.device)

    def __call__(self, step: StepData) -> None:
        rows = step.rows
        new = step.new_state if rows is None else step.new_state[rows]
        p = self.params if rows is None else self.params[rows]
        w = nominal_obstacle(p["x_w0"], p["rho_bar"], new["t"])
        c = torch.linalg.vector_norm(new["x_p"] - w, dim=-1) - p["r_o"]
        if rows is None:
            self.nominal_min = torch.minimum(self.nominal_min, c)
            self.nominal_last = c
        else:
            self.nominal_min = self.nominal_min.index_copy(0, rows, torch.minimum(self.nominal_min[rows], c))
            self.nominal_last = self.nominal_last.index_copy(0, rows, c)


def collision_causes(outcome: Tensor, monitor: ConstraintMonitor | None = None, *, nominal_last: Tensor | None = None,
                     nominal_min: Tensor | None = None) -> TensorDict:
    """Per episode ``[B]`` booleans: ``pursuer_collision`` split into ``nominal_constraint`` and ``rho_mismatch``
    (module docstring), and ``nominal_violation``: his nominal constraint broken at any sample of the game.

    From a ``monitor`` or from its two per-episode values (``nominal_last``, ``nominal_min``, as the evaluation
    harness keeps them: ``clear_p_nominal_end`` / ``clear_p_nominal``)."""
    if monitor is not None:
        nominal_last, nominal_min = monitor.nominal_last, monitor.nominal_min
    if nominal_last is None or nominal_min is None:
        raise ValueError("collision_causes: needs a monitor or both nominal_last and nominal_min")
    pc = outcome.to(nominal_last.device) == Outcome.pursuer_collision
    inside = nominal_last < 0
    return TensorDict({
        "pursuer_collision": pc,
        "nominal_constraint": pc & inside,
        "rho_mismatch": pc & ~inside,
        "nominal_violation": nominal_min < 0,
    }, batch_size=outcome.shape)
