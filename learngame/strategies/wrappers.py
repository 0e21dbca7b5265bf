"""Strategy wrappers that change what a wrapped strategy is handed (experiments on the experts).

:class:`HorizonRelativeTime` counts the pursuer's sensitivity time from the current decision; the paper
variants (:mod:`learngame.paper.variants`, ``relative_time: true``) run their pursuer through it.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict

from learngame.game.dynamics import nominal_obstacle
from learngame.strategies.base import Strategy


class HorizonRelativeTime(Strategy):
    """Experiment: the pursuer's sensitivity ``S_g = 2 t (x_p - x_w)`` (eq. pe_Sg) with ``t`` counted from the
    current decision instead of from ``t = 0``.

    The wrapped pursuer is handed ``t' = 1e-9`` and ``x_w0' = x_w0 + rho_bar (t - t')``, so his nominal
    obstacle along the horizon is unchanged and only the time factor of the sensitivity differs. The RHC
    experts' own ``risk_time: horizon`` setting asks the same question inside the solver: on the four
    relative-time variants it gives the same outcomes and end times, clearances within 6e-8 and final
    distances within 6e-3 (not bit for bit); the published variant table was made with this wrapper.
    """

    player = "pursuer"

    def __init__(self, inner: Strategy) -> None:
        self.inner = inner

    def reset(self, info: TensorDict, mask: torch.Tensor | None = None) -> None:
        self.inner.reset(info, mask)

    def act(self, info: TensorDict) -> TensorDict:
        return self.act_rows(info, None)

    def act_rows(self, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
        t0 = 1e-9
        x = info.clone()
        x["x_w0"] = nominal_obstacle(info["x_w0"], info["rho_bar"], info["t"] - t0)
        x["t"] = torch.full_like(info["t"], t0)
        return self.inner.act_rows(x, rows)
