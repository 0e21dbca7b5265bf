"""Observation features of the learned policies, built ONLY from one player's information set (Sec. 2).

``pursuer_features`` reads exactly the keys of :data:`learngame.info.PURSUER_KEYS` (never the true ``rho``
or the true obstacle ``x_w``): the first thing it does is ``info.select(*PURSUER_KEYS)``, so anything
else in the TensorDict is invisible to it, and a missing key fails loudly. Likewise ``evader_features``
reads only :data:`learngame.info.EVADER_KEYS`.

The pursuer is risk-conditioned: the three unique entries of his risk weight ``Q [2, 2]`` (eq.
risk_measure), the uncertainty mask (which parameters he treats as uncertain, ``diag Q > 0``) and the
polar flag are inputs, together with his nominal RCS ``S_gamma`` and ``g`` at the current position (Sec.
4.2, from :mod:`learngame.game.sensitivity`), so one network covers ``P_o`` (``Q = 0``) to strongly
desensitised ``P_r``. Relative vectors are expressed from the player's own position. The relevance
function is the paper's logistic one (the relevance name is not part of the information set).

All features are batched over any leading shape ``[...]`` and keep the info set's dtype and device.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import constraint_g, nominal_obstacle, true_obstacle
from learngame.game.sensitivity import pursuer_rcs, risk_rate
from learngame.info import EVADER_KEYS, PURSUER_KEYS

PURSUER_FEATURES: tuple[str, ...] = (
    "dx_e_1", "dx_e_2", "dist_e", "los_e_1", "los_e_2",
    "dx_w_nom_1", "dx_w_nom_2", "clear_w_nom",
    "rho_bar_1", "rho_bar_2", "t", "r_o", "eps", "u_c", "v_c", "dt",
    "Q_11", "Q_12", "Q_22", "mask_1", "mask_2", "polar",
    "S_gamma_1", "S_gamma_2", "g_nom", "risk_rate",
)
"""Names of the columns of :func:`pursuer_features` (``dx_e = x_e - x_p``, ``los_e`` its unit vector,
``dx_w_nom = x_w_nom - x_p`` with ``x_w_nom = x_w0 + rho_bar t``, ``clear_w_nom = |dx_w_nom| - r_o``,
``mask_i = [Q_ii > 0]``, ``S_gamma`` the nominal RCS, ``g_nom = r_o^2 - |dx_w_nom|^2`` (eq. p_constraint),
``risk_rate = vec(S_gamma)^T Q vec(S_gamma)``)."""

EVADER_FEATURES: tuple[str, ...] = (
    "dx_p_1", "dx_p_2", "dist_p", "los_p_1", "los_p_2",
    "dx_w_1", "dx_w_2", "clear_w",
    "dx_w_nom_1", "dx_w_nom_2", "clear_w_nom",
    "dpw_1", "dpw_2", "clear_p_w",
    "dpw_nom_1", "dpw_nom_2", "clear_p_w_nom",
    "rho_1", "rho_2", "rho_bar_1", "rho_bar_2",
    "t", "r_o", "eps", "u_c", "v_c", "dt",
)
"""Names of the columns of :func:`evader_features` (``dx_p = x_p - x_e``; ``dx_w`` / ``dx_w_nom``: true /
nominal obstacle minus ``x_e``; ``dpw`` / ``dpw_nom``: true / nominal obstacle minus ``x_p``, i.e. where the
pursuer really is w.r.t. the obstacle and where he believes it is, which deception exploits)."""

FEATURE_NAMES: dict[str, tuple[str, ...]] = {"pursuer": PURSUER_FEATURES, "evader": EVADER_FEATURES}
INFO_KEYS: dict[str, tuple[str, ...]] = {"pursuer": PURSUER_KEYS, "evader": EVADER_KEYS}


def _unit(d: Tensor) -> tuple[Tensor, Tensor]:
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    return n.squeeze(-1), d / n.clamp_min(1e-12)


def pursuer_features(info: TensorDict) -> Tensor:
    """Pursuer observation ``[..., F_P]`` (columns :data:`PURSUER_FEATURES`) from ``I_P`` only."""
    info = info.select(*PURSUER_KEYS)
    x_p, x_e, t, r_o = info["x_p"], info["x_e"], info["t"], info["r_o"]
    rho_bar, Q, polar = info["rho_bar"], info["Q"], info["polar"]
    x_w_nom = nominal_obstacle(info["x_w0"], rho_bar, t)
    dist_e, los_e = _unit(x_e - x_p)
    dist_w, _ = _unit(x_w_nom - x_p)
    S_gamma = pursuer_rcs(x_p, x_w_nom, rho_bar, t, r_o, polar).squeeze(-2)  # [..., 2] (q = 1)
    g_nom = constraint_g(x_p, x_w_nom, r_o)
    rate = risk_rate(S_gamma.unsqueeze(-2), Q)
    q = Q.flatten(-2)[..., [0, 1, 3]]  # Q_11, Q_12, Q_22
    cols = [
        x_e - x_p, dist_e.unsqueeze(-1), los_e,
        x_w_nom - x_p, (dist_w - r_o).unsqueeze(-1),
        rho_bar,
        torch.stack([t, r_o, info["eps"], info["u_c"], info["v_c"], info["dt"]], dim=-1),
        q, (q[..., [0, 2]] > 0).to(x_p.dtype), polar.to(x_p.dtype).unsqueeze(-1),
        S_gamma, torch.stack([g_nom, rate], dim=-1),
    ]
    return torch.cat(cols, dim=-1)


def evader_features(info: TensorDict) -> Tensor:
    """Evader observation ``[..., F_E]`` (columns :data:`EVADER_FEATURES`) from ``I_E`` only."""
    info = info.select(*EVADER_KEYS)
    x_p, x_e, t, r_o = info["x_p"], info["x_e"], info["t"], info["r_o"]
    x_w = true_obstacle(info["x_w0"], info["rho"], t)
    x_w_nom = nominal_obstacle(info["x_w0"], info["rho_bar"], t)
    dist_p, los_p = _unit(x_p - x_e)
    cols = [x_p - x_e, dist_p.unsqueeze(-1), los_p]
    for a, b in ((x_w, x_e), (x_w_nom, x_e), (x_w, x_p), (x_w_nom, x_p)):
        d = a - b
        cols += [d, (torch.linalg.vector_norm(d, dim=-1) - r_o).unsqueeze(-1)]
    cols += [
        info["rho"], info["rho_bar"],
        torch.stack([t, r_o, info["eps"], info["u_c"], info["v_c"], info["dt"]], dim=-1),
    ]
    return torch.cat(cols, dim=-1)


FEATURES: dict[str, Callable[[TensorDict], Tensor]] = {"pursuer": pursuer_features, "evader": evader_features}
"""Feature function of each player."""


def _check_player(player: str) -> str:
    if player not in FEATURES:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    return player


def feature_dim(player: str) -> int:
    """Number of feature columns ``F_P`` / ``F_E`` of ``player``."""
    return len(FEATURE_NAMES[_check_player(player)])


def feature_names(player: str) -> tuple[str, ...]:
    """Column names of ``player``'s features (stored in checkpoint headers)."""
    return FEATURE_NAMES[_check_player(player)]


def features_for(player: str, info: TensorDict) -> Tensor:
    """``FEATURES[player](info)``."""
    return FEATURES[_check_player(player)](info)
