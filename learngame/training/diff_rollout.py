"""Differentiable batched rollouts through the game's own dynamics and the policies (SHAC-style windows).

A :class:`GameBatch` is ``B`` games in flight: the referee state, the scenario params of the world they
are played in, and each learned player's previous command. :func:`rollout_window` plays ``W`` steps
with :func:`learngame.game.referee.referee_step` (the true game's rules, out of place, so the positions
keep their autograd graph back to the actions) and returns the window as a TensorDict for the losses of
:mod:`learngame.training.losses`, plus the batch to continue from, DETACHED: gradients are truncated at
window boundaries, as in SHAC (Xu et al., 2022), while the games go on. Between windows,
:meth:`GameBatch.reset_done` replaces finished games by fresh scenarios, so every window is full.

Players are :class:`Side` objects: a learned :class:`~learngame.policies.mlp.PolicyStrategy` whose command
keeps its graph (the trained player, and a frozen learned opponent when ``gradient`` is true: its weights
get no gradient, but the trained player's gradient sees how it reacts), or any other strategy (an RHC
expert ...) whose commands are constants, asked only for the running rows (``act_running``).

Worlds. The pursuer's loss must not depend on the true obstacle, so his windows are played in HIS world:
:func:`pursuer_world` replaces ``rho`` by ``rho_bar`` in the params, so the referee, the obstacle and the
evader's information set all follow his belief (in Algorithm 1 he also models the evader with ``h`` at
``rho_bar``). The evader's windows are played in the true world.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.events import Outcome
from learngame.game.info import evader_info, pursuer_info
from learngame.game.referee import initial_state, referee_step
from learngame.policies.mlp import PolicyStrategy
from learngame.simulate import act_running, max_steps
from learngame.strategies.base import Strategy

RECORDED = ("x_p", "x_e", "t", "outcome")
"""State keys a window records (plus ``running``)."""


def pursuer_world(params: TensorDict) -> TensorDict:
    """The params of the game as the pursuer believes it: the obstacle moves with ``rho_bar``.

    Every ``rho`` read downstream (the referee's obstacle, the evader's information set) becomes his
    nominal ``rho_bar``, so nothing computed in this world depends on the true ``rho``.
    """
    out = params.clone()
    out["rho"] = params["rho_bar"].clone()
    return out


@dataclass
class Side:
    """One player of a differentiable rollout."""

    strategy: Strategy
    """A learned ``PolicyStrategy`` or any other strategy (its commands are treated as constants)."""
    gradient: bool = True
    """Learned players only: keep the command's autograd graph (the trained player always does)."""

    @property
    def learned(self) -> bool:
        return isinstance(self.strategy, PolicyStrategy)

    @property
    def memory(self) -> bool:
        return self.learned and self.strategy.uses_memory  # type: ignore[union-attr]


@dataclass
class GameBatch:
    """``B`` games in flight: the referee state, the world's params and the players' previous commands."""

    state: TensorDict
    """Referee state ``[B]`` (:func:`learngame.game.referee.initial_state`)."""
    params: TensorDict
    """Scenario params ``[B]`` of the world the games are played in."""
    prev_p: Tensor
    """Pursuer's previous command ``[B, 2]`` (NaN: none yet; used by policies with memory)."""
    prev_e: Tensor
    """Evader's previous command ``[B, 2]``."""

    @classmethod
    def start(cls, params: TensorDict) -> GameBatch:
        state = initial_state(params)
        nan = torch.full_like(state["x_p"], torch.nan)
        return cls(state, params, nan, nan.clone())

    @property
    def running(self) -> Tensor:
        return self.state["outcome"] == Outcome.running

    def detach(self) -> GameBatch:
        return GameBatch(self.state.detach(), self.params, self.prev_p.detach(), self.prev_e.detach())

    def reset_done(self, fresh: TensorDict) -> GameBatch:
        """Replace every finished game by the same row of ``fresh`` (new scenarios ``[B]``, same world)."""
        done = ~self.running
        if not bool(done.any()):
            return self
        new = initial_state(fresh)
        state = self.state.clone()
        for k in state.keys():
            m = done.view(-1, *([1] * (state[k].dim() - 1)))
            state[k] = torch.where(m, new[k], state[k])
        params = self.params.clone()
        for k in params.keys():
            m = done.view(-1, *([1] * (params[k].dim() - 1)))
            params[k] = torch.where(m, fresh[k].to(params[k].device), params[k])
        nan = torch.full_like(self.prev_p, torch.nan)
        d = done.unsqueeze(-1)
        return GameBatch(state, params, torch.where(d, nan, self.prev_p), torch.where(d, nan, self.prev_e))


def _act(side: Side, info: TensorDict, running: Tensor, prev: Tensor, keep_graph: bool) -> tuple[Tensor, Tensor | None]:
    """``(command [B, 2], policy input [B, F] or None)`` of one player at one step."""
    if side.learned:
        pol: PolicyStrategy = side.strategy  # type: ignore[assignment]
        pol.differentiable = keep_graph
        given = prev if pol.uses_memory else None
        with torch.set_grad_enabled(keep_graph and torch.is_grad_enabled()):
            a = pol.act_given(info, given)["action"]
            obs = pol.features(info, given).to(pol.device)
        return a.to(info["x_p"].dtype), obs
    rows = None if bool(running.all()) else running.nonzero()[:, 0]
    with torch.no_grad():
        a = act_running(side.strategy, info, rows)["action"]
    return a.to(info["x_p"].dtype).detach(), None


def clip_rows(x: Tensor, limit: float) -> Tensor:
    """Identity forward; backward scales each row's gradient ``[B, ...]`` to a norm of at most ``limit``."""
    if not x.requires_grad:
        return x

    def hook(g: Tensor) -> Tensor:
        n = torch.linalg.vector_norm(g.flatten(1), dim=1).clamp_min(1e-30)
        scale = torch.clamp(limit / n, max=1.0)
        return g * scale.view(-1, *([1] * (g.dim() - 1)))

    x = x.view_as(x)  # a fresh node, so the hook acts on this use only
    x.register_hook(hook)
    return x


def rollout_window(
    batch: GameBatch, pursuer: Side, evader: Side, steps: int, trained: str | None = None, mode: str = "discrete",
    state_grad_clip: float | None = None,
) -> tuple[TensorDict, GameBatch]:
    """Play ``steps`` referee steps from ``batch``; returns ``(window, next batch (detached))``.

    ``window`` (batch ``[B]``): ``params``, ``states [B, steps + 1]`` (:data:`RECORDED` and ``running``, before
    the first and after every step) and ``decisions [B, steps]`` (``running``; ``obs``: the ``trained``
    player's policy inputs, with their graph). Finished games stay frozen by the referee (their positions carry
    no gradient), so the losses mask them with ``running``.

    ``state_grad_clip``: bound each game's gradient w.r.t. the positions after every step to this norm
    divided by ``B`` (per-game units of a batch-mean loss). A distilled policy has a few states where its
    heading turns sharply with the state (its raw output is near zero where the expert chattered); the
    gradient through those explodes along the window and would dominate a globally clipped update, so the
    back-propagation through time is clipped per game instead (the forward pass is unchanged).
    """
    if trained not in (None, "pursuer", "evader"):
        raise ValueError(f"trained must be 'pursuer', 'evader' or None, got {trained!r}")
    params = batch.params
    state, prev_p, prev_e = batch.state, batch.prev_p, batch.prev_e
    frames, runs, obs = [state.select(*RECORDED)], [batch.running], []
    for _ in range(steps):
        running = state["outcome"] == Outcome.running
        if not bool(running.any()):  # every game is over: the rest of the window is frozen
            break
        u, o_p = _act(pursuer, pursuer_info(state, params), running, prev_p, trained == "pursuer" or pursuer.gradient)
        v, o_e = _act(evader, evader_info(state, params), running, prev_e, trained == "evader" or evader.gradient)
        if trained is not None:
            obs.append(o_p if trained == "pursuer" else o_e)
        state = referee_step(state, params, u, v, mode)
        if state_grad_clip is not None:
            limit = state_grad_clip / params.batch_size[0]
            state["x_p"], state["x_e"] = clip_rows(state["x_p"], limit), clip_rows(state["x_e"], limit)
        prev_p = torch.where(running.unsqueeze(-1), u.detach(), prev_p)
        prev_e = torch.where(running.unsqueeze(-1), v.detach(), prev_e)
        frames.append(state.select(*RECORDED))
        runs.append(state["outcome"] == Outcome.running)
    B = params.batch_size
    for _ in range(steps + 1 - len(frames)):  # pad an early end with the frozen final state
        frames.append(frames[-1])
        runs.append(runs[-1])
        if obs:
            obs.append(torch.zeros_like(obs[-1]))
    states = torch.stack(frames, 1)
    run = torch.stack(runs, 1)
    states["running"] = run
    decisions = TensorDict({"running": run[:, :-1]}, batch_size=[B[0], steps])
    if trained is not None:
        if not obs:  # no game was running: record the inputs of the (frozen) start once per step
            side, info = (pursuer, pursuer_info) if trained == "pursuer" else (evader, evader_info)
            o = _act(side, info(batch.state, params), batch.running, batch.prev_p if trained == "pursuer" else batch.prev_e, False)[1]
            obs = [o] * steps if o is not None else [None]
        if obs[0] is None:
            raise ValueError(f"the trained {trained} must be a learned policy (PolicyStrategy)")
        decisions["obs"] = torch.stack(obs, 1)
    window = TensorDict({"params": params, "states": states, "decisions": decisions}, batch_size=B)
    return window, GameBatch(state, params, prev_p, prev_e).detach()


def rollout_episodes(
    params: TensorDict, pursuer: Side, evader: Side, trained: str | None = None, mode: str = "discrete"
) -> TensorDict:
    """Whole games as one window (no truncation): the held-out evaluation of a fine-tuning loss."""
    for side, info in ((pursuer, pursuer_info), (evader, evader_info)):
        side.strategy.reset(info(initial_state(params), params))
    window, _ = rollout_window(GameBatch.start(params), pursuer, evader, max_steps(params), trained, mode)
    return window
