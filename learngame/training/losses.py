"""Loss objects of the trainers, kept apart from the scripts that drive them (torchrl ``LossModule`` style).

Each loss is a :class:`torchrl.objectives.LossModule`: it holds the network(s) it needs and maps a
TensorDict of data to a TensorDict of terms whose keys start with ``loss_``; the trainer sums them
(:func:`total_loss`), calls ``backward`` and steps its optimiser.

- :class:`BCLoss`: behaviour cloning of unit headings (``cosine`` or ``angular``), used by distillation.
- :class:`PursuerLoss` and :class:`EvaderLoss`: fine-tuning losses on a differentiable rollout window
  (:mod:`learngame.training.diff_rollout`). Every game quantity comes from :mod:`learngame.game`: distances,
  the nominal / true obstacle, the constraints ``g`` and ``h`` (eqs. p_constraint, e_constraint), the RCS
  risk ``vec(S_gamma)^T Q vec(S_gamma)`` (eq. risk_measure, ``pursuer_rcs`` + ``risk_rate``, the functions
  behind the RHC pursuer's ``rhc_risk``) and the pure-pursuit model of E_d (``pure_pursuit_rollout``).

Rollout layout read by the fine-tuning losses (``W`` steps, see :func:`learngame.training.diff_rollout.rollout_window`):
``params [B]`` (the world the window was played in), ``states [B, W + 1]`` (``x_p, x_e, t, outcome,
running`` before the first and after every step) and ``decisions [B, W]`` (``obs``: the trained player's
policy inputs, ``running``: the game was running when the decision was taken).
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torch import Tensor, nn
from torchrl.objectives import LossModule

from learngame.evaluation.imitation import heading_error_deg
from learngame.game.dynamics import (
    capture_distance,
    constraint_g,
    constraint_h,
    nominal_obstacle,
    pure_pursuit_rollout,
    true_obstacle,
)
from learngame.game.events import Outcome
from learngame.game.sensitivity import pursuer_rcs, risk_rate
from learngame.infra.config import ConfigError

# ======================================================================================================
# Heading losses (behaviour cloning)
# ======================================================================================================


def cosine_loss(pred: Tensor, target: Tensor) -> Tensor:
    """``1 - cos(angle)`` between unit headings (batch mean)."""
    return (1.0 - (pred * target).sum(-1)).mean()


def angular_loss(pred: Tensor, target: Tensor) -> Tensor:
    """Squared signed angle between the headings, rad^2 (batch mean); no wrap-around by construction."""
    cross = pred[..., 0] * target[..., 1] - pred[..., 1] * target[..., 0]
    return torch.atan2(cross, (pred * target).sum(-1)).square().mean()


HEADING_LOSSES = {"cosine": cosine_loss, "angular": angular_loss}
"""Heading losses by name."""


def total_loss(terms: TensorDict) -> Tensor:
    """Sum of the ``loss_*`` entries of a loss module's output."""
    keys = [k for k in terms.keys() if isinstance(k, str) and k.startswith("loss_")]
    if not keys:
        raise ValueError("total_loss: no loss_* entries")
    return sum(terms[k] for k in keys)


class BCLoss(LossModule):
    """Behaviour cloning: ``net(obs)`` against the expert's unit heading ``target`` (policy frame).

    ``forward(td)`` reads ``obs [N, F]`` and ``target [N, 2]`` and returns ``loss_heading``.
    """

    def __init__(self, net: nn.Module, kind: str = "cosine") -> None:
        super().__init__()
        if kind not in HEADING_LOSSES:
            raise ConfigError(f"loss: unknown {kind!r}; choose from {sorted(HEADING_LOSSES)}")
        self.net = net
        self.kind = kind

    def forward(self, td: TensorDict) -> TensorDict:
        return TensorDict({"loss_heading": HEADING_LOSSES[self.kind](self.net(td["obs"]), td["target"])}, [])

    @torch.no_grad()
    def evaluate(self, td: TensorDict) -> tuple[float, Tensor]:
        """``(mean loss, heading errors in degrees [N])`` of the network on ``td`` (no gradients)."""
        pred = self.net(td["obs"])
        return float(HEADING_LOSSES[self.kind](pred, td["target"])), heading_error_deg(pred, td["target"])


# ======================================================================================================
# Fine-tuning losses on a differentiable rollout window
# ======================================================================================================


def smooth_hinge(x: Tensor, sharpness: float) -> Tensor:
    """``softplus(k x) / k``: a smooth ``max(x, 0)`` (the exact-penalty barrier of a constraint ``x <= 0``)."""
    return nn.functional.softplus(x * sharpness) / sharpness


def margin_level(r_o: Tensor, margin: float) -> Tensor:
    """The constraint value ``r_o^2 - (r_o + margin)^2`` of a point ``margin`` outside the obstacle's rim.

    A barrier on ``g - margin_level`` (or ``h - ...``) starts pushing ``margin`` before the boundary.
    """
    return r_o**2 - (r_o + margin) ** 2


def distance_to_go(gap: Tensor, t_left: Tensor, closing: Tensor) -> Tensor:
    """Terminal value of a window: the capture time still to go, in distance units, ``min(gap, c T_left)``.

    ``gap = |x_p - x_e| - eps`` at the window's end; past it the pursuer is assumed to close at ``c = u_c - v_c``
    (pure pursuit against an evader fleeing along the line of sight: the value of the obstacle-free game)
    until capture or the time limit, so the capture time to go is ``min(gap / c, T_left)``; times ``c`` it is
    the RHC payoff ``J = |x_p^{k+N} - x_e^{k+N}|`` (less ``eps``) where capture is still possible. Exact without
    the obstacle, differentiable in ``gap``, and computable from the pursuer's own information.
    """
    return torch.minimum(gap.clamp_min(0.0), closing * t_left.clamp_min(0.0))


def _masked_mean(x: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``x`` over the ``True`` entries of ``mask`` (0 when there are none)."""
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def _window_parts(traj: TensorDict) -> dict[str, Tensor]:
    """Per-sample tensors of a window: positions after each step ``[B, W]``, masks, per-row scalars ``[B, 1]``."""
    st, p = traj["states"], traj["params"]
    col = {k: p[k].unsqueeze(-1) for k in ("eps", "r_o", "u_c", "v_c", "dt", "t_max")}
    outcome = st["outcome"]
    moved = st["running"][:, :-1]  # the step j -> j + 1 happened
    ended = moved & (outcome[:, 1:] != Outcome.running)
    return {
        "x_p": st["x_p"][:, 1:], "x_e": st["x_e"][:, 1:], "t": st["t"][:, 1:], "moved": moved,
        "event": torch.where(ended, outcome[:, 1:], torch.zeros_like(outcome[:, 1:])),
        "open_end": st["running"][:, -1], "x_p_end": st["x_p"][:, -1], "x_e_end": st["x_e"][:, -1],
        "t_end": st["t"][:, -1], **col,
    }


class _RolloutLoss(LossModule):
    """Shared part: the trained network, the frozen reference it is kept close to, the trust-region term."""

    def __init__(self, net: nn.Module, reference: nn.Module | None, trust_weight: float) -> None:
        super().__init__()
        self.net = net
        self.reference = reference
        if reference is not None:
            for q in reference.parameters():
                q.requires_grad_(False)
        self.trust_weight = float(trust_weight)

    def trust_region(self, traj: TensorDict) -> Tensor:
        """``1 - cos`` between the trained and the reference heading on the visited states (their mean).

        A trust region in function space: the distilled policy anchors the fine-tuned one where it goes.
        The visited states keep their graph, so the term is an ordinary function of the weights and its
        gradient is exact (it also counts how the weights move the states).
        """
        dec = traj["decisions"]
        obs = dec["obs"]
        if self.reference is None or self.trust_weight == 0.0:
            return obs.new_zeros(()).detach()
        ref = self.reference(obs)  # its weights are frozen; the gradient flows through obs only
        cos = (self.net(obs) * ref).sum(-1)
        return self.trust_weight * _masked_mean(1.0 - cos, dec["running"])


@dataclass
class PursuerObjective:
    """Weights of the pursuer's fine-tuning loss (:class:`PursuerLoss`)."""

    pursuit_weight: float = 1.0
    """Weight of the pursuit surrogate: the capture time of the window (soft capture indicator) plus the
    distance-to-go at its end, in distance units (times ``c = u_c - v_c``)."""
    capture_softness: float = 0.05
    """Width (distance units) of the soft capture indicator ``sigmoid((|x_p - x_e| - eps) / s)``."""
    risk_weight: float = 1.0
    """Weight of the RCS risk ``sum_k vec(S_gamma)^T Q vec(S_gamma)`` summed over the window's samples (nominal
    obstacle). With 1 and a window of N steps the window loss is the RHC expert's objective ``J + R``."""
    risk_time: str = "absolute"
    """Time in his sensitivity ``S_g = 2 t (x_p - x_w)``: ``absolute`` (time since the game's start, as the RHC
    expert's default) or ``horizon`` (time since the window's start: the sensitivity restarted every window, as
    the expert's ``risk_time: horizon`` restarts it every decision; the obstacle still moves in absolute time)."""
    risk_budget: float | None = None
    """A risk budget per window: only the part of the window's risk above it is charged
    (``w_r max(0, sum_j risk_j - budget)``); ``None``: the whole risk (the paper's penalty)."""
    barrier_weight: float = 1.0
    """Weight of the smooth barrier on his NOMINAL constraint ``g = r_o^2 - |x_p - x_w_nom|^2 <= 0`` (summed
    over the window's samples, like the risk)."""
    barrier_margin: float = 0.15
    """Clearance (distance units) outside the nominal rim at which the barrier starts: a safety margin on his
    own constraint, like the RHC experts' ``margin`` (the distilled pursuer's true collisions come at a median
    of 2 s, skimming the nominal rim, when the true obstacle can be 0.3 away from the nominal one)."""
    barrier_sharpness: float = 20.0
    """Sharpness ``k`` of ``softplus(k x) / k`` (units 1 / g)."""
    collision_value: bool = True
    """A nominal collision ends his modelled game; charge the distance-to-go then (no reward for crashing)."""
    trust_weight: float = 1.0
    """Weight of the trust region toward the distilled policy (mean ``1 - cos`` of the headings)."""

    def validate(self, prefix: str = "pursuer_loss") -> None:
        _non_negative(self, prefix, ("pursuit_weight", "risk_weight", "barrier_weight", "barrier_margin", "trust_weight"))
        _positive(self, prefix, ("capture_softness", "barrier_sharpness"))
        if self.risk_time not in ("absolute", "horizon"):
            raise ConfigError(f"{prefix}.risk_time: must be 'absolute' or 'horizon', got {self.risk_time!r}")
        if self.risk_budget is not None:
            _non_negative(self, prefix, ("risk_budget",))


@dataclass
class EvaderObjective:
    """Weights of the evader's fine-tuning loss (:class:`EvaderLoss`)."""

    game: str = "E_d"
    """Her payoff: ``E_o`` (maximise the pursuer's surrogate capture time: the opposite of his pursuit term) or
    ``E_d`` (maximise ``alpha_o J + alpha_d D`` per decision, D the deception payoff of Sec. 5.1)."""
    alpha_o: float = 0.0
    """E_d: weight of ``J = |x_hat_p^{k+N} - x_e^{k+N}|`` (paper: 0, pure deception)."""
    alpha_d: float = 1.0
    """E_d: weight of ``D = -|x_hat_p^{k+N} - x_w^{k+N}|`` (true obstacle)."""
    horizon: int = 10
    """E_d: N, the look-ahead of the pursuer model (the RHC horizon)."""
    pursuer_model: str = "pure_pursuit"
    """E_d: ``pure_pursuit`` (the paper: ``x_hat_p`` chases her path by pure pursuit from his current position)
    or ``rollout`` (his actual positions in the rollout, N steps later)."""
    payoff_weight: float = 1.0
    """Weight of her payoff term."""
    capture_softness: float = 0.05
    """E_o: width of the soft capture indicator (as the pursuer's)."""
    barrier_weight: float = 1.0
    """Weight of the smooth barrier on her TRUE constraint ``h = r_o^2 - |x_e - x_w|^2 <= 0`` (summed over the
    window's samples)."""
    barrier_margin: float = 0.15
    """Clearance (distance units) outside the true rim at which the barrier starts (deception skims the
    obstacle; the referee checks the samples, and a step is 0.06 long)."""
    barrier_sharpness: float = 20.0
    """Sharpness ``k`` of ``softplus(k x) / k`` (units 1 / h)."""
    trust_weight: float = 1.0
    """Weight of the trust region toward the distilled policy."""

    def validate(self, prefix: str = "evader_loss") -> None:
        if self.game not in ("E_o", "E_d"):
            raise ConfigError(f"{prefix}.game: must be 'E_o' or 'E_d', got {self.game!r}")
        if self.pursuer_model not in ("pure_pursuit", "rollout"):
            raise ConfigError(f"{prefix}.pursuer_model: must be 'pure_pursuit' or 'rollout', got {self.pursuer_model!r}")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int) or self.horizon < 1:
            raise ConfigError(f"{prefix}.horizon: must be an integer >= 1, got {self.horizon!r}")
        _non_negative(self, prefix, ("alpha_o", "alpha_d", "payoff_weight", "barrier_weight", "barrier_margin", "trust_weight"))
        _positive(self, prefix, ("barrier_sharpness", "capture_softness"))
        if self.game == "E_d" and self.alpha_o + self.alpha_d == 0:
            raise ConfigError(f"{prefix}.alpha_o: alpha_o and alpha_d must not both be 0")


def _non_negative(cfg, prefix: str, names: tuple[str, ...]) -> None:
    import math

    for n in names:
        v = getattr(cfg, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ConfigError(f"{prefix}.{n}: must be a finite number >= 0, got {v!r}")


def _positive(cfg, prefix: str, names: tuple[str, ...]) -> None:
    import math

    for n in names:
        v = getattr(cfg, n)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"{prefix}.{n}: must be a finite number > 0, got {v!r}")


class PursuerLoss(_RolloutLoss):
    """The pursuer's fine-tuning loss on a window played in HIS world (obstacle at the nominal ``rho_bar``).

    A window of ``W`` steps plays the part of the RHC horizon, and the loss is the RHC expert's objective
    ``J + R`` evaluated along the closed loop instead of open loop (batch means; sums over the samples after
    each step of a running game):

    - ``loss_pursuit``: ``w_p [sum_j c dt sigmoid((d_j - eps)/s) + min(gap_W, c T_left)]``: the window's capture
      time (a soft "not yet captured" indicator) plus the distance-to-go at its end (:func:`distance_to_go`),
      both in distance units (times ``c = u_c - v_c``); the paper's payoff is the capture time, and the RHC
      payoff ``J`` is the distance at the horizon's end. With ``collision_value``, a game his own nominal
      collision ends is charged the distance-to-go at the collision (no reward for crashing);
    - ``loss_risk``: ``w_r sum_j vec(S_gamma_j)^T Q vec(S_gamma_j)``, ``S_gamma`` his RCS at ``x_p^j``, time
      ``t_j`` and the nominal obstacle (``pursuer_rcs`` + ``risk_rate``: the summands of the RHC pursuer's
      ``rhc_risk``; the scenario's relevance function);
    - ``loss_barrier``: ``w_b sum_j softplus(k (g_j - g_margin)) / k``, ``g`` his nominal constraint;
    - ``loss_trust``: the trust region toward the distilled policy.

    Nothing here reads the true ``rho``: the window's ``params["rho"]`` is his belief ``rho_bar``
    (:func:`learngame.training.diff_rollout.pursuer_world`), the obstacle is recomputed from ``rho_bar``.
    """

    def __init__(
        self, net: nn.Module, reference: nn.Module | None, objective: PursuerObjective, relevance: str = "logistic"
    ) -> None:
        super().__init__(net, reference, objective.trust_weight)
        objective.validate()
        self.objective = objective
        self.relevance = relevance

    def forward(self, traj: TensorDict) -> TensorDict:
        o, p, w = self.objective, traj["params"], _window_parts(traj)
        moved = w["moved"].to(w["x_p"].dtype)
        d = capture_distance(w["x_p"], w["x_e"])
        closing = w["u_c"] - w["v_c"]
        running_time = (moved * torch.sigmoid((d - w["eps"]) / o.capture_softness)).sum(1) * p["dt"]
        gap_end = capture_distance(w["x_p_end"], w["x_e_end"]) - p["eps"]
        to_go = w["open_end"].to(d.dtype) * distance_to_go(gap_end, p["t_max"] - w["t_end"], closing[:, 0])
        if o.collision_value:
            crashed = (w["event"] == Outcome.pursuer_collision).to(d.dtype)
            to_go = to_go + (crashed * distance_to_go(d - w["eps"], w["t_max"] - w["t"], closing)).sum(1)
        pursuit = closing[:, 0] * running_time + to_go
        x_w_nom = nominal_obstacle(p["x_w0"].unsqueeze(1), p["rho_bar"].unsqueeze(1), w["t"])
        t_sens = w["t"] - traj["states"]["t"][:, :1] if o.risk_time == "horizon" else w["t"]
        S_gamma = pursuer_rcs(w["x_p"], x_w_nom, p["rho_bar"].unsqueeze(1), t_sens, w["r_o"], p["polar"].unsqueeze(1),
                              self.relevance)
        rate = risk_rate(S_gamma, p["Q"].unsqueeze(1))
        risk = (moved * rate).sum(1)
        if o.risk_budget is not None:
            risk = (risk - o.risk_budget).clamp_min(0.0)
        g = constraint_g(w["x_p"], x_w_nom, w["r_o"])
        barrier = smooth_hinge(g - margin_level(w["r_o"], o.barrier_margin), o.barrier_sharpness)
        return TensorDict(
            {
                "loss_pursuit": o.pursuit_weight * pursuit.mean(),
                "loss_risk": o.risk_weight * risk.mean(),
                "loss_barrier": o.barrier_weight * (moved * barrier).sum(1).mean(),
                "loss_trust": self.trust_region(traj),
                "risk_rate": _masked_mean(rate, w["moved"]).detach(),
                "distance": _masked_mean(d, w["moved"]).detach(),
            },
            [],
        )


class EvaderLoss(_RolloutLoss):
    """The evader's fine-tuning loss on a window played in the TRUE world (she knows ``rho``).

    Terms (window means, as in :class:`PursuerLoss`):

    - ``loss_payoff`` (``E_o``): ``-w [sum_j c dt sigmoid((d_j - eps)/s) + min(gap_W, c T_left)]``, the pursuer's
      capture-time surrogate (:class:`PursuerLoss`) which she maximises; a pursuer collision ends his
      pursuit, so she is then credited the whole time left, ``c T_left``;
    - ``loss_payoff`` (``E_d``): ``-w mean_k (alpha_o J_k + alpha_d D_k)`` over each game's decisions, with
      ``D_k = -|x_hat_p^{k+N} - x_w^{k+N}|`` and ``J_k = |x_hat_p^{k+N} - x_e^{k+N}|`` (Sec. 5.1): ``x_hat_p``
      chases her path of the next N steps by pure pursuit (``pure_pursuit_rollout``) from his position at
      ``k``, ``x_w`` the TRUE obstacle. Her path beyond the window continues at her last velocity. No
      terminal value: each decision's payoff already looks N steps ahead, as the RHC expert's does. A mean,
      not a sum: ``D <= 0``, so a sum would reward short games, her own collisions included;
    - ``loss_barrier``: the smooth barrier on her TRUE constraint ``h`` (summed over the samples);
    - ``loss_trust``: the trust region toward the distilled policy.

    Terms are window sums averaged over the batch, as in :class:`PursuerLoss`.
    """

    def __init__(self, net: nn.Module, reference: nn.Module | None, objective: EvaderObjective) -> None:
        super().__init__(net, reference, objective.trust_weight)
        objective.validate()
        self.objective = objective

    def forward(self, traj: TensorDict) -> TensorDict:
        o, p, w = self.objective, traj["params"], _window_parts(traj)
        moved = w["moved"].to(w["x_p"].dtype)
        d = capture_distance(w["x_p"], w["x_e"])
        if o.game == "E_o":
            closing = w["u_c"] - w["v_c"]
            running_time = (moved * torch.sigmoid((d - w["eps"]) / o.capture_softness)).sum(1) * p["dt"]
            gap_end = capture_distance(w["x_p_end"], w["x_e_end"]) - p["eps"]
            to_go = w["open_end"].to(d.dtype) * distance_to_go(gap_end, p["t_max"] - w["t_end"], closing[:, 0])
            caught_him = (w["event"] == Outcome.pursuer_collision).to(d.dtype)
            to_go = to_go + (caught_him * closing * (w["t_max"] - w["t"]).clamp_min(0.0)).sum(1)
            payoff = closing[:, 0] * running_time + to_go
        else:  # per game, the mean over her decisions: a game's length (her crash ends it) earns nothing
            run = traj["decisions"]["running"].to(d.dtype)
            count = run.sum(1)
            payoff = (self._deception(traj) * run).sum(1) / count.clamp_min(1.0)
            payoff = payoff * (count > 0).to(d.dtype) * (run.shape[0] / (count > 0).sum().clamp_min(1))
        x_w = true_obstacle(p["x_w0"].unsqueeze(1), p["rho"].unsqueeze(1), w["t"])
        h = constraint_h(w["x_e"], x_w, w["r_o"])
        barrier = smooth_hinge(h - margin_level(w["r_o"], o.barrier_margin), o.barrier_sharpness)
        clear = torch.linalg.vector_norm(w["x_e"] - x_w, dim=-1) - w["r_o"]
        return TensorDict(
            {
                "loss_payoff": -o.payoff_weight * payoff.mean(),
                "loss_barrier": o.barrier_weight * (moved * barrier).sum(1).mean(),
                "loss_trust": self.trust_region(traj),
                "payoff": payoff.mean().detach(),
                "clearance_min": torch.where(w["moved"], clear, torch.full_like(clear, torch.inf)).min().detach(),
            },
            [],
        )

    def _deception(self, traj: TensorDict) -> Tensor:
        """``alpha_o J_k + alpha_d D_k`` at her decisions ``k = 0..W-1`` (``[B, W]``)."""
        o, p, st = self.objective, traj["params"], traj["states"]
        N = o.horizon
        x_e, x_p, t = st["x_e"], st["x_p"], st["t"]  # [B, W + 1, ...]
        W = x_e.shape[1] - 1
        dt = p["dt"][:, None, None]
        steps = torch.arange(1, N + 1, dtype=x_e.dtype, device=x_e.device)[None, :, None]

        def extend(x: Tensor) -> Tensor:  # positions s_0..s_{W+N}: past the window, the last velocity goes on
            v = (x[:, -1] - x[:, -2]) / dt[:, 0] if W >= 1 else torch.zeros_like(x[:, -1])
            return torch.cat([x, x[:, -1:] + steps * v[:, None] * dt], 1)

        e_ext = extend(x_e)
        path = e_ext[:, 1:].unfold(1, N, 1)[:, :W].transpose(-1, -2)  # [B, W, N, 2]: x_e^{k+1..k+N}
        t_end = t[:, :-1] + N * p["dt"][:, None]
        w_end = true_obstacle(p["x_w0"].unsqueeze(1), p["rho"].unsqueeze(1), t_end)
        if o.pursuer_model == "pure_pursuit":
            B = x_e.shape[0]
            u_c = p["u_c"][:, None].expand(B, W)
            hat_p = pure_pursuit_rollout(x_p[:, :-1], path, x_e[:, :-1], u_c, p["dt"][:, None].expand(B, W))[..., -1, :]
        else:
            hat_p = extend(x_p)[:, N : N + W]
        J = capture_distance(hat_p, path[..., -1, :])
        D = -torch.linalg.vector_norm(hat_p - w_end, dim=-1)
        return o.alpha_o * J + o.alpha_d * D
