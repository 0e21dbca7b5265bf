"""Termination events of the game (eq. ter_cond) under a discrete or a continuous referee.

Events, in order of precedence when two fall at the same instant:
``capture`` > ``pursuer_collision`` > ``evader_collision`` > ``timeout``. Capture wins a tie because the
pursuer's goal is reached at that instant; a pursuer collision outranks the evader's because the game
is about the pursuer's constraint risk.

``discrete`` checks the conditions at the sample instants only (what the paper does). ``continuous``
uses that relative motion is linear inside a step (both players and the obstacle move with constant
velocity), so the first time ``|d0 + tau * dd| <= R`` is the smaller root of a quadratic; the event
time is exact, not a sample instant. Players riding a constraint that RHC enforced only at samples can
cut the circle between samples, so ``continuous`` is the strict referee.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import IntEnum

import numpy as np
import torch
from torch import Tensor


class Outcome(IntEnum):
    """Integer outcome codes stored in tensors (``running`` = 0 means the game goes on).

    The member names are the one outcome vocabulary of tables, JSON and figures; convert with
    :meth:`name_of` / :meth:`code_of`, count with :func:`outcome_counts` (never by index arithmetic).
    """

    running = 0
    capture = 1
    pursuer_collision = 2
    evader_collision = 3
    timeout = 4

    @classmethod
    def events(cls) -> tuple[Outcome, ...]:
        """The four ways a game ends, in order of precedence (every member but ``running``)."""
        return tuple(o for o in cls if o is not cls.running)

    @classmethod
    def name_of(cls, code: int | Tensor) -> str:
        """Outcome code -> its name (``running`` for a game still going)."""
        return cls(int(code)).name

    @classmethod
    def code_of(cls, name: str) -> int:
        """Outcome name -> its code (``running``, 0, for a name that is not an outcome)."""
        return int(cls.__members__.get(name, cls.running))


EVENTS = tuple(o.name for o in Outcome.events())
"""``capture``, ``pursuer_collision``, ``evader_collision``, ``timeout``."""

WIN_EVENTS = {"evader": ("pursuer_collision", "timeout"), "pursuer": ("capture", "evader_collision")}
"""The terminal events each player gains from: a pursuer wins on capture or the evader's collision, an evader on a
timeout or the pursuer's collision (the score of an episode for that player; exploitability, model selection)."""


def wins(outcome: Tensor, player: str) -> Tensor:
    """``True`` where ``player`` won the episode (:data:`WIN_EVENTS`), elementwise over outcome codes."""
    a, b = (getattr(Outcome, n) for n in WIN_EVENTS[player])
    return (outcome == a) | (outcome == b)


def outcome_counts(outcome: Tensor | np.ndarray | Sequence[int]) -> dict[str, int]:
    """Episodes per outcome name, every one of :data:`EVENTS` (zeros included): the one outcome counter."""
    oc = np.asarray(outcome.cpu() if isinstance(outcome, Tensor) else outcome)
    return {o.name: int((oc == int(o)).sum()) for o in Outcome.events()}


def observed_counts(outcome: Tensor | np.ndarray | Sequence[int]) -> dict[str, int]:
    """Episodes per outcome that occurs (``running`` included), in code order: a chunk's ``meta.json``."""
    codes, counts = np.unique(np.asarray(outcome.cpu() if isinstance(outcome, Tensor) else outcome), return_counts=True)
    return {Outcome.name_of(c): int(n) for c, n in zip(codes.tolist(), counts.tolist())}


def first_crossing_time(
    d0: Tensor, dd: Tensor, radius: Tensor | float, horizon: Tensor | float, strict: bool = False
) -> Tensor:
    """First ``tau`` in ``[0, horizon]`` with ``|d0 + tau * dd| <= radius``, else ``+inf``.

    ``d0, dd [..., 2]``: relative position at the step start and relative velocity times one
    (``tau`` in seconds when ``dd`` is a velocity). Returns ``[...]``. With ``strict`` the set is the
    open disc ``|.| < radius``: touching the circle (a tangent graze, or starting on it) is no hit,
    which is how collisions are judged (``g <= 0`` is feasible).
    """
    radius = torch.as_tensor(radius, dtype=d0.dtype, device=d0.device)
    horizon = torch.as_tensor(horizon, dtype=d0.dtype, device=d0.device)
    a = (dd * dd).sum(-1)
    b = (d0 * dd).sum(-1)
    c = (d0 * d0).sum(-1) - radius**2
    disc = b * b - a * c
    safe_a = torch.where(a > 0, a, torch.ones_like(a))
    root = (-b - torch.sqrt(torch.clamp(disc, min=0.0))) / safe_a
    enters = disc > 0 if strict else disc >= 0
    hit_inside = (a > 0) & enters & (root >= 0) & (root <= horizon)
    inf = torch.full_like(c, float("inf"))
    tau = torch.where(hit_inside, root, inf)
    inside = c < 0 if strict else c <= 0
    return torch.where(inside, torch.zeros_like(c), tau)


def detect_events(
    *,
    x_p: Tensor,
    x_e: Tensor,
    x_w: Tensor,
    u: Tensor,
    v: Tensor,
    rho: Tensor,
    t: Tensor,
    dt: Tensor,
    eps: Tensor,
    r_o: Tensor,
    t_max: Tensor,
    mode: str = "discrete",
) -> tuple[Tensor, Tensor]:
    """Outcome code and event time for the step from ``t`` to ``t + dt``.

    Inputs are the states at the start of the step (``x_w`` is the TRUE obstacle) and the velocities
    applied during it; everything is ``[B, 2]`` or ``[B]``. Returns ``(outcome [B] long, t_event [B])``;
    ``t_event`` is ``t + dt`` where nothing happens. Capture needs ``|x_p - x_e| <= eps``; a collision
    needs a player strictly inside the true obstacle (``g > 0``), matching ``g <= 0`` as the feasible set.
    """
    t_next = t + dt
    if mode == "discrete":
        dtc = dt.unsqueeze(-1)
        p1, e1, w1 = x_p + u * dtc, x_e + v * dtc, x_w + rho * dtc
        hits = torch.stack(
            [
                torch.linalg.vector_norm(p1 - e1, dim=-1) <= eps,
                torch.linalg.vector_norm(p1 - w1, dim=-1) < r_o,
                torch.linalg.vector_norm(e1 - w1, dim=-1) < r_o,
            ],
            dim=-1,
        )
        times = torch.where(hits, t_next.unsqueeze(-1), torch.full_like(hits, float("inf"), dtype=t.dtype))
    elif mode == "continuous":
        times = t.unsqueeze(-1) + torch.stack(
            [
                first_crossing_time(x_p - x_e, u - v, eps, dt),
                first_crossing_time(x_p - x_w, u - rho, r_o, dt, strict=True),
                first_crossing_time(x_e - x_w, v - rho, r_o, dt, strict=True),
            ],
            dim=-1,
        )
    else:
        raise ValueError(f"event mode must be 'discrete' or 'continuous', got {mode!r}")
    # Earliest event wins; argmin returns the first index on ties, which is the precedence order.
    t_first, idx = times.min(dim=-1)
    happened = torch.isfinite(t_first)
    outcome = torch.where(happened, idx + 1, torch.zeros_like(idx))
    timeout = (~happened) & (t_next >= t_max * (1 - 1e-6))
    outcome = torch.where(timeout, torch.full_like(outcome, int(Outcome.timeout)), outcome)
    t_event = torch.where(happened, t_first, t_next)
    return outcome, t_event
