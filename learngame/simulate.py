"""Batched closed-loop simulation of two strategies under the referee (one loop over time, not episodes)."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDict

from learngame.game.events import EVENTS, Outcome
from learngame.game.referee import initial_state, obstacles, referee_step
from learngame.info import evader_info, pursuer_info
from learngame.strategies.base import Strategy


def max_steps(params: TensorDict) -> int:
    """Steps needed for the longest game in the batch to time out."""
    return int(math.ceil(float((params["t_max"] / params["dt"]).max()) - 1e-6))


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
    pursuer's prediction of the evader, ``lookahead_pe``.
    """
    state = initial_state(params)
    p_info, e_info = pursuer_info(state, params), evader_info(state, params)
    pursuer.reset(p_info)
    evader.reset(e_info)
    frames = []
    steps = max_steps(params)
    it = range(steps)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="simulate", unit="step")
    for _ in it:
        p_out = pursuer.act(pursuer_info(state, params))
        e_out = evader.act(evader_info(state, params))
        running = (state["outcome"] == Outcome.running).unsqueeze(-1)
        u = torch.where(running, p_out["action"], torch.zeros_like(p_out["action"]))
        v = torch.where(running, e_out["action"], torch.zeros_like(e_out["action"]))
        frame = state.clone(False)
        frame["x_w_nom"], _ = obstacles(state, params)
        frame["u"], frame["v"] = u, v
        if record_lookahead:
            for src, key, name in ((p_out, "lookahead", "lookahead_p"), (e_out, "lookahead", "lookahead_e"),
                                   (p_out, "lookahead_opponent", "lookahead_pe")):
                if key in src.keys():
                    frame[name] = src[key]
        frames.append(frame)
        state = referee_step(state, params, u, v, mode)
        if not bool((state["outcome"] == Outcome.running).any()):
            break
    last = state.clone(False)
    last["x_w_nom"], _ = obstacles(state, params)
    last["u"] = torch.zeros_like(frames[-1]["u"])
    last["v"] = torch.zeros_like(frames[-1]["v"])
    for name in ("lookahead_p", "lookahead_e", "lookahead_pe"):
        if name in frames[-1].keys():
            last[name] = frames[-1][name]
    frames.append(last)
    return torch.stack(frames, dim=1)


def summarize(traj: TensorDict) -> list[dict]:
    """Per-episode outcome rows: outcome name, end time, min true clearances, steps."""
    final = traj[:, -1]
    rows = []
    for b in range(final.batch_size[0]):
        code = int(final["outcome"][b])
        rows.append(
            {
                "outcome": EVENTS[code - 1] if code > 0 else "running",
                "t_end": float(final["t"][b]),
                "min_clearance_pursuer": float(final["clear_p"][b]),
                "min_clearance_evader": float(final["clear_e"][b]),
                "steps": int(final["step"][b]),
            }
        )
    return rows
