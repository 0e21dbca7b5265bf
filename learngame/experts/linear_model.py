"""An opponent model that is LINEAR in the deciding player's plan: the target's rollout linearised along a
nominal plan (the planned best responses of :mod:`learngame.exploit.planned`), with closed-form derivatives.

Layout of the per-instance ``context [L, 4 N + 4 N^2]`` (:func:`ltv_context`): the nominal positions of the
deciding player the model reacted to (``x^k .. x^{k+N-1}``), the model's nominal path ``x_nom^{k+1..k+N}`` and
its sensitivity ``Phi [N (model sample m), N (player sample i), 2, 2]``, so that

    x_hat^{k+m+1} = x_nom^{k+m+1} + sum_i Phi_{m,i} (e^{k+i} - e_nom^{k+i})            (linear in the plan)

E_d's payoff (Sec. 5.1, ``-(alpha_o J + alpha_d D)`` with ``J = |x_hat^{k+N} - x^{k+N}|``,
``D = -|x_hat^{k+N} - x_w^{k+N}|``) then reads only ``x_hat^{k+N}``, an affine function of the plan's positions,
so its heading gradient and Hessian follow in closed form (:func:`ltv_derivs`) instead of ``N + 1`` autograd
passes (the planned responder's largest cost: 72 of its 137 s of solver time in a profile of `learngame
exploit` against P_r). The tests check them against autograd.
"""

from __future__ import annotations

import torch
from torch import Tensor


def prev_positions(own0: Tensor, own_path: Tensor) -> Tensor:
    """The deciding player's positions the model reacts to at each step: ``x^k, x^{k+1} .. x^{k+N-1}``."""
    return torch.cat([own0.unsqueeze(-2), own_path[..., :-1, :]], -2)


def flatten_lead(lead: torch.Size, t: Tensor, *tail: int) -> Tensor:
    """``t`` broadcast to ``lead + tail`` with the leading axes flattened into one (the solver's rows)."""
    return t.expand(lead + tail).reshape((-1,) + tail)


def ltv_context(own0: Tensor, own_path: Tensor, path: Tensor, A: Tensor, Bm: Tensor, dt: Tensor) -> Tensor:
    """``[L, 4 N + 4 N^2]`` (module docstring) from the model's nominal ``path [L, N, 2]`` against the player's
    nominal ``own_path`` and the Jacobians ``A, Bm [L, N, 2, 2]`` of its command with respect to its own and the
    player's position: ``Phi_{m,i} = prod_{l = i+1}^{m} (I + dt A_l) dt B_i`` (``i <= m``; from
    ``dx^{i+1} = (I + dt A_i) dx^i + dt B_i de^i``)."""
    L, N = path.shape[:2]
    h = dt.reshape(L, 1, 1)
    eye = torch.eye(2, dtype=path.dtype, device=path.device)
    Phi = torch.zeros(L, N, N, 2, 2, dtype=path.dtype, device=path.device)
    for m in range(N):  # model sample m = x^{k+m+1}: reacts to the player's samples 0..m
        Phi[:, m, m] = h * Bm[:, m]
        if m:
            Phi[:, m, :m] = (eye + h * A[:, m]).unsqueeze(1) @ Phi[:, m - 1, :m]
    return torch.cat([prev_positions(own0, own_path).reshape(L, -1), path.reshape(L, -1), Phi.reshape(L, -1)], -1)


def _unpack(context: Tensor, N: int) -> tuple[Tensor, Tensor, Tensor]:
    L = context.shape[0]
    return (context[:, : 2 * N].reshape(L, N, 2), context[:, 2 * N: 4 * N].reshape(L, N, 2),
            context[:, 4 * N:].reshape(L, N, N, 2, 2))


def ltv_model(x_opp0: Tensor, own_path: Tensor, own0: Tensor, speed: Tensor, dt: Tensor, context: Tensor) -> Tensor:
    """:data:`~learngame.experts.problems.PursuerModel` of the linearised target (any leading shape):
    ``x_hat^{m} = x_nom^{m} + sum_i Phi_{m,i} de^i``, ``de^i`` the player's deviation from the nominal position
    the model reacted to at step ``i``."""
    lead, N = own_path.shape[:-2], own_path.shape[-2]
    ctx = flatten_lead(lead, context, context.shape[-1])
    nom_prev, nom, Phi = _unpack(ctx, N)
    de = prev_positions(flatten_lead(lead, own0, 2), own_path.reshape(-1, N, 2)) - nom_prev
    return (nom + torch.einsum("lmiab,lib->lma", Phi, de)).reshape(lead + (N, 2))


def ltv_derivs(T: dict[str, Tensor], theta: Tensor, X: Tensor, norm_derivs) -> tuple[Tensor, Tensor, Tensor]:
    """E_d's objective against :func:`ltv_model` with its exact heading gradient and Hessian (``theta [M, N]``,
    ``X [M, N, 2]`` its positions; ``norm_derivs`` the payoff's smoothed norm with its derivatives).

    ``r_1 = x_hat^{k+N} - x^{k+N}`` and ``r_2 = x_hat^{k+N} - x_w^{k+N}`` are affine in the positions,
    ``dx_hat^{k+N}/dx^{k+j} = Phi_{N-1, j}`` (``j = 1 .. N-1``); with ``dx^{k+i}/dtheta_j = a c'(theta_j)`` for
    ``j <= i`` (``a`` = speed dt), the Hessian is ``G_1^T (-alpha_o H_1) G_1 + G_2^T (alpha_d H_2) G_2`` (``G`` the
    ``[2, N]`` heading Jacobians of ``r``) minus ``diag(a c(theta_j) . sum_{i >= j} dF/dx^{k+i})``."""
    M, N = theta.shape
    dtp, dev = theta.dtype, theta.device
    nom_prev, nom, Phi = _unpack(T["model_context"], N)
    last = Phi[:, -1]  # [M, N, 2, 2]: d x_hat^{k+N} / d e^{k+i}, i = 0..N-1
    de = prev_positions(T["x0"], X) - nom_prev
    xh = nom[:, -1] + torch.einsum("miab,mib->ma", last, de)
    ao, ad = T["alpha_o"], T["alpha_d"]
    s1, g1, H1 = norm_derivs(xh - X[:, -1], T["smooth"])
    s2, g2, H2 = norm_derivs(xh - T["w_end"], T["smooth"])
    f = -ao * s1 + ad * s2
    eye = torch.eye(2, dtype=dtp, device=dev)
    P = torch.cat([last[:, 1:], torch.zeros(M, 1, 2, 2, dtype=dtp, device=dev)], 1)  # d x_hat^{k+N} / d x^{k+j}
    P1 = P.clone()
    P1[:, -1] = P1[:, -1] - eye  # d r_1 / d x^{k+j}
    c = torch.stack([torch.cos(theta), torch.sin(theta)], -1)
    cp = torch.stack([-c[..., 1], c[..., 0]], -1)
    a = (T["speed"] * T["dt"])[:, None]
    # G[m, :, j] = sum_{i >= j} P[m, i] a cp_j: the reverse cumulative sum of the position Jacobians
    R1 = P1.flip(1).cumsum(1).flip(1)
    R2 = P.flip(1).cumsum(1).flip(1)
    G1 = a[:, :, None] * torch.einsum("mjab,mjb->maj", R1, cp)  # [M, 2, N]
    G2 = a[:, :, None] * torch.einsum("mjab,mjb->maj", R2, cp)
    w1 = -ao.unsqueeze(-1) * g1  # dF/dr_1
    w2 = ad.unsqueeze(-1) * g2
    grad = torch.einsum("maj,ma->mj", G1, w1) + torch.einsum("maj,ma->mj", G2, w2)
    # Q_j = sum_{i >= j} dF/dx^{k+i} (the position gradient, reverse-accumulated)
    Q = torch.einsum("mjba,mb->mja", R1, w1) + torch.einsum("mjba,mb->mja", R2, w2)
    hess = (G1.transpose(-1, -2) @ (-ao[:, None, None] * H1) @ G1
            + G2.transpose(-1, -2) @ (ad[:, None, None] * H2) @ G2
            - torch.diag_embed(a * (c * Q).sum(-1)))
    return f, grad, hess


__all__ = ["flatten_lead", "ltv_context", "ltv_derivs", "ltv_model", "prev_positions"]
