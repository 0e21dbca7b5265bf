"""Batched closed-loop simulation of two strategies under the referee (one loop over time, not episodes)."""

from __future__ import annotations

import torch
from tensordict import TensorDict

from learngame.game.events import Outcome
from learngame.game.info import PLAYERS
from learngame.game.referee import STATE_KEYS, check_strategy_action
from learngame.infra.threads import small_tensor_threads
from learngame.rollout import Record, Rollout, max_steps, rollout
from learngame.strategies.base import Strategy

__all__ = ["RECORD", "act_running", "max_steps", "simulate", "summarize", "trajectory"]


def act_running(strategy: Strategy, info: TensorDict, rows: torch.Tensor | None) -> TensorDict:
    """Ask ``strategy`` for the running ``rows`` only (every row when ``None``).

    Finished rows get a zero command and NaN look-aheads, so a finished game costs a planning expert
    nothing while its warm starts for the other rows survive (:meth:`Strategy.act_rows`). The actions are
    checked (:func:`learngame.game.referee.check_strategy_action`): an error names the strategy. The rollout
    engine (:func:`learngame.rollout.rollout`) does the same itself; this helper serves single calls.
    """
    if rows is None:
        return check_strategy_action(strategy, info, strategy.act_rows(info, None))
    sub = info[rows]
    out = check_strategy_action(strategy, sub, strategy.act_rows(sub, rows))
    B = info.batch_size[0]

    def scatter(val: torch.Tensor, key) -> torch.Tensor:
        nan = val.is_floating_point() and key != "action"
        blank = torch.full((B, *val.shape[1:]), torch.nan, dtype=val.dtype, device=val.device) if nan else (
            torch.zeros((B, *val.shape[1:]), dtype=val.dtype, device=val.device))
        return blank.index_copy(0, rows.to(val.device), val)

    full = TensorDict({}, batch_size=info.batch_size, device=info.device)
    for key in out.keys(include_nested=True, leaves_only=True):
        full.set(key, scatter(out.get(key), key))
    return full


LOOKAHEADS = (("pursuer", "lookahead", "lookahead_p"), ("evader", "lookahead", "lookahead_e"),
              ("pursuer", "lookahead_opponent", "lookahead_pe"))
"""(player, strategy output, trajectory key) of the plans kept for the paper's figures."""


RECORD = Record(state=True, outputs=PLAYERS)
"""What :func:`simulate` keeps of every decision: the referee state and both strategies' outputs."""


@small_tensor_threads()
def simulate(
    params: TensorDict,
    pursuer: Strategy,
    evader: Strategy,
    mode: str = "discrete",
    record_lookahead: bool = True,
    progress: bool = False,
) -> TensorDict:
    """Play ``B`` games at once until every one has ended.

    Returns a TensorDict of batch ``[B, T + 1]`` (time along dim 1) with the referee state, the nominal
    obstacle ``x_w_nom``, the commands ``u, v`` applied from each sample (zeros after the end) and, when
    the strategies expose them, ``lookahead_p``/``lookahead_e`` (each player's own plan) and the
    pursuer's prediction of the evader, ``lookahead_pe``. One :func:`learngame.rollout.rollout`; a caller
    that also wants its latency and the strategies' other outputs plays ``rollout(..., record=RECORD)``
    itself and calls :func:`trajectory`.
    """
    res = rollout(params, pursuer, evader, mode=mode, progress=progress, record=RECORD)
    return trajectory(res, record_lookahead)


def trajectory(res: Rollout, record_lookahead: bool = True) -> TensorDict:
    """The dense trajectory of :func:`simulate` from a rollout that kept :data:`RECORD` (or more)."""
    dense = res.frames()
    traj = dense.select(*STATE_KEYS, "x_w_nom")
    traj["u"], traj["v"] = dense["pursuer", "action"], dense["evader", "action"]
    if record_lookahead:
        for player, key, name in LOOKAHEADS:
            if (player, key) in dense.keys(include_nested=True):
                look = dense[player, key]
                look[:, -1] = look[:, -2]  # the last frame repeats the last plans
                traj[name] = look
    return traj


def summarize(traj: TensorDict) -> list[dict]:
    """Per-episode outcome rows: outcome name, end time, min true clearances, steps."""
    final = traj[:, -1]
    cols = {k: final[k].tolist() for k in ("outcome", "t", "clear_p", "clear_e", "step")}  # one transfer per key
    return [
        {
            "outcome": Outcome.name_of(code),
            "t_end": float(t),
            "min_clearance_pursuer": float(cp),
            "min_clearance_evader": float(ce),
            "steps": int(n),
        }
        for code, t, cp, ce, n in zip(cols["outcome"], cols["t"], cols["clear_p"], cols["clear_e"], cols["step"])
    ]
