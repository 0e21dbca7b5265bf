"""The referee: advances the true game state one step and records events (eq. ter_cond).

Shared by the torchrl environment, the gymnasium views and :func:`learngame.simulate.simulate`, so
every consumer sees the same dynamics and the same event rules.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import nominal_obstacle, step_positions, true_obstacle
from learngame.game.events import Outcome, detect_events

STATE_KEYS = ("x_p", "x_e", "x_w", "t", "step", "outcome", "t_event", "clear_p", "clear_e")


def initial_state(params: TensorDict) -> TensorDict:
    """State at ``t = 0`` from a params TensorDict (see :mod:`learngame.scenario`)."""
    B = params.batch_size
    dt = params["dt"]
    zeros = torch.zeros(B, dtype=dt.dtype, device=dt.device)
    dist_p = torch.linalg.vector_norm(params["x_p0"] - params["x_w0"], dim=-1)
    dist_e = torch.linalg.vector_norm(params["x_e0"] - params["x_w0"], dim=-1)
    return TensorDict(
        {
            "x_p": params["x_p0"].clone(),
            "x_e": params["x_e0"].clone(),
            "x_w": params["x_w0"].clone(),
            "t": zeros,
            "step": torch.zeros(B, dtype=torch.long, device=dt.device),
            "outcome": torch.zeros(B, dtype=torch.long, device=dt.device),
            "t_event": zeros.clone(),
            "clear_p": dist_p - params["r_o"],
            "clear_e": dist_e - params["r_o"],
        },
        batch_size=B,
    )


def _segment_min_distance(d0: Tensor, dd: Tensor, horizon: Tensor) -> Tensor:
    """``min_{tau in [0, horizon]} |d0 + tau dd|`` for linear relative motion."""
    a = (dd * dd).sum(-1)
    tau = torch.where(a > 0, -(d0 * dd).sum(-1) / torch.where(a > 0, a, torch.ones_like(a)), torch.zeros_like(a))
    tau = torch.minimum(torch.clamp(tau, min=0.0), horizon)
    return torch.linalg.vector_norm(d0 + tau.unsqueeze(-1) * dd, dim=-1)


def referee_step(state: TensorDict, params: TensorDict, u: Tensor, v: Tensor, mode: str = "discrete") -> TensorDict:
    """Advance running games by one step with velocities ``u, v [B, 2]``; finished games are frozen.

    Out of place (the result is a new TensorDict), so gradients flow from outcomes back to actions.
    In ``continuous`` mode positions stop at the exact event time; clearances are the minimum distance
    to the TRUE obstacle's centre minus ``r_o`` seen so far (at samples in ``discrete`` mode, over the
    whole segment in ``continuous`` mode).
    """
    running = state["outcome"] == Outcome.running
    dt = params["dt"]
    t = state["t"]
    rho = params["rho"]
    outcome, t_event = detect_events(
        x_p=state["x_p"], x_e=state["x_e"], x_w=state["x_w"], u=u, v=v, rho=rho, t=t, dt=dt,
        eps=params["eps"], r_o=params["r_o"], t_max=params["t_max"], mode=mode,
    )
    h = t_event - t if mode == "continuous" else dt
    x_p1 = step_positions(state["x_p"], u, h)
    x_e1 = step_positions(state["x_e"], v, h)
    x_w1 = step_positions(state["x_w"], rho, h)
    if mode == "continuous":
        seg_p = _segment_min_distance(state["x_p"] - state["x_w"], u - rho, h)
        seg_e = _segment_min_distance(state["x_e"] - state["x_w"], v - rho, h)
    else:
        seg_p = torch.linalg.vector_norm(x_p1 - x_w1, dim=-1)
        seg_e = torch.linalg.vector_norm(x_e1 - x_w1, dim=-1)
    r = running.unsqueeze(-1)
    step = state["step"] + running.long()
    # Time from the step count, so long games do not accumulate round-off in t.
    t_new = step.to(dt.dtype) * dt
    if mode == "continuous":
        in_step = (outcome > Outcome.running) & (outcome < Outcome.timeout)
        t_new = torch.where(in_step, t_event, t_new)
    new = TensorDict(
        {
            "x_p": torch.where(r, x_p1, state["x_p"]),
            "x_e": torch.where(r, x_e1, state["x_e"]),
            "x_w": torch.where(r, x_w1, state["x_w"]),
            "t": torch.where(running, t_new, t),
            "step": step,
            "outcome": torch.where(running, outcome, state["outcome"]),
            "t_event": torch.where(running, t_event, state["t_event"]),
            "clear_p": torch.where(running, torch.minimum(state["clear_p"], seg_p - params["r_o"]), state["clear_p"]),
            "clear_e": torch.where(running, torch.minimum(state["clear_e"], seg_e - params["r_o"]), state["clear_e"]),
        },
        batch_size=state.batch_size,
    )
    return new


def obstacles(state: TensorDict, params: TensorDict) -> tuple[Tensor, Tensor]:
    """(nominal, true) obstacle centres at the state's time, for plots and the evader's info."""
    t = state["t"]
    return nominal_obstacle(params["x_w0"], params["rho_bar"], t), true_obstacle(params["x_w0"], params["rho"], t)
