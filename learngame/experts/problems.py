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
closed form (:func:`chain_to_headings`), ``O(N^2)`` per instance instead of a generic ``vmap(hessian)``.
The E_d objective couples all samples through the pursuer model and is differentiated with
``torch.func`` (exact Hessian, forward-over-reverse). The risk's closed form uses that ``S_g`` is linear in
``x_p - x_w`` (true for eqs. pe_Sg, Sg_speed, Sg_heading): its 2x2 matrix is read off
``constraint_sensitivity`` itself, and ``gamma', gamma''`` come from autograd of ``relevance``, so every
formula still lives in :mod:`learngame.game`; ``tests/test_experts.py`` checks values against
``rhc_risk`` and derivatives against autograd.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields, replace

import torch
from torch import Tensor

from learngame.game.dynamics import heading_to_velocity, pure_pursuit_rollout, rollout_positions
from learngame.game.sensitivity import constraint_sensitivity, relevance, rhc_risk

PursuerModel = Callable[[Tensor, Tensor, Tensor, Tensor, Tensor], Tensor]
"""``f(x_p0 [...,2], x_e_path [...,N,2], x_e0 [...,2], u_c [...], dt [...]) -> x_hat_p [...,N,2]`` (E_d)."""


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


def chain_to_headings(theta: Tensor, step: Tensor, GX: Tensor, HX: Tensor) -> tuple[Tensor, Tensor]:
    """Heading gradient ``[M, N]`` and Hessian ``[M, N, N]`` of ``sum_i f_i(x^{k+i})`` from its per-sample
    position gradients ``GX [M, N, 2]`` and Hessian blocks ``HX [M, N, 2, 2]``.

    With ``a = s dt``, ``dx^{k+i}/dtheta_j = a c'_j [j <= i]``, ``c'_j = [-sin, cos]``:
    ``grad_j = a c'_j . sum_{i>=j} G_i`` and
    ``hess_jk = a^2 c'_j^T (sum_{i>=max(j,k)} H_i) c'_k - [j = k] a c_j . sum_{i>=j} G_i``.
    """
    N = theta.shape[-1]
    c = torch.stack([torch.cos(theta), torch.sin(theta)], -1)
    cp = torch.stack([-c[..., 1], c[..., 0]], -1)
    a = step.unsqueeze(-1)
    Grev = GX.flip(-2).cumsum(-2).flip(-2)
    Hrev = HX.flip(-3).cumsum(-3).flip(-3)
    grad = a * (cp * Grev).sum(-1)
    # A[m, k] = M_m c'_k for every pair, then pick m = max(j, k).
    A = torch.einsum("bmxy,bky->bmkx", Hrev, cp)
    idx = torch.arange(N, device=theta.device)
    mx = torch.maximum(idx[:, None], idx[None, :])
    Ag = A[:, mx, idx[None, :].expand(N, N), :]  # [M, j, k, 2] = M_{max(j,k)} c'_k
    hess = (a * a).unsqueeze(-1) * (cp.unsqueeze(-2) * Ag).sum(-1)
    hess = hess - torch.diag_embed(a * (c * Grev).sum(-1))
    return grad, hess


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
    relevance_name: str = "logistic"
    smooth: Tensor | float = 1e-6
    """``delta [M]`` of the smoothed payoff norm used inside the solver (exact norms are reported)."""
    pursuer_model: PursuerModel = pure_pursuit_rollout

    def __post_init__(self) -> None:
        if not isinstance(self.smooth, Tensor):
            self.smooth = torch.full((self.x0.shape[0],), float(self.smooth), dtype=self.x0.dtype, device=self.x0.device)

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

    def _tensor_fields(self) -> list[str]:
        return [f.name for f in fields(self) if isinstance(getattr(self, f.name), Tensor)]

    def subset(self, idx: Tensor) -> HorizonProblem:
        """Rows ``idx`` (a long index or a bool mask)."""
        return replace(self, **{k: getattr(self, k)[idx] for k in self._tensor_fields()})

    def repeat(self, K: int) -> HorizonProblem:
        """Each instance ``K`` times in a row (multi-start): row ``m K + k`` is start ``k`` of instance ``m``."""
        return replace(self, **{k: getattr(self, k).repeat_interleave(K, 0) for k in self._tensor_fields()})

    # -------------------------------------------------------------------------------------------
    def positions(self, theta: Tensor) -> Tensor:
        """``x^{k+1..k+N} [..., N, 2]`` for headings ``theta [..., N]`` (``rollout_positions``)."""
        lead = theta.shape[:-1]
        extra = len(lead) - 1  # candidate axes inserted after M (line search)

        def ex(t: Tensor) -> Tensor:
            return t.reshape(t.shape[:1] + (1,) * extra + t.shape[1:])

        return rollout_positions(ex(self.x0), heading_to_velocity(theta, ex(self.speed)), ex(self.dt))

    def constraints(self, X: Tensor, r2: Tensor | None = None) -> Tensor:
        """``c_i = r2 - |x^{k+i} - w^{k+i}|^2`` ``[..., N]`` (eqs. p_constraint / e_constraint at samples)."""
        extra = X.dim() - 3
        w = self.w.reshape(self.w.shape[:1] + (1,) * extra + self.w.shape[1:])
        r2 = self.r2 if r2 is None else r2
        r2 = r2.reshape(r2.shape[:1] + (1,) * (extra + 1))
        return r2 - ((X - w) ** 2).sum(-1)

    # -------------------------------------------------------------------------------------------
    def _risk_terms(self, X: Tensor, need: int) -> tuple[Tensor, Tensor | None, Tensor | None]:
        """Per-sample risk ``gamma(g)^2 d^T P d`` with its position gradient/Hessian (``need`` = 0, 1 or 2)."""
        extra = X.dim() - 3
        P = self.risk_P.reshape(self.risk_P.shape[:1] + (1,) * extra + self.risk_P.shape[1:])
        w = self.w.reshape(self.w.shape[:1] + (1,) * extra + self.w.shape[1:])
        ro2 = (self.r_o**2).reshape(self.r_o.shape[:1] + (1,) * (extra + 1))
        d = X - w
        Pd = (P @ d.unsqueeze(-1)).squeeze(-1)
        q = (d * Pd).sum(-1)
        g = ro2 - (d * d).sum(-1)
        if need == 0:
            gam = relevance(g, self.relevance_name)
            return (gam * gam * q).sum(-1), None, None
        with torch.enable_grad():
            z = g.detach().requires_grad_(True)
            gam = relevance(z, self.relevance_name)
            (g1,) = torch.autograd.grad(gam.sum(), z, create_graph=True)
            g2 = torch.autograd.grad(g1.sum(), z, allow_unused=True)[0] if g1.requires_grad else None
        gam, g1 = gam.detach(), g1.detach()
        g2 = torch.zeros_like(g1) if g2 is None else g2.detach()
        a0 = gam * gam
        a1 = 2 * gam * g1
        a2 = 2 * (g1 * g1 + gam * g2)
        val = (a0 * q).sum(-1)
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

    def _pure_pursuit_derivs(self, theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """E_d objective against pure pursuit with its exact heading gradient and Hessian in closed form.

        Forward: ``d_{i-1} = e_{i-1} - x_hat_{i-1}``, ``x_hat_i = x_hat_{i-1} + b n(d_{i-1})`` with tangents
        ``T_i = dx_hat_i/dtheta``; backward adjoints ``p_{i-1} = (I - b Jn_{i-1}) p_i`` and ``q_{i-1} += b Jn_{i-1} p_i``
        (adjoint of the evader sample). Hessian = outer curvature through ``[T_N; E_N]`` + sum of the pursuit
        nodes' curvature ``D_{i-1}^T (b sum_m p_im grad^2 n_m) D_{i-1}`` + the heading curvature of ``e_i``.
        """
        M, N = theta.shape
        dtp = theta.dtype
        a = self.step
        b = self.u_c * self.dt
        c = torch.stack([torch.cos(theta), torch.sin(theta)], -1)
        cp = torch.stack([-c[..., 1], c[..., 0]], -1)
        X = self.positions(theta)
        E_prev = torch.cat([self.x0.unsqueeze(1), X], 1)  # e_0..e_N
        ii = torch.arange(N + 1, device=theta.device)
        mask = (torch.arange(N, device=theta.device)[None, :] < ii[:, None]).to(dtp)  # [N+1, N]: j < i
        Emat = a[:, None, None, None] * cp.transpose(-1, -2).unsqueeze(1) * mask[None, :, None, :]  # [M,N+1,2,N]
        eye = torch.eye(2, dtype=dtp, device=theta.device)
        xh = self.x_p0
        T = torch.zeros(M, 2, N, dtype=dtp, device=theta.device)
        saved = []
        bb = b[:, None, None]
        for i in range(1, N + 1):
            d = E_prev[:, i - 1] - xh
            r = torch.linalg.vector_norm(d, dim=-1).clamp_min(1e-12)
            n = d / r.unsqueeze(-1)
            Jn = (eye - n.unsqueeze(-1) * n.unsqueeze(-2)) / r[:, None, None]
            Dm = Emat[:, i - 1] - T
            saved.append((n, r, Jn, Dm))
            xh = xh + b.unsqueeze(-1) * n
            T = T + bb * (Jn @ Dm)
        ao, ad = self.alpha_o, self.alpha_d
        s1, g1, H1 = _norm_derivs(xh - X[:, -1], self.smooth)
        s2, g2, H2 = _norm_derivs(xh - self.w_end, self.smooth)
        f = -ao * s1 + ad * s2
        A3 = ao[:, None, None]
        Hxx = -A3 * H1 + ad[:, None, None] * H2
        Hxe = A3 * H1
        EN = Emat[:, N]
        Tt, Et = T.transpose(-1, -2), EN.transpose(-1, -2)
        cross = Tt @ Hxe @ EN
        hess = Tt @ Hxx @ T + cross + cross.transpose(-1, -2) - Et @ (A3 * H1) @ EN
        p = -ao.unsqueeze(-1) * g1 + ad.unsqueeze(-1) * g2
        q = [None] * (N + 1)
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

    def _deceptive_derivs(self, theta: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """E_d objective with exact heading gradient/Hessian by batched double backward (any pursuer
        model; rows are independent so summing over them keeps the per-row derivatives)."""
        N = theta.shape[-1]
        with torch.enable_grad():
            th = theta.detach().requires_grad_(True)
            f = self.value(th)
            (g,) = torch.autograd.grad(f.sum(), th, create_graph=True)
            rows = [torch.autograd.grad(g[:, j].sum(), th, retain_graph=j < N - 1)[0] for j in range(N)]
        return f.detach(), g.detach(), torch.stack(rows, 1)

    def _deceptive_args(self, extra: int) -> tuple[Tensor, ...]:
        args = (self.x0, self.speed, self.dt, self.x_p0, self.u_c, self.w_end, self.alpha_o, self.alpha_d)
        return args if extra == 0 else tuple(a.reshape(a.shape[:1] + (1,) * extra + a.shape[1:]) for a in args)

    def value(self, theta: Tensor) -> Tensor:
        """Smoothed objective ``F`` to minimise, ``[...]`` for ``theta [..., N]`` (leading dim ``M``)."""
        X = self.positions(theta)
        extra = theta.dim() - 2
        if self.kind == "deceptive":
            args = self._deceptive_args(extra)
            lead = X.shape[:-2] + (2,)
            xh = self.pursuer_model(args[3].expand(lead), X, args[0].expand(lead), args[4], args[2])
            J = _smooth_norm(xh[..., -1, :] - X[..., -1, :], self.smooth)
            D = -_smooth_norm(xh[..., -1, :] - args[5], self.smooth)
            return -(args[6] * J + args[7] * D)
        y = self.target.reshape(self.target.shape[:1] + (1,) * extra + (2,))
        J = _smooth_norm(X[..., -1, :] - y, self.smooth)
        if self.kind == "evader":
            return -J
        if self.risk_P is not None:
            J = J + self._risk_terms(X, 0)[0]
        return J

    def derivs(self, theta: Tensor, GX_extra: Tensor, HX_extra: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """``F``, and the heading gradient/Hessian of ``F + sum_i e_i(x^{k+i})``, where the separable extra
        terms (the solver's constraint penalty) are given by their position derivatives ``[M, N, 2(, 2)]``."""
        X = self.positions(theta)
        GX, HX = GX_extra.clone(), HX_extra.clone()
        if self.kind == "deceptive":
            if self.pursuer_model is pure_pursuit_rollout:
                f, gf, hf = self._pure_pursuit_derivs(theta)
            else:
                f, gf, hf = self._deceptive_derivs(theta)
            grad, hess = chain_to_headings(theta, self.step, GX, HX)
            return f, grad + gf, hess + hf
        n, u, H = _norm_derivs(X[:, -1, :] - self.target, self.smooth)
        sign = -1.0 if self.kind == "evader" else 1.0
        f = sign * n
        GX[:, -1, :] += sign * u
        HX[:, -1, :, :] += sign * H
        if self.kind == "pursuer" and self.risk_P is not None:
            rv, rG, rH = self._risk_terms(X, 2)
            f = f + rv
            GX = GX + rG
            HX = HX + rH
        grad, hess = chain_to_headings(theta, self.step, GX, HX)
        return f, grad, hess

    # -------------------------------------------------------------------------------------------
    def objective(self, theta: Tensor) -> Tensor:
        """The game's exact (unsmoothed) objective in its own sense: ``J + R`` (pursuer, minimised), ``J``
        (evader, maximised), ``alpha_o J + alpha_d D`` (deceptive, maximised); risk via ``rhc_risk``."""
        X = self.positions(theta)
        if self.kind == "deceptive":
            xh = self.pursuer_model(self.x_p0, X, self.x0, self.u_c, self.dt)
            J = torch.linalg.vector_norm(xh[:, -1] - X[:, -1], dim=-1)
            D = -torch.linalg.vector_norm(xh[:, -1] - self.w_end, dim=-1)
            return self.alpha_o * J + self.alpha_d * D
        J = torch.linalg.vector_norm(X[:, -1] - self.target, dim=-1)
        if self.kind == "pursuer" and self.Q is not None:
            J = J + rhc_risk(X, self.w, self.rho_bar, self.t_h, self.r_o, self.Q, self.polar, self.relevance_name)
        return J

    def kink_distance(self, theta: Tensor) -> Tensor:
        """``[M]`` distance of the payoff norms' arguments from 0 (where the smoothing matters)."""
        X = self.positions(theta)
        if self.kind == "deceptive":
            xh = self.pursuer_model(self.x_p0, X, self.x0, self.u_c, self.dt)
            return torch.minimum(torch.linalg.vector_norm(xh[:, -1] - X[:, -1], dim=-1),
                                 torch.linalg.vector_norm(xh[:, -1] - self.w_end, dim=-1))
        return torch.linalg.vector_norm(X[:, -1] - self.target, dim=-1)

    @property
    def maximise(self) -> bool:
        return self.kind != "pursuer"


def risk_matrices(w: Tensor, rho_bar: Tensor, t_h: Tensor, Q: Tensor, polar: Tensor) -> Tensor:
    """``P_i = K_i^T Q K_i`` ``[M, N, 2, 2]``, reading the linear map ``K_i`` of ``S_g`` off
    ``constraint_sensitivity`` at unit offsets ``x_p - x_w = e_1, e_2``."""
    M, N, _ = w.shape
    eye = torch.eye(2, dtype=w.dtype, device=w.device)
    cols = []
    for l in range(2):
        S = constraint_sensitivity(w + eye[l], w, rho_bar.unsqueeze(-2), t_h, polar.unsqueeze(-1))  # [M,N,1,2]
        cols.append(S.squeeze(-2))
    K = torch.stack(cols, -1)  # K[:, :, k, l] = dS_k / dd_l
    return K.transpose(-1, -2) @ Q.unsqueeze(-3) @ K
