"""The Strategy interface and the baseline strategies.

A strategy is called with a player's information set (a TensorDict of batch ``[B]``, see
:mod:`learngame.game.info`) and returns a TensorDict with at least ``"action"`` (velocity ``[B, 2]``).
Strategies that plan may add ``"lookahead"`` (their own predicted positions ``[B, N, 2]``) and
``"lookahead_opponent"`` (the opponent's, ``[B, N, 2]``) for the green curves of the paper's figures.
Stateful strategies (warm starts) clear their memory in :meth:`Strategy.reset`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, ClassVar

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import pure_pursuit_velocity
from learngame.infra.config import from_dict


class Strategy(ABC):
    """Batched feedback strategy of one player."""

    player: ClassVar[str]
    """``"pursuer"`` or ``"evader"``: decides which information set the strategy is handed."""
    spec: str | None = None
    """The registry spec it was built from (set by ``make_strategy``); names it in errors about its actions."""

    def reset(self, info: TensorDict, mask: Tensor | None = None) -> None:  # noqa: B027 - optional hook
        """Forget per-episode memory for the rows in ``mask`` (all rows when ``None``)."""

    @abstractmethod
    def act(self, info: TensorDict) -> TensorDict:
        """Return a TensorDict with ``"action" [B, 2]`` (a velocity of the player's speed)."""

    def act_rows(self, info: TensorDict, rows: Tensor | None) -> TensorDict:
        """Act for some rows of the episode batch: ``info`` holds rows ``rows`` (long ``[M]``) only.

        Lets a rollout hand only the still-running games to a costly strategy. Memoryless strategies
        need nothing more than :meth:`act`; strategies with per-row memory (warm starts) override this
        to read and write that memory at ``rows``. ``rows=None`` means every row, in order.
        """
        return self.act(info)

    def __call__(self, info: TensorDict) -> Tensor:
        return self.act(info)["action"]


class PurePursuit(Strategy):
    """Pursuer heads straight at the evader: ``u = u_c (x_e - x_p)/|x_e - x_p|``."""

    player = "pursuer"

    def act(self, info: TensorDict) -> TensorDict:
        return TensorDict({"action": pure_pursuit_velocity(info["x_p"], info["x_e"], info["u_c"])}, info.batch_size)


class Flee(Strategy):
    """Evader runs along the line of sight, away from the pursuer: ``v = v_c (x_e - x_p)/|x_e - x_p|``."""

    player = "evader"

    def act(self, info: TensorDict) -> TensorDict:
        v = pure_pursuit_velocity(info["x_e"], 2 * info["x_e"] - info["x_p"], info["v_c"])
        return TensorDict({"action": v}, info.batch_size)


def unit_heading(action: Tensor, speed: Tensor) -> Tensor:
    """Project any 2-D command onto the speed circle ``|a| = speed`` (headings are what players choose)."""
    n = torch.linalg.vector_norm(action, dim=-1, keepdim=True).clamp_min(1e-12)
    return action / n * speed.unsqueeze(-1)


def settings_from(cls: type, player: str, settings: dict[str, Any]) -> Any:
    """Typed settings dataclass from a mapping, with keys named ``<player>.settings.<key>`` in errors."""
    cfg = from_dict(cls, settings, f"{player}.settings")
    if hasattr(cfg, "validate"):
        cfg.validate(f"{player}.settings")
    return cfg
