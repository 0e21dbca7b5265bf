"""The pieces of a fine-tuning round on differentiable rollouts (SHAC-style truncated windows) that are not the
recipe: which world each player trains in, the loss object of each player, and the held-out evaluation.

The round itself (windows, the Adam step, early stopping) is :func:`learngame.jobs.finetune.train_round`.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict

from learngame.evaluation.metrics import outcome_counts
from learngame.game.events import WIN_EVENTS, Outcome
from learngame.simulate import simulate
from learngame.training.diff_rollout import Side, pursuer_world, rollout_episodes
from learngame.training.losses import EvaderLoss, EvaderObjective, PursuerLoss, PursuerObjective, total_loss


def make_loss(who: str, net, reference, pursuer_loss: PursuerObjective, evader_loss: EvaderObjective,
              relevance: str) -> PursuerLoss | EvaderLoss:
    """The trained player's loss object; ``reference`` is the start policy the trust region pulls toward."""
    if who == "pursuer":
        return PursuerLoss(net, reference, pursuer_loss, relevance)
    return EvaderLoss(net, reference, evader_loss)


def world(who: str, params: TensorDict) -> TensorDict:
    """The params the trained player's games are played in (the pursuer's belief, or the true game)."""
    return pursuer_world(params) if who == "pursuer" else params


SELECT = ("loss", "win")
"""How a round picks its kept weights among the held-out evaluations (:func:`selection_score`)."""


def selection_score(ev: dict[str, Any], who: str, select: str = "loss") -> float | tuple[float, float]:
    """The score (lower is better) by which a round keeps its best held-out weights.

    ``loss``: the held-out loss (the trained player's own objective, in his world). ``win``: ``(-win rate, loss)``
    with the win rate of the trained player in the TRUE world (:data:`~learngame.game.events.WIN_EVENTS`: what
    exploitability scores), the loss breaking ties of a rate counted on a few dozen games; needs the held-out
    outcome rates (``eval.outcomes``)."""
    if select == "loss":
        return ev["val_loss"]
    if select != "win":
        raise ValueError(f"select: must be one of {SELECT}, got {select!r}")
    rate = sum(ev[f"true_{name}_rate"] for name in WIN_EVENTS[who])
    return (-rate, ev["val_loss"])


def best_evaluation(evals: list[dict[str, Any]], who: str, select: str = "loss") -> dict[str, Any]:
    """The held-out evaluation whose weights a round keeps (the first of equal scores, as the round's stopper)."""
    return min(evals, key=lambda e: selection_score(e, who, select))


@torch.no_grad()
def held_out(loss_module, sides: dict[str, Side], params: TensorDict, who: str, mode: str,
             outcomes: bool = True) -> dict[str, Any]:
    """Full-episode loss of the trained player in its world, and (``outcomes``) true-world outcome rates."""
    window = rollout_episodes(world(who, params), sides["pursuer"], sides["evader"], trained=who, mode=mode)
    terms = loss_module(window)
    row: dict[str, Any] = {"val_loss": float(total_loss(terms))}
    row.update({f"val_{k}": float(v) for k, v in terms.items()})
    if outcomes:
        traj = simulate(params, sides["pursuer"].strategy, sides["evader"].strategy, mode, record_lookahead=False)
        final = traj[:, -1]
        for name, k in outcome_counts(final["outcome"]).items():
            row[f"true_{name}_rate"] = k / final.batch_size[0]
        row["true_clearance_pursuer_median"] = float(final["clear_p"].median())  # min distance to the true rim
        row["true_clearance_evader_median"] = float(final["clear_e"].median())
        cap = final["outcome"] == Outcome.capture
        row["true_capture_time_median"] = float(final["t"][cap].median()) if bool(cap.any()) else float("nan")
    return row
