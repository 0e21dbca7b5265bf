"""The inner optimisation problems of Algorithm 1 (Sec. 5.1), batched, in heading variables.

One :class:`HorizonProblem` holds ``M`` independent single-player problems over the headings
``theta [M, N]`` of one player (controls ``heading_to_velocity(theta, speed)``)::

    minimise  F(theta)   subject to   c_i(theta) = r2 - |x^{k+i} - w^{k+i}|^2 <= 0,  i = 1..N

with the positions ``x^{k+i} = x^k + dt s sum_{j<=i} [cos theta_j, sin theta_j]`` (``rollout_positions``)
and ``w`` the model obstacle's centres at the horizon samples (nominal for the pursuer and for the
evader's model of him, true for the evader's own constraint). The kinds:

``pursuer``   ``F = |x_p^{k+N} - y| + R(x_p)``: payoff ``J`` against the opponent's planned endpoint ``y``
              plus the RCS risk ``R = sum_i ||vec S_gamma^{k+i}||_Q^2`` (eq. CDP_cost; ``Q = 0`` gives P_o).
``evader``    ``F = -|x_e^{k+N} - y|`` (the argmax of ``J``).
``deceptive`` ``F = -(alpha_o |x_hat_p^{k+N} - x_e^{k+N}| + alpha_d D)``, ``D = -|x_hat_p^{k+N} - x_w^{k+N}|``
              (E_d) with ``x_hat_p`` from a pursuer model fed the evader's path (pure pursuit by default).

Derivatives. The payoff, the risk and the constraints are sums of per-sample terms ``f_i(x^{k+i})``, so
their gradient ``G_i`` and 2x2 Hessian blocks ``H_i`` in position space give the heading derivatives in
closed form (:func:`chain_to_headings`), ``O(N^2)`` per instance. The risk's closed form uses that ``S_g`` is
linear in ``x_p - x_w`` (eqs. pe_Sg, Sg_speed, Sg_heading): its 2x2 matrix is read off
``constraint_sensitivity`` itself (:func:`risk_matrices`), and ``gamma, gamma', gamma''`` come from
``learngame.game.sensitivity.relevance_derivatives``, so every formula still lives in :mod:`learngame.game`.
E_d against pure pursuit has a closed-form adjoint Hessian; any other pursuer model is differentiated by
autograd. Everything the solver evaluates per iteration is a pure function of a tensor dict
(:meth:`HorizonProblem.tensors`) and a static :class:`ProblemSpec`, so it can be compiled
(:mod:`learngame.experts.torch_backend.solver`). ``tests/experts/test_experts.py`` checks values against ``rhc_risk`` and the
derivatives against autograd.

Smoothing. Newton needs second derivatives, so inside the solver the payoff norms are
``sqrt(|d|^2 + delta^2)`` (``smooth``) and the pure-pursuit model's direction ``d / sqrt(|d|^2 + delta_pp^2)``
(``pp_smooth``); :meth:`HorizonProblem.objective` is always the exact, unsmoothed game objective.

Size (~530 lines): each objective and constraint sits next to its closed-form gradient and Hessian (the
pairs tests/experts/test_experts.py checks against autograd); splitting values from derivatives would separate what
must change together.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import torch
from torch import Tensor

from learngame.experts.linear_model import ltv_derivs, ltv_model
from learngame.game.dynamics import heading_to_velocity, pure_pursuit_rollout, rollout_positions
from learngame.game.sensitivity import constraint_sensitivity, relevance_derivatives, rhc_risk

PursuerModel = Callable[..., Tensor]
"""``f(x_p0 [...,2], x_e_path [...,N,2], x_e0 [...,2], u_c [...], dt [...]) -> x_hat_p [...,N,2]`` (E_d); a problem
with ``model_context`` also passes ``context=[..., C]`` (its rows follow the instances through the solver)."""


class ProblemSpec(NamedTuple):
    """The static (non-tensor) part of a problem: one compiled solver graph per distinct spec."""

    kind: str
    risk: bool
    relevance_name: str
    model: PursuerModel
    builtin_model: bool
    """``model`` is :func:`pure_pursuit_rollout` (closed-form derivatives, compilable)."""
    capture: bool = False
    """The capture-aware payoff :func:`capture_payoff` instead of the paper's ``J = |x^{k+N} - y|``."""
    lure: bool = False
    """Deceptive kind with the collision lure ``alpha_c C`` (``HorizonProblem.alpha_c``; autograd derivatives)."""


def _ex(t: Tensor, extra: int) -> Tensor:
    """Insert ``extra`` singleton axes after the instance axis (candidate axes of the line search)."""
    return t if extra == 0 else t.reshape(t.shape[:1] + (1,) * extra + t.shape[1:])


def _smooth_norm(d: Tensor, delta: Tensor) -> Tensor:
    """``sqrt(|d|^2 + delta^2)``: the payoff norm, smoothed at 0 so Newton's Hessian exists; ``delta [M]``."""
    delta = delta.reshape(delta.shape[:1] + (1,) * (d.dim() - 2))
    return torch.sqrt((d * d).sum(-1) + delta * delta)


def _norm_derivs(d: Tensor, delta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Value, gradient ``d/n`` and Hessian ``(I - d d^T / n^2)/n`` of the smoothed norm."""
    n = _smooth_norm(d, delta)
    u = d / n.unsqueeze(-1)
    eye = torch.eye(2, dtype=d.dtype, device=d.device)
    H = (eye - u.unsqueeze(-1) * u.unsqueeze(-2)) / n[..., None, None]
    return n, u, H


def capture_payoff(n: Tensor, eps: Tensor, c_dt: Tensor, soft: Tensor) -> Tensor:
    """The capture-aware horizon payoff ``C`` (``objective: capture``) from the players' distances ``n [M, ..., N]``
    at the horizon samples: the capture time still to go, in distance units (times ``c = u_c - v_c``),

        C = c dt sum_i sigmoid((n_i - eps) / s) + s softplus((n_N - eps) / s),

    a soft "not yet captured" count over the horizon plus the distance to go beyond it (pure pursuit closes at
    ``c``) -- the fine-tuning trainer's pursuit term (``learngame.training.losses.PursuerLoss``) without its
    ``min(., c T_left)`` (the time limit is not in the information sets). The pursuer minimises it, the evader
    maximises it; with ``s -> 0`` it is ``c`` times the capture time of the two plans (eq. tc_cost) where they
    meet inside the horizon and ``n_N - eps`` beyond it, so capturing early beats arriving on time at step N.
    ``eps, c_dt, soft [M]``."""
    sh = lambda t: t.reshape(t.shape[:1] + (1,) * (n.dim() - 1))  # noqa: E731
    z = (n - sh(eps)) / sh(soft)
    return sh(c_dt).squeeze(-1) * torch.sigmoid(z).sum(-1) + soft.reshape(z.shape[:1] + (1,) * (z.dim() - 2)) * \
        torch.nn.functional.softplus(z[..., -1])


def _capture_terms(D: Tensor, eps: Tensor, c_dt: Tensor, soft: Tensor, smooth: Tensor):
    """``C`` of :func:`capture_payoff` with smoothed norms of ``D = x - y [M, N, 2]``, and its per-sample position
    gradients ``[M, N, 2]`` and Hessian blocks ``[M, N, 2, 2]`` (every term is a function ``f_i(n_i)``:
    ``f' u`` and ``f'' u u^T + f' (I - u u^T) / n``)."""
    n, u, Hn = _norm_derivs(D, smooth)
    s = soft.unsqueeze(-1)
    z = (n - eps.unsqueeze(-1)) / s
    sg = torch.sigmoid(z)
    s1 = sg * (1.0 - sg)
    s2 = s1 * (1.0 - 2.0 * sg)
    cd = c_dt.unsqueeze(-1)
    f1 = cd * s1 / s
    f2 = cd * s2 / (s * s)
    last = torch.zeros_like(n)
    last[:, -1] = 1.0
    f1 = f1 + last * sg
    f2 = f2 + last * s1 / s
    val = (cd * sg).sum(-1) + soft * torch.nn.functional.softplus(z[:, -1])
    G = f1.unsqueeze(-1) * u
    H = f2[..., None, None] * (u.unsqueeze(-1) * u.unsqueeze(-2)) + f1[..., None, None] * Hn
    return val, G, H


def chain_to_headings(theta: Tensor, step: Tensor, GX: Tensor, HX: Tensor) -> tuple[Tensor, Tensor]:
    """Heading gradient ``[M, N]`` and Hessian ``[M, N, N]`` of ``sum_i f_i(x^{k+i})`` from its per-sample
    position gradients ``GX [M, N, 2]`` and Hessian blocks ``HX [M, N, 2, 2]``.

    With ``a = s dt``, ``dx^{k+i}/dtheta_j = a c'_j [j <= i]``, ``c'_j = [-sin, cos]``:
    ``grad_j = a c'_j . sum_{i>=j} G_i`` and
    ``hess_jk = a^2 c'_j^T (sum_{i>=max(j,k)} H_i) c'_k - [j = k] a c_j . sum_{i>=j} G_i``.
    """
    N = theta.shape[-1]
    cs, sn = torch.cos(theta), torch.sin(theta)
    c = torch.stack([cs, sn], -1)
    cp = torch.stack([-sn, cs], -1)
    a = step.unsqueeze(-1)
    Grev = GX.flip(-2).cumsum(-2).flip(-2)
    Hrev = HX.flip(-3).cumsum(-3).flip(-3)
    grad = a * (cp * Grev).sum(-1)
    # A[m, k] = Hrev_m c'_k for every pair, then pick m = max(j, k).
    A = (Hrev.unsqueeze(2) * cp[:, None, :, None, :]).sum(-1)  # [M, m, k, 2]
    idx = torch.arange(N, device=theta.device)
    mx = torch.maximum(idx[:, None], idx[None, :])
    Ag = A[:, mx, idx[None, :].expand(N, N), :]  # [M, j, k, 2] = Hrev_{max(j,k)} c'_k
    hess = (a * a).unsqueeze(-1) * (cp.unsqueeze(-2) * Ag).sum(-1)
    hess = hess - torch.diag_embed(a * (c * Grev).sum(-1))
    return grad, hess


# ------------------------------------------------------------------------------------------------
# Pure functions of (spec, tensors): what the solver evaluates every iteration
# ------------------------------------------------------------------------------------------------


def positions(T: dict[str, Tensor], theta: Tensor) -> Tensor:
    """``x^{k+1..k+N} [M, ..., N, 2]`` for headings ``theta [M, ..., N]`` (``rollout_positions``)."""
    extra = theta.dim() - 2
    return rollout_positions(_ex(T["x0"], extra), heading_to_velocity(theta, _ex(T["speed"], extra)),
                             _ex(T["dt"], extra))


def constraints(T: dict[str, Tensor], X: Tensor, r2: Tensor | None = None) -> Tensor:
    """``c_i = r2 - |x^{k+i} - w^{k+i}|^2`` ``[M, ..., N]`` (eqs. p_constraint / e_constraint at samples)."""
    extra = X.dim() - 3
    r2 = T["r2"] if r2 is None else r2
    d = X - _ex(T["w"], extra)
    return _ex(r2, extra).unsqueeze(-1) - (d * d).sum(-1)


def risk_terms(T: dict[str, Tensor], relevance_name: str, X: Tensor, need: int):
    """Per-sample risk ``gamma(g)^2 d^T P d`` summed over the horizon, with its position gradient ``[.., N, 2]``
    and Hessian blocks ``[.., N, 2, 2]`` when ``need = 2`` (``g = r_o^2 - |d|^2``, ``d = x_p - x_w``)."""
    extra = X.dim() - 3
    P = _ex(T["risk_P"], extra)
    d = X - _ex(T["w"], extra)
    d0, d1 = d[..., 0], d[..., 1]
    P00, P01, P10, P11 = P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1]
    Pd = torch.stack([P00 * d0 + P01 * d1, P10 * d0 + P11 * d1], -1)
    q = (d * Pd).sum(-1)
    g = _ex(T["r_o"], extra).unsqueeze(-1) ** 2 - (d * d).sum(-1)
    gam, g1, g2 = relevance_derivatives(g, relevance_name)
    a0 = gam * gam
    val = (a0 * q).sum(-1)
    if need == 0:
        return val, None, None
    a1 = 2 * gam * g1
    a2 = 2 * (g1 * g1 + gam * g2)
    G = (-2 * a1 * q).unsqueeze(-1) * d + 2 * a0.unsqueeze(-1) * Pd
    eye = torch.eye(2, dtype=X.dtype, device=X.device)
    dd = d.unsqueeze(-1) * d.unsqueeze(-2)
    cross = d.unsqueeze(-1) * Pd.unsqueeze(-2)
    H = (
        (4 * a2 * q)[..., None, None] * dd
        - (2 * a1 * q)[..., None, None] * eye
        - (4 * a1)[..., None, None] * (cross + cross.transpose(-1, -2))
        + 2 * a0[..., None, None] * P
    )
    return val, G, H


def _pursuit_path(spec: ProblemSpec, T: dict[str, Tensor], X: Tensor, smooth: bool) -> Tensor:
    """The evader's model of the pursuer's path ``x_hat_p [M, ..., N, 2]`` against her path ``X``."""
    extra = X.dim() - 3
    lead = X.shape[:-2] + (2,)
    xp0, x0 = _ex(T["x_p0"], extra).expand(lead), _ex(T["x0"], extra).expand(lead)
    u_c, dt = _ex(T["u_c"], extra), _ex(T["dt"], extra)
    if spec.builtin_model:
        return pure_pursuit_rollout(xp0, X, x0, u_c, dt, _ex(T["pp_smooth"], extra) if smooth else 0.0)
    if "model_context" in T:
        return spec.model(xp0, X, x0, u_c, dt, context=_ex(T["model_context"], extra))
    return spec.model(xp0, X, x0, u_c, dt)


LURE_SOFTMIN = 0.05
"""Temperature (distance units) of the soft minimum inside the solver's collision lure (exact min reported)."""


def lure(xh: Tensor, w: Tensor, tau: float | None = None) -> Tensor:
    """``C = -min_i |x_hat_p^{k+i} - w^{k+i}|`` ``[...]``: minus the modelled pursuer's closest approach to the
    obstacle centres over the horizon (a best response's lure: larger when he is predicted to run into it). With
    ``tau`` the minimum is the smooth ``-tau logsumexp(-d / tau)`` (a lower bound within ``tau log N``)."""
    d = torch.linalg.vector_norm(xh - w, dim=-1)
    if tau is None:
        return -d.amin(-1)
    return tau * torch.logsumexp(-d / tau, -1)


def value(spec: ProblemSpec, T: dict[str, Tensor], theta: Tensor) -> Tensor:
    """Smoothed objective ``F`` to minimise, ``[M, ...]`` for ``theta [M, ..., N]``."""
    X = positions(T, theta)
    extra = theta.dim() - 2
    sm = T["smooth"]
    if spec.kind == "deceptive":
        xh = _pursuit_path(spec, T, X, smooth=True)
        J = _smooth_norm(xh[..., -1, :] - X[..., -1, :], sm)
        D = -_smooth_norm(xh[..., -1, :] - _ex(T["w_end"], extra), sm)
        F = -(_ex(T["alpha_o"], extra) * J + _ex(T["alpha_d"], extra) * D)
        if spec.lure:
            F = F - _ex(T["alpha_c"], extra) * lure(xh, _ex(T["w"], extra), LURE_SOFTMIN)
        return F
    if spec.capture:
        J = capture_payoff(_smooth_norm(X - _ex(T["path"], extra), sm), T["eps"], T["c_dt"], T["soft"])
    else:
        J = _smooth_norm(X[..., -1, :] - _ex(T["target"], extra), sm)
    if spec.kind == "evader":
        return -J
    if spec.risk:
        J = J + risk_terms(T, spec.relevance_name, X, 0)[0]
    return J


def derivs(spec: ProblemSpec, T: dict[str, Tensor], theta: Tensor, GX: Tensor, HX: Tensor):
    """``F``, and the heading gradient/Hessian of ``F + sum_i e_i(x^{k+i})``, where the separable extra
    terms (the solver's constraint penalty) are given by their position derivatives ``[M, N, 2(, 2)]``."""
    step = T["speed"] * T["dt"]
    if spec.kind == "deceptive":
        if spec.lure:  # the closed forms below are E_d's payoff only
            f, gf, hf = _autograd_derivs(spec, T, theta)
        elif spec.builtin_model:
            f, gf, hf = _pure_pursuit_derivs(T, theta)
        elif spec.model is ltv_model:
            f, gf, hf = ltv_derivs(T, theta, positions(T, theta), _norm_derivs)
        else:
            f, gf, hf = _autograd_derivs(spec, T, theta)
        grad, hess = chain_to_headings(theta, step, GX, HX)
        return f, grad + gf, hess + hf
    X = positions(T, theta)
    sign = -1.0 if spec.kind == "evader" else 1.0
    if spec.capture:
        n, u, H = _capture_terms(X - T["path"], T["eps"], T["c_dt"], T["soft"], T["smooth"])
        f = sign * n
        GX = GX + sign * u
        HX = HX + sign * H
    else:
        n, u, H = _norm_derivs(X[:, -1, :] - T["target"], T["smooth"])
        f = sign * n
        GX = torch.cat([GX[:, :-1], (GX[:, -1] + sign * u).unsqueeze(1)], 1)
        HX = torch.cat([HX[:, :-1], (HX[:, -1] + sign * H).unsqueeze(1)], 1)
    if spec.kind == "pursuer" and spec.risk:
        rv, rG, rH = risk_terms(T, spec.relevance_name, X, 2)
        f = f + rv
        GX = GX + rG
        HX = HX + rH
    grad, hess = chain_to_headings(theta, step, GX, HX)
    return f, grad, hess


def _pure_pursuit_derivs(T: dict[str, Tensor], theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """E_d objective against (smoothed) pure pursuit with its exact heading gradient and Hessian.

    Forward: ``d_{i-1} = e_{i-1} - x_hat_{i-1}``, ``x_hat_i = x_hat_{i-1} + b n(d_{i-1})`` with
    ``n(d) = d / s``, ``s = sqrt(|d|^2 + delta_pp^2)``, ``Jn = (I - n n^T) / s`` and tangents
    ``T_i = dx_hat_i/dtheta``; backward adjoints ``p_{i-1} = (I - b Jn_{i-1}) p_i`` and ``q_{i-1} += b Jn_{i-1} p_i``
    (adjoint of the evader sample). Hessian = outer curvature through ``[T_N; E_N]`` + sum of the pursuit
    nodes' curvature ``D_{i-1}^T (b sum_m p_im grad^2 n_m) D_{i-1}`` + the heading curvature of ``e_i``.
    """
    M, N = theta.shape
    dtp = theta.dtype
    a = T["speed"] * T["dt"]
    b = T["u_c"] * T["dt"]
    dpp2 = (T["pp_smooth"] ** 2)
    c = torch.stack([torch.cos(theta), torch.sin(theta)], -1)
    cp = torch.stack([-c[..., 1], c[..., 0]], -1)
    X = positions(T, theta)
    E_prev = torch.cat([T["x0"].unsqueeze(1), X], 1)  # e_0..e_N
    ii = torch.arange(N + 1, device=theta.device)
    mask = (torch.arange(N, device=theta.device)[None, :] < ii[:, None]).to(dtp)  # [N+1, N]: j < i
    Emat = a[:, None, None, None] * cp.transpose(-1, -2).unsqueeze(1) * mask[None, :, None, :]  # [M,N+1,2,N]
    eye = torch.eye(2, dtype=dtp, device=theta.device)
    xh = T["x_p0"]
    Tg = torch.zeros(M, 2, N, dtype=dtp, device=theta.device)
    saved = []
    bb = b[:, None, None]
    for i in range(1, N + 1):
        d = E_prev[:, i - 1] - xh
        r = torch.sqrt((d * d).sum(-1) + dpp2).clamp_min(1e-12)
        n = d / r.unsqueeze(-1)
        Jn = (eye - n.unsqueeze(-1) * n.unsqueeze(-2)) / r[:, None, None]
        Dm = Emat[:, i - 1] - Tg
        saved.append((n, r, Jn, Dm))
        xh = xh + b.unsqueeze(-1) * n
        Tg = Tg + bb * (Jn @ Dm)
    ao, ad = T["alpha_o"], T["alpha_d"]
    s1, g1, H1 = _norm_derivs(xh - X[:, -1], T["smooth"])
    s2, g2, H2 = _norm_derivs(xh - T["w_end"], T["smooth"])
    f = -ao * s1 + ad * s2
    A3 = ao[:, None, None]
    Hxx = -A3 * H1 + ad[:, None, None] * H2
    Hxe = A3 * H1
    EN = Emat[:, N]
    Tt, Et = Tg.transpose(-1, -2), EN.transpose(-1, -2)
    cross = Tt @ Hxe @ EN
    hess = Tt @ Hxx @ Tg + cross + cross.transpose(-1, -2) - Et @ (A3 * H1) @ EN
    p = -ao.unsqueeze(-1) * g1 + ad.unsqueeze(-1) * g2
    q: list[Tensor | None] = [None] * (N + 1)
    q[N] = ao.unsqueeze(-1) * g1
    for i in range(N, 0, -1):
        n, r, Jn, Dm = saved[i - 1]
        Jp = (Jn @ p.unsqueeze(-1)).squeeze(-1)
        if i - 1 >= 1:
            q[i - 1] = (q[i - 1] if q[i - 1] is not None else 0.0) + b.unsqueeze(-1) * Jp
        pn = (p * n).sum(-1)
        pnT = p.unsqueeze(-1) * n.unsqueeze(-2)
        S = -(pnT + pnT.transpose(-1, -2) + pn[:, None, None] * eye
              - 3 * pn[:, None, None] * n.unsqueeze(-1) * n.unsqueeze(-2)) / (r * r)[:, None, None]
        hess = hess + bb * (Dm.transpose(-1, -2) @ S @ Dm)
        p = p - b.unsqueeze(-1) * Jp
    qs = torch.stack([qq if qq is not None else torch.zeros_like(q[N]) for qq in q[1:]], 1)  # q_1..q_N
    Qrev = qs.flip(1).cumsum(1).flip(1)
    grad = a.unsqueeze(-1) * (cp * Qrev).sum(-1)
    hess = hess - torch.diag_embed(a.unsqueeze(-1) * (c * Qrev).sum(-1))
    return f, grad, hess


def _autograd_derivs(spec: ProblemSpec, T: dict[str, Tensor], theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """E_d objective with exact heading gradient/Hessian by batched double backward (any pursuer model;
    rows are independent so summing over them keeps the per-row derivatives). Not compilable."""
    N = theta.shape[-1]
    with torch.enable_grad():
        th = theta.detach().requires_grad_(True)
        f = value(spec, T, th)
        (g,) = torch.autograd.grad(f.sum(), th, create_graph=True)
        rows = [torch.autograd.grad(g[:, j].sum(), th, retain_graph=j < N - 1)[0] for j in range(N)]
    return f.detach(), g.detach(), torch.stack(rows, 1)


# ------------------------------------------------------------------------------------------------
# The problem container
# ------------------------------------------------------------------------------------------------


@dataclass
class HorizonProblem:
    """``M`` single-player horizon problems (see the module docstring); all tensors have leading dim ``M``."""

    kind: str
    """``pursuer``, ``evader`` or ``deceptive``."""
    x0: Tensor
    """``[M, 2]`` current position of the deciding player."""
    speed: Tensor
    """``[M]`` its speed (``u_c`` or ``v_c``)."""
    dt: Tensor
    """``[M]`` sampling interval."""
    w: Tensor
    """``[M, N, 2]`` model obstacle centres at the horizon samples ``k+1..k+N``."""
    r2: Tensor
    """``[M]`` squared radius the samples must keep (``r_o^2``, larger with a safety margin)."""
    target: Tensor | None = None
    """``[M, 2]`` the opponent's planned endpoint ``x^{k+N}`` (pursuer / evader kinds)."""
    path: Tensor | None = None
    """``[M, N, 2]`` the opponent's planned positions (``objective: capture``; ``None``: the paper's payoff)."""
    eps: Tensor | None = None
    """``[M]`` capture radius (capture payoff)."""
    c_dt: Tensor | None = None
    """``[M]`` ``(u_c - v_c) dt``: the weight of one not-yet-captured sample (capture payoff)."""
    soft: Tensor | float = 0.05
    """``s [M]``: width of the soft capture indicator (capture payoff)."""
    risk_P: Tensor | None = None
    """``[M, N, 2, 2]`` ``K_i^T Q K_i`` with ``S_g = (K_i (x_p - x_w))^T``; ``None`` when ``Q = 0`` everywhere."""
    r_o: Tensor | None = None
    """``[M]`` obstacle radius inside the relevance argument ``g = r_o^2 - |x_p - x_w|^2``."""
    rho_bar: Tensor | None = None
    """``[M, 2]`` nominal obstacle velocity (risk check via ``rhc_risk``)."""
    t_h: Tensor | None = None
    """``[M, N]`` absolute times ``t_k + i dt`` of the samples (risk)."""
    Q: Tensor | None = None
    """``[M, 2, 2]`` risk weight (risk check via ``rhc_risk``)."""
    polar: Tensor | None = None
    """``[M]`` bool, polar uncertainty parametrisation."""
    x_p0: Tensor | None = None
    """``[M, 2]`` pursuer position (deceptive kind)."""
    u_c: Tensor | None = None
    """``[M]`` pursuer speed (deceptive kind)."""
    w_end: Tensor | None = None
    """``[M, 2]`` TRUE obstacle centre at ``k+N`` (deceptive kind)."""
    alpha_o: Tensor | None = None
    """``[M]`` weight of ``J`` (deceptive kind)."""
    alpha_d: Tensor | None = None
    """``[M]`` weight of ``D`` (deceptive kind)."""
    alpha_c: Tensor | None = None
    """``[M]`` weight of the collision lure ``C = -min_i |x_hat_p^{k+i} - w^{k+i}|`` (his closest predicted approach
    to the obstacle centres ``w`` of the horizon; deceptive kind, :func:`lure`). ``None``: E_d's payoff (Sec. 5.1);
    the planned best response's ``alpha_c`` (:mod:`learngame.exploit.planned`) sets it."""
    relevance_name: str = "logistic"
    smooth: Tensor | float = 1e-6
    """``delta [M]`` of the smoothed payoff norm used inside the solver (exact norms are reported)."""
    pp_smooth: Tensor | float = 0.0
    """``delta_pp [M]`` of the smoothed pure-pursuit direction inside the solver (deceptive kind)."""
    pursuer_model: PursuerModel = pure_pursuit_rollout
    model_context: Tensor | None = None
    """``[M, C]`` per-instance data a custom ``pursuer_model`` needs besides the positions (e.g. a learned
    opponent's information set, :mod:`learngame.exploit`), handed to it as ``context``."""

    def __post_init__(self) -> None:
        like = self.x0
        for name in ("smooth", "pp_smooth", "soft"):
            if not isinstance(getattr(self, name), Tensor):
                setattr(self, name, torch.full((like.shape[0],), float(getattr(self, name)), dtype=like.dtype,
                                               device=like.device))

    # -------------------------------------------------------------------------------------------
    @property
    def M(self) -> int:
        return self.x0.shape[0]

    @property
    def N(self) -> int:
        return self.w.shape[-2]

    @property
    def step(self) -> Tensor:
        """``a = s dt`` per instance."""
        return self.speed * self.dt

    @property
    def spec(self) -> ProblemSpec:
        return ProblemSpec(self.kind, self.kind == "pursuer" and self.risk_P is not None, self.relevance_name,
                           self.pursuer_model, self.pursuer_model is pure_pursuit_rollout,
                           self.path is not None and self.kind != "deceptive",
                           self.kind == "deceptive" and self.alpha_c is not None)

    def _tensor_fields(self) -> list[str]:
        return [n for n in _FIELD_NAMES if isinstance(getattr(self, n), Tensor)]

    def tensors(self) -> dict[str, Tensor]:
        """The tensor fields by name (the solver's compiled iteration takes these)."""
        return {k: getattr(self, k) for k in self._tensor_fields()}

    def subset(self, idx: Tensor) -> HorizonProblem:
        """Rows ``idx`` (a long index or a bool mask)."""
        return replace(self, **{k: getattr(self, k)[idx] for k in self._tensor_fields()})

    def repeat(self, K: int) -> HorizonProblem:
        """Each instance ``K`` times in a row (multi-start): row ``m K + k`` is start ``k`` of instance ``m``."""
        return replace(self, **{k: getattr(self, k).repeat_interleave(K, 0) for k in self._tensor_fields()})

    # -------------------------------------------------------------------------------------------
    def positions(self, theta: Tensor) -> Tensor:
        """``x^{k+1..k+N} [..., N, 2]`` for headings ``theta [..., N]`` (``rollout_positions``)."""
        return positions(self.tensors(), theta)

    def constraints(self, X: Tensor, r2: Tensor | None = None) -> Tensor:
        """``c_i = r2 - |x^{k+i} - w^{k+i}|^2`` ``[..., N]`` (eqs. p_constraint / e_constraint at samples)."""
        return constraints(self.tensors(), X, r2)

    def risk(self, X: Tensor) -> Tensor:
        """The RCS risk of the pursuer positions ``X [M, ..., N, 2]`` (0 without a risk term)."""
        if not self.spec.risk:
            return torch.zeros(X.shape[:-2], dtype=X.dtype, device=X.device)
        return risk_terms(self.tensors(), self.relevance_name, X, 0)[0]

    def value(self, theta: Tensor) -> Tensor:
        """Smoothed objective ``F`` to minimise, ``[...]`` for ``theta [..., N]`` (leading dim ``M``)."""
        return value(self.spec, self.tensors(), theta)

    def derivs(self, theta: Tensor, GX_extra: Tensor, HX_extra: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``F``, and the heading gradient/Hessian of ``F + sum_i e_i(x^{k+i})`` (see :func:`derivs`)."""
        return derivs(self.spec, self.tensors(), theta, GX_extra, HX_extra)

    # -------------------------------------------------------------------------------------------
    def pursuit_path(self, theta: Tensor) -> Tensor:
        """E_d: the EXACT model pursuer path ``[M, N, 2]`` against the evader plan ``theta``."""
        return _pursuit_path(self.spec, self.tensors(), self.positions(theta), smooth=False)

    def objective(self, theta: Tensor) -> Tensor:
        """The game's exact (unsmoothed) objective in its own sense: ``J + R`` (pursuer, minimised), ``J``
        (evader, maximised), ``alpha_o J + alpha_d D`` (deceptive, maximised); risk via ``rhc_risk``."""
        X = self.positions(theta)
        if self.kind == "deceptive":
            xh = self.pursuit_path(theta)
            J = torch.linalg.vector_norm(xh[:, -1] - X[:, -1], dim=-1)
            D = -torch.linalg.vector_norm(xh[:, -1] - self.w_end, dim=-1)
            out = self.alpha_o * J + self.alpha_d * D
            return out if self.alpha_c is None else out + self.alpha_c * lure(xh, self.w)
        if self.spec.capture:
            J = capture_payoff(torch.linalg.vector_norm(X - self.path, dim=-1), self.eps, self.c_dt, self.soft)
        else:
            J = torch.linalg.vector_norm(X[:, -1] - self.target, dim=-1)
        if self.kind == "pursuer" and self.Q is not None:
            J = J + rhc_risk(X, self.w, self.rho_bar, self.t_h, self.r_o, self.Q, self.polar, self.relevance_name)
        return J

    def kink_distance(self, theta: Tensor) -> Tensor:
        """``[M]`` distance of the payoff norms' arguments from 0 (where their smoothing matters)."""
        X = self.positions(theta)
        if self.kind == "deceptive":
            xh = self.pursuit_path(theta)
            return torch.minimum(torch.linalg.vector_norm(xh[:, -1] - X[:, -1], dim=-1),
                                 torch.linalg.vector_norm(xh[:, -1] - self.w_end, dim=-1))
        if self.spec.capture:
            return torch.linalg.vector_norm(X - self.path, dim=-1).amin(-1)
        return torch.linalg.vector_norm(X[:, -1] - self.target, dim=-1)

    def chase_distance(self, theta: Tensor) -> Tensor:
        """E_d: ``[M]`` closest approach of the model pursuer to the evader sample he chases (the kink of the
        pure-pursuit direction, where its smoothing matters)."""
        X = self.positions(theta)
        xh = self.pursuit_path(theta)
        prev = torch.cat([self.x0.unsqueeze(1), X[:, :-1]], 1)
        xh_prev = torch.cat([self.x_p0.unsqueeze(1), xh[:, :-1]], 1)
        return torch.linalg.vector_norm(prev - xh_prev, dim=-1).amin(-1)

    @property
    def maximise(self) -> bool:
        return self.kind != "pursuer"


_FIELD_NAMES = tuple(f.name for f in fields(HorizonProblem))


def risk_matrices(w: Tensor, rho_bar: Tensor, t_h: Tensor, Q: Tensor, polar: Tensor) -> Tensor:
    """``P_i = K_i^T Q K_i`` ``[M, N, 2, 2]``, reading the linear map ``K_i`` of ``S_g`` off
    ``constraint_sensitivity`` at unit offsets ``x_p - x_w = e_1, e_2``."""
    eye = torch.eye(2, dtype=w.dtype, device=w.device)
    cols = []
    for l in range(2):
        S = constraint_sensitivity(w + eye[l], w, rho_bar.unsqueeze(-2), t_h, polar.unsqueeze(-1))  # [M,N,1,2]
        cols.append(S.squeeze(-2))
    K = torch.stack(cols, -1)  # K[:, :, k, l] = dS_k / dd_l
    return K.transpose(-1, -2) @ Q.unsqueeze(-3) @ K
