"""Closed-form geometry of the safety shield (torch, batched ``[B]``, differentiable where defined).

A shielded player checks one question per decision: if I hold this heading for the next ``L`` steps of
the referee, do I keep ``|x - x_w| >= R = r_o + margin`` at every sample, against MY model of the obstacle
(the pursuer: his nominal ``rho_bar``, eq. x_dynamics; the evader: the true ``rho``)?

Holding the unit heading ``h`` at speed ``c`` from ``x``, the player is at ``x + s_i h`` after ``i`` steps,
``s_i = i dt c`` (discrete form of eq. pegame_dyn), while the model obstacle's centre is ``w_i = x_w0 + rho_m
(t + i dt)``. With ``a_i = x - w_i`` the constraint at sample ``i`` (eqs. p_constraint / e_constraint, ``r_o ->
R``) is ``|a_i + s_i h|^2 >= R^2``: a quadratic in the components of ``h``, which on the unit circle
(``|h|^2 = 1``) is LINEAR,

    a_i . h >= b_i = (R^2 - |a_i|^2 - s_i^2) / (2 s_i),

so sample ``i`` keeps the arc of headings within ``arccos(b_i / |a_i|)`` of ``a_i / |a_i|`` (every heading when
``b_i <= -|a_i|``, none when ``b_i > |a_i|``). The safe set is the intersection of the ``L`` arcs: empty, an arc,
or a union of arcs (two long arcs can overlap at both ends). The nearest safe heading to an unsafe proposal
lies on the safe set's boundary, i.e. at one of the ``2 L`` arc endpoints: :func:`project_heading` takes the
endpoint nearest to the proposal among those that satisfy every sample.

When the safe set is empty, :func:`maxmin_heading` maximises the smallest clearance ``min_i |a_i + s_i h|``:
each ``|a_i + s_i h|^2 = |a_i|^2 + s_i^2 + 2 s_i a_i . h`` is a sinusoid of the heading angle with one peak
(at ``a_i / |a_i|``), so the maximum of their lower envelope is at a peak or where two of them cross
(``(s_i a_i - s_j a_j) . h = ...``, linear again): ``L + L (L - 1)`` candidates in closed form.

Positions and obstacle centres come from :mod:`learngame.game.dynamics` (one source of truth); the RCS risk
of a look-ahead (the optional pursuer budget) from :func:`learngame.game.sensitivity.rhc_risk`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import constraint_g, nominal_obstacle, rollout_positions, true_obstacle
from learngame.game.info import PLAYERS
from learngame.game.sensitivity import rhc_risk

TOL = 1e-9
"""Slack (in cosine units of ``a_i . h / |a_i|``) allowed to candidate headings that lie on an arc's edge."""
EDGE = 1e-9
"""Metres added to the margin of the arcs a projection lands on, so that a projected heading passes the same
check as a proposal (``g <= 0`` at ``r_o + margin``) despite rounding, instead of sitting exactly on its edge."""
_TINY = 1e-30

# status codes of a shield decision (the ``fallback`` of :mod:`learngame.shield.strategy`)
SAFE, PROJECT, MAXMIN, MINRISK = 0, 1, 2, 5


@dataclass
class Lookahead:
    """The player's own model of the next ``L`` samples: where he is, how fast, where HIS obstacle will be."""

    x: Tensor
    """Own position ``[B, 2]``."""
    speed: Tensor
    """Own speed ``[B]`` (``u_c`` or ``v_c``)."""
    w: Tensor
    """Model obstacle centre ``[B, L, 2]`` at ``t + i dt``, ``i = 1..L``."""
    times: Tensor
    """Absolute sample times ``[B, L]``."""
    tau: Tensor
    """Time from now ``i dt`` ``[B, L]``."""
    dt: Tensor
    """``[B]``."""
    r_o: Tensor
    """Obstacle radius ``[B]``."""

    @property
    def steps(self) -> int:
        return self.w.shape[-2]

    def rows(self, idx: Tensor) -> Lookahead:
        return Lookahead(*(getattr(self, f)[idx] for f in ("x", "speed", "w", "times", "tau", "dt", "r_o")))


def lookahead_model(player: str, info: TensorDict, steps: int) -> Lookahead:
    """:class:`Lookahead` from the player's information set only (:mod:`learngame.game.info`).

    The pursuer's obstacle is :func:`~learngame.game.dynamics.nominal_obstacle` (``x_w0``, ``rho_bar``): his
    information set has no ``rho``. The evader's is :func:`~learngame.game.dynamics.true_obstacle` (``rho``).
    """
    if player not in PLAYERS:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    x = info["x_p"] if player == "pursuer" else info["x_e"]
    speed = info["u_c"] if player == "pursuer" else info["v_c"]
    dt, t = info["dt"].to(x.dtype), info["t"].to(x.dtype)
    k = torch.arange(1, steps + 1, dtype=x.dtype, device=x.device)
    tau = dt.unsqueeze(-1) * k
    times = t.unsqueeze(-1) + tau
    x_w0 = info["x_w0"].to(x.dtype).unsqueeze(-2)
    if player == "pursuer":
        w = nominal_obstacle(x_w0, info["rho_bar"].to(x.dtype).unsqueeze(-2), times)
    else:
        w = true_obstacle(x_w0, info["rho"].to(x.dtype).unsqueeze(-2), times)
    return Lookahead(x, speed.to(x.dtype), w, times, tau, dt, info["r_o"].to(x.dtype))


def unit(v: Tensor) -> Tensor:
    """``v / |v|`` along the last axis (the heading of a command)."""
    return v / torch.linalg.vector_norm(v, dim=-1, keepdim=True).clamp_min(1e-300)


def _perp(v: Tensor) -> Tensor:
    return torch.stack([-v[..., 1], v[..., 0]], -1)


def _lead(look: Lookahead, x: Tensor, extra: int) -> Tensor:
    """``x [B, ...]`` with ``extra`` singleton axes after the batch axis (candidate axes)."""
    return x.reshape(x.shape[:1] + (1,) * extra + x.shape[1:])


def constant_heading_positions(look: Lookahead, heading: Tensor) -> Tensor:
    """Own positions ``[B, ..., L, 2]`` holding unit ``heading [B, ..., 2]`` for the look-ahead (``rollout_positions``)."""
    extra = heading.dim() - 2
    v = heading * _lead(look, look.speed, extra).unsqueeze(-1)
    vel = v.unsqueeze(-2).expand(*v.shape[:-1], look.steps, 2)
    x0 = _lead(look, look.x, extra).expand(*v.shape)
    dt = _lead(look, look.dt, extra).expand(v.shape[:-1])
    return rollout_positions(x0, vel, dt)


def lookahead_clearance(look: Lookahead, heading: Tensor, margin: float | Tensor = 0.0) -> tuple[Tensor, Tensor]:
    """``(safe, clearance)`` of holding ``heading [B, ..., 2]``: ``g <= 0`` at every sample for ``r_o + margin``
    (:func:`~learngame.game.dynamics.constraint_g`), and ``min_i |x_i - w_i| - r_o`` (metres)."""
    extra = heading.dim() - 2
    pos = constant_heading_positions(look, heading)
    w = _lead(look, look.w, extra)
    R = _lead(look, look.r_o, extra).unsqueeze(-1) + margin
    safe = (constraint_g(pos, w, R) <= 0).all(-1)
    clear = torch.linalg.vector_norm(pos - w, dim=-1).amin(-1) - _lead(look, look.r_o, extra)
    return safe, clear


def lookahead_risk(look: Lookahead, heading: Tensor, info: TensorDict, relevance: str = "logistic") -> Tensor:
    """The pursuer's RHC risk ``sum_{i=1}^L ||vec S_gamma^{k+i}||_Q^2`` (Sec. 5.1) of holding ``heading [B, ..., 2]``.

    At the nominal obstacle (``look`` must be the pursuer's), absolute sample times, his own ``Q`` and
    parametrisation. Returns ``[B, ...]``.
    """
    extra = heading.dim() - 2
    shape = heading.shape[:-1]
    pos = constant_heading_positions(look, heading)
    w = _lead(look, look.w, extra).expand(*shape, look.steps, 2)
    times = _lead(look, look.times, extra).expand(*shape, look.steps)
    rho_bar = _lead(look, info["rho_bar"].to(pos.dtype), extra).expand(*shape, 2)
    Q = _lead(look, info["Q"].to(pos.dtype), extra).expand(*shape, 2, 2)
    polar = _lead(look, info["polar"], extra).expand(shape)
    r_o = _lead(look, look.r_o, extra).expand(shape)
    return rhc_risk(pos, w, rho_bar, times, r_o, Q, polar, relevance)


# ------------------------------------------------------------------------------------------------------
# The safe arcs and the projection
# ------------------------------------------------------------------------------------------------------


def safe_arcs(look: Lookahead, margin: float | Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Per sample, the half-plane ``centre_i . h >= kappa_i`` of safe unit headings (module docstring).

    Returns ``centre [B, L, 2]`` (``a_i / |a_i|``; zero where ``a_i = 0``), ``kappa [B, L]`` (``b_i / |a_i|``, or
    ``b_i`` where ``a_i = 0``: then the sample is safe for every heading iff ``b_i <= 0``) and ``|a_i| [B, L]``.
    """
    a = look.x.unsqueeze(-2) - look.w
    s = look.speed.unsqueeze(-1) * look.tau
    R = (look.r_o + margin).unsqueeze(-1)
    n2 = (a * a).sum(-1)
    n = torch.sqrt(n2.clamp_min(_TINY))
    pos = n2 > 0
    n_safe = torch.where(pos, n, torch.ones_like(n))
    b = (R * R - n2 - s * s) / (2.0 * s)
    return a / n_safe.unsqueeze(-1), b / n_safe, torch.where(pos, n, torch.zeros_like(n))


def arc_endpoints(centre: Tensor, kappa: Tensor, norm: Tensor, tol: float = TOL) -> tuple[Tensor, Tensor]:
    """The ``2 L`` arc endpoints ``kappa c +- sqrt(1 - kappa^2) c_perp`` ``[B, 2L, 2]`` and which exist ``[B, 2L]``.

    An arc exists where ``-1 < kappa <= 1`` (``kappa <= -1``: every heading is safe, no edge; ``> 1``: none is).
    """
    kc = kappa.clamp(-1.0, 1.0)
    root = torch.sqrt((1.0 - kc * kc).clamp_min(_TINY)).unsqueeze(-1)
    perp = _perp(centre)
    base = kc.unsqueeze(-1) * centre
    ends = torch.cat([base + root * perp, base - root * perp], dim=-2)
    exists = (norm > 0) & (kappa > -1.0) & (kappa <= 1.0 + tol)
    return ends, torch.cat([exists, exists], dim=-1)


def arc_slack(centre: Tensor, kappa: Tensor, heading: Tensor) -> Tensor:
    """``centre_i . h - kappa_i`` ``[B, C, L]`` for candidate headings ``[B, C, 2]`` (``>= 0``: sample i is safe)."""
    return torch.einsum("bcd,bld->bcl", heading, centre) - kappa.unsqueeze(-2)


def project_heading(
    look: Lookahead, proposal: Tensor, margin: float | Tensor, tol: float = TOL,
) -> tuple[Tensor, Tensor, Tensor]:
    """The nearest safe unit heading to ``proposal [B, 2]`` (any non-zero vector; its direction counts).

    Returns ``(heading [B, 2], status [B], nonempty [B])``: the proposal itself where it is safe (``SAFE``),
    else the nearest arc endpoint that keeps every sample safe (``PROJECT``), else (empty safe set) the
    max-min-clearance heading of :func:`maxmin_heading` (``MAXMIN``). Differentiable where the choice is
    unique: through the proposal where it is kept, through the state via the chosen endpoint otherwise.
    """
    h0 = unit(proposal)
    safe0, _ = lookahead_clearance(look, h0, margin)
    centre, kappa, norm = safe_arcs(look, margin + EDGE)
    ends, exists = arc_endpoints(centre, kappa, norm, tol)
    feasible = exists & (arc_slack(centre, kappa, ends) >= -tol).all(-1)
    score = torch.where(feasible, (ends * h0.unsqueeze(-2)).sum(-1), torch.full_like(feasible, -3.0, dtype=h0.dtype))
    best = score.argmax(-1)
    h_proj = torch.gather(ends, -2, best.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(-2)
    nonempty = feasible.any(-1) | safe0
    h_mm, _ = maxmin_heading(look, h0)
    heading = torch.where(safe0.unsqueeze(-1), h0, torch.where(nonempty.unsqueeze(-1), h_proj, h_mm))
    status = torch.where(safe0, SAFE, torch.where(nonempty, PROJECT, MAXMIN))
    return heading, status, nonempty


def maxmin_heading(look: Lookahead, proposal: Tensor | None = None) -> tuple[Tensor, Tensor]:
    """``argmax_h min_i |a_i + s_i h|`` over unit headings, in closed form; and that clearance minus ``r_o``.

    Candidates (module docstring): the ``L`` peaks ``a_i / |a_i|``, the ``<= 2`` crossings of every pair of
    sinusoids, and ``proposal`` (unit, ``[B, 2]``; it wins ties and covers the degenerate ``a_i = 0``).
    Returns ``(heading [B, 2], clearance [B])``.
    """
    a = look.x.unsqueeze(-2) - look.w
    s = look.speed.unsqueeze(-1) * look.tau
    n2 = (a * a).sum(-1)
    L = a.shape[-2]
    peaks = unit(a)
    cands, ok = [peaks], [n2 > 0]
    if L > 1:
        i, j = torch.triu_indices(L, L, 1, device=a.device)
        sa = s.unsqueeze(-1) * a
        p = sa[..., i, :] - sa[..., j, :]
        gam = 0.5 * ((n2[..., j] + s[..., j] ** 2) - (n2[..., i] + s[..., i] ** 2))
        pn2 = (p * p).sum(-1)
        pn = torch.sqrt(pn2.clamp_min(_TINY))
        r = gam / pn
        valid = (pn2 > 0) & (r.abs() <= 1.0)
        rc = r.clamp(-1.0, 1.0)
        root = torch.sqrt((1.0 - rc * rc).clamp_min(_TINY)).unsqueeze(-1)
        ph = p / pn.unsqueeze(-1)
        base = rc.unsqueeze(-1) * ph
        cands += [base + root * _perp(ph), base - root * _perp(ph)]
        ok += [valid, valid]
    if proposal is not None:
        cands.insert(0, unit(proposal).unsqueeze(-2))
        ok.insert(0, torch.ones_like(n2[..., :1], dtype=torch.bool))
    C = torch.cat(cands, -2)
    valid = torch.cat(ok, -1)
    env = (n2.unsqueeze(-2) + (s * s).unsqueeze(-2) + 2.0 * s.unsqueeze(-2) * torch.einsum("bcd,bld->bcl", C, a)).amin(-1)
    env = torch.where(valid, env, torch.full_like(env, -math.inf))
    best = env.argmax(-1)
    h = torch.gather(C, -2, best.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(-2)
    value = torch.gather(env, -1, best.unsqueeze(-1)).squeeze(-1)
    return h, torch.sqrt(value.clamp_min(0.0)) - look.r_o


# ------------------------------------------------------------------------------------------------------
# The pursuer's optional RCS-risk budget (search on a heading grid; not differentiated)
# ------------------------------------------------------------------------------------------------------


def _rotate(h: Tensor, angle: Tensor) -> Tensor:
    c, s = torch.cos(angle), torch.sin(angle)
    return torch.stack([c * h[..., 0] - s * h[..., 1], s * h[..., 0] + c * h[..., 1]], -1)


@torch.no_grad()
def budget_heading(
    look: Lookahead, info: TensorDict, proposal: Tensor, margin: float, budget: float, grid: int = 360,
    relevance: str = "logistic", refine: int = 2, sub: int = 33, tol: float = TOL,
) -> tuple[Tensor, Tensor, Tensor]:
    """The nearest heading to ``proposal`` that is safe AND keeps the look-ahead risk ``<= budget``.

    The risk is no closed form in the heading, so the safe candidates (a ``grid`` of headings plus the arc
    endpoints) are scored and the best one is refined ``refine`` times on ``sub`` headings across the
    neighbouring cells (resolution ``2 pi / grid / ((sub - 1) / 2)^refine``). Where no safe heading is within the
    budget, the safe heading of least risk (``MINRISK``); where no heading is safe, :func:`maxmin_heading`.
    Returns ``(heading [B, 2], status [B], risk [B])``; the proposal is kept where it qualifies (``SAFE``).
    """
    h0 = unit(proposal)
    B, dt = h0.shape[0], h0.dtype
    centre, kappa, norm = safe_arcs(look, margin + EDGE)
    ends, exists = arc_endpoints(centre, kappa, norm, tol)
    ang = torch.arange(grid, dtype=dt, device=h0.device) * (2 * math.pi / grid)
    ring = torch.stack([ang.cos(), ang.sin()], -1).expand(B, grid, 2)
    cand = torch.cat([h0.unsqueeze(-2), ends, ring], -2)
    ok = torch.cat([torch.ones_like(exists[:, :1]), exists, torch.ones(B, grid, dtype=torch.bool, device=h0.device)], -1)

    def score(c: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        safe = valid & (arc_slack(centre, kappa, c) >= -tol).all(-1)
        risk = lookahead_risk(look, c, info, relevance)
        return safe, risk, safe & (risk <= budget)

    safe, risk, good = score(cand, ok)
    safe[:, 0] = lookahead_clearance(look, h0, margin)[0]  # the proposal is judged like any other command
    good[:, 0] = safe[:, 0] & (risk[:, 0] <= budget)
    any_good, any_safe = good.any(-1), safe.any(-1)
    near = (cand * h0.unsqueeze(-2)).sum(-1)
    key = torch.where(good, near, torch.where(safe, -3.0 - risk / (1.0 + risk), torch.full_like(near, -9.0)))
    best = key.argmax(-1)
    h = torch.gather(cand, -2, best.view(-1, 1, 1).expand(-1, 1, 2)).squeeze(-2)
    width = torch.full((B,), 2 * math.pi / grid, dtype=dt, device=h0.device)
    for _ in range(refine):
        offs = torch.linspace(-1.0, 1.0, sub, dtype=dt, device=h0.device)
        local = _rotate(h.unsqueeze(-2), width.unsqueeze(-1) * offs)
        local = torch.cat([h.unsqueeze(-2), local], -2)
        s_l, r_l, g_l = score(local, torch.ones(local.shape[:-1], dtype=torch.bool, device=h0.device))
        n_l = (local * h0.unsqueeze(-2)).sum(-1)
        k_l = torch.where(any_good.unsqueeze(-1),
                          torch.where(g_l, n_l, torch.full_like(n_l, -9.0)),
                          torch.where(s_l, -r_l, torch.full_like(n_l, -math.inf)))
        k_l[:, 0] = k_l[:, 0] + 1e-15  # keep the current best on ties
        h = torch.gather(local, -2, k_l.argmax(-1).view(-1, 1, 1).expand(-1, 1, 2)).squeeze(-2)
        width = width * 2.0 / (sub - 1)
    h_mm, _ = maxmin_heading(look, h0)
    kept = good[:, 0]
    heading = torch.where(kept.unsqueeze(-1), h0, torch.where(any_safe.unsqueeze(-1), h, h_mm))
    status = torch.where(kept, SAFE, torch.where(any_good, PROJECT, torch.where(any_safe, MINRISK, MAXMIN)))
    return heading, status, lookahead_risk(look, heading, info, relevance)
