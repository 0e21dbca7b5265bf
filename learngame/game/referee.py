"""The referee: advances the true game state one step and records events (eq. ter_cond).

Shared by the torchrl environment, the gymnasium views and :func:`learngame.simulate.simulate`, so
every consumer sees the same dynamics and the same event rules.

Actions are checked here, in the one place every rollout passes through (eq. pegame_dyn: ``|u| = u_c``,
``|v| = v_c``). For every game still running:

- a non-finite velocity (NaN, inf) is refused: :class:`ActionError`;
- a velocity within :data:`SPEED_RTOL` (relative) of the speed circle is normalised onto it (rounding,
  float32 policies); one farther off (``|u| = 100 u_c``, or zero: a player cannot stand still) is refused;
- finished games are frozen and their commands are ignored.

:func:`check_strategy_action` applies the same rule to a strategy's output and names the strategy; the
simulation loop and the environments' strategy drivers call it, so the error says who misbehaved.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import nominal_obstacle, step_positions, true_obstacle
from learngame.game.events import Outcome, detect_events

STATE_KEYS = ("x_p", "x_e", "x_w", "t", "step", "outcome", "t_event", "clear_p", "clear_e")
SPEED_RTOL = 1e-5
"""Relative tolerance of ``|u| = u_c``: closer velocities are normalised onto the circle, others refused."""
_SYMBOL = {"pursuer": ("u", "u_c"), "evader": ("v", "v_c")}


class ActionError(ValueError):
    """A strategy (or an env command) gave a velocity the game cannot play; the message names who and why."""


def _speed_flags(action: Tensor, speed: Tensor, running: Tensor | None) -> tuple[Tensor, Tensor]:
    """``(bad, rescale)`` per row, without autograd: NaN/inf give ``bad`` (their squared norm is not finite)."""
    with torch.no_grad():
        rel = _rel_error(action, speed)
        ok = rel <= 2 * SPEED_RTOL  # False for NaN
        if running is not None:
            ok = ok | ~running
        return ~ok, ok & (rel > 16 * torch.finfo(rel.dtype).eps) & (running if running is not None else True)


def _rescaled(action: Tensor, speed: Tensor, rescale: Tensor) -> Tensor:
    """Rows in ``rescale`` projected onto ``|a| = speed``; gradients stay finite in the other rows."""
    r = rescale.unsqueeze(-1)
    safe = torch.where(r, action, torch.ones_like(action))
    scale = speed.to(action.dtype) / torch.linalg.vector_norm(safe, dim=-1)
    return torch.where(r, action * scale.unsqueeze(-1), action)


def _refusal(who: str, player: str, action: Tensor, speed: Tensor, bad: Tensor) -> ActionError:
    sym, cap = _SYMBOL[player]
    norm = torch.linalg.vector_norm(action.detach(), dim=-1)
    rows = bad.nonzero()[:, 0]
    i = int(rows[0])
    n, B = int(rows.numel()), int(bad.numel())
    a = [float(x) for x in action[i].detach().tolist()]
    where = f"in {n} of {B} game(s) (first: row {i})"
    if not bool(torch.isfinite(action[i]).all()):
        return ActionError(f"{who} returned a non-finite velocity {sym} = ({a[0]:.4g}, {a[1]:.4g}) {where}; refused")
    return ActionError(
        f"{who} returned |{sym}| = {float(norm[i]):.6g} {where}, but {cap} = {float(speed[i]):.6g}: more than"
        f" {SPEED_RTOL:g} (relative) off the speed circle; refused (players choose headings, not speeds)"
    )


def _rel_error(a: Tensor, speed: Tensor) -> Tensor:
    """``| |a|^2 / speed^2 - 1 |`` per row (~ 2 x the relative speed error; NaN/inf for non-finite ``a``)."""
    a = a.detach()
    x, y = a[..., 0], a[..., 1]
    n2 = torch.addcmul(x * x, y, y)  # 10x faster than (a * a).sum(-1) over a size-2 dim on the CPU
    return (n2 / (speed.detach().to(a.dtype) ** 2) - 1.0).abs()


def checked_velocities(u: Tensor, v: Tensor, params: TensorDict, running: Tensor | None = None,
                       who: tuple[str, str] = ("pursuer", "evader")) -> tuple[Tensor, Tensor]:
    """Both players' velocities checked and normalised (module docstring).

    Fast path (every running velocity on the circle to rounding): a handful of elementwise ops and one
    host sync for both players; the row-wise work runs only when something must be fixed or refused.
    """
    with torch.no_grad():
        worst = torch.maximum(_rel_error(u, params["u_c"]), _rel_error(v, params["v_c"]))
        if running is not None:
            worst = torch.where(running, worst, 0.0)
        fine = bool(worst.amax() <= 16 * torch.finfo(worst.dtype).eps) if worst.numel() else True  # NaN -> False
    if fine:
        return u, v
    bu, ru = _speed_flags(u, params["u_c"], running)
    bv, rv = _speed_flags(v, params["v_c"], running)
    any_bu, any_bv, any_ru, any_rv = torch.stack([bu.any(), bv.any(), ru.any(), rv.any()]).tolist()
    if any_bu:
        raise _refusal(who[0], "pursuer", u, params["u_c"], bu)
    if any_bv:
        raise _refusal(who[1], "evader", v, params["v_c"], bv)
    return (_rescaled(u, params["u_c"], ru) if any_ru else u), (_rescaled(v, params["v_c"], rv) if any_rv else v)


def strategy_label(strategy: object) -> str:
    """``"pursuer strategy 'rhc'"``: how errors name a strategy (its registry spec, else its class)."""
    name = getattr(strategy, "spec", None) or type(strategy).__name__
    return f"{getattr(strategy, 'player', 'player')} strategy {name!r}"


def check_strategy_action(
    strategy: object, info: TensorDict, out: TensorDict, running: Tensor | None = None
) -> TensorDict:
    """``out`` (a strategy's output for the games in ``info``) with its action checked and normalised.

    Raises :class:`ActionError` naming the strategy (:func:`strategy_label`). Only rows in ``running``
    (default: every row, as when a caller hands the strategy only running games) are checked.
    """
    player = getattr(strategy, "player", "pursuer")
    action = out["action"]
    speed = info["u_c" if player == "pursuer" else "v_c"].to(action.device)
    if running is not None:
        running = running.to(action.device)
    bad, rescale = _speed_flags(action, speed, running)
    any_bad, any_rescale = torch.stack([bad.any(), rescale.any()]).tolist()
    if any_bad:
        raise _refusal(strategy_label(strategy), player, action, speed, bad)
    if any_rescale:
        out = out.clone(False)
        out["action"] = _rescaled(action, speed, rescale)
    return out


def initial_state(params: TensorDict) -> TensorDict:
    """State at ``t = 0`` from a params TensorDict (see :mod:`learngame.game.scenario`)."""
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

    Velocities of running games are checked first (module docstring): non-finite ones and ones off the
    speed circle by more than :data:`SPEED_RTOL` raise :class:`ActionError`; nearer ones are normalised.

    Out of place (the result is a new TensorDict), so gradients flow from outcomes back to actions.
    In ``continuous`` mode positions stop at the exact event time; clearances are the minimum distance
    to the TRUE obstacle's centre minus ``r_o`` seen so far (at samples in ``discrete`` mode, over the
    whole segment in ``continuous`` mode).
    """
    running = state["outcome"] == Outcome.running
    u, v = checked_velocities(u, v, params, running)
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
