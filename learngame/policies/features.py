"""Observation features of the learned policies, built ONLY from one player's information set (Sec. 2).

``pursuer_features`` reads exactly the keys of :data:`learngame.game.info.PURSUER_KEYS` (never the true ``rho``
or the true obstacle ``x_w``): the first thing it does is ``info.select(*PURSUER_KEYS)``, so anything
else in the TensorDict is invisible to it, and a missing key fails loudly. Likewise ``evader_features``
reads only :data:`learngame.game.info.EVADER_KEYS`.

The pursuer is risk-conditioned: the three unique entries of his risk weight ``Q [2, 2]`` (eq.
risk_measure), the uncertainty mask (which parameters he treats as uncertain, ``diag Q > 0``) and the
polar flag are inputs, together with his nominal RCS ``S_gamma`` and ``g`` at the current position (Sec.
4.2, from :mod:`learngame.game.sensitivity`), so one network covers ``P_o`` (``Q = 0``) to strongly
desensitised ``P_r``. Relative vectors are expressed from the player's own position. The relevance
function is the paper's logistic one (the relevance name is not part of the information set).

All features are batched over any leading shape ``[...]`` and keep the info set's dtype and device.

Two feature sets (``kind``) exist. ``world`` (the environment's observation and the generator's stored
``obs``) expresses vectors in the world axes. ``los`` expresses them in the player's line-of-sight frame
(x-axis towards the opponent): the game is equivariant under rotations (the dynamics, constraints, relevance
and the risk are; the Cartesian ``Q`` rotates as ``R^T Q R`` and the polar sensitivities are invariant), so a
policy on ``los`` features outputs its heading in that frame (:func:`policy_frame`, :func:`from_frame`) and
never has to learn the same manoeuvre once per direction.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.game.dynamics import constraint_g, nominal_obstacle, true_obstacle
from learngame.game.info import EVADER_KEYS, PURSUER_KEYS
from learngame.game.sensitivity import pursuer_rcs, risk_rate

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

PURSUER_FEATURES_LOS: tuple[str, ...] = (
    "dist_e", "dx_w_nom_los_1", "dx_w_nom_los_2", "clear_w_nom", "rho_bar_los_1", "rho_bar_los_2",
    "t", "r_o", "eps", "u_c", "v_c", "dt",
    "Q_los_11", "Q_los_12", "Q_los_22", "mask_1", "mask_2", "polar",
    "S_gamma_los_1", "S_gamma_los_2", "g_nom", "risk_rate",
)
"""Columns of :func:`pursuer_features_los`: the ``world`` columns in the frame ``[los_e, perp(los_e)]``
(``Q_los = R^T Q R`` and ``S_gamma_los = R^T S_gamma`` for the Cartesian parametrisation; unchanged for the
polar one, whose sensitivities are rotation invariant)."""

EVADER_FEATURES_LOS: tuple[str, ...] = (
    "dist_p",
    "dx_w_los_1", "dx_w_los_2", "clear_w", "dx_w_nom_los_1", "dx_w_nom_los_2", "clear_w_nom",
    "dpw_los_1", "dpw_los_2", "clear_p_w", "dpw_nom_los_1", "dpw_nom_los_2", "clear_p_w_nom",
    "rho_los_1", "rho_los_2", "rho_bar_los_1", "rho_bar_los_2",
    "t", "r_o", "eps", "u_c", "v_c", "dt",
)
"""Columns of :func:`evader_features_los`: the ``world`` columns in the frame ``[los_p, perp(los_p)]``."""

FEATURE_KINDS: tuple[str, ...] = ("world", "los")
"""Feature sets: world axes (the env observation) or the player's line-of-sight frame."""
FEATURE_NAMES_BY_KIND: dict[str, dict[str, tuple[str, ...]]] = {
    "world": {"pursuer": PURSUER_FEATURES, "evader": EVADER_FEATURES},
    "los": {"pursuer": PURSUER_FEATURES_LOS, "evader": EVADER_FEATURES_LOS},
}
FEATURE_NAMES: dict[str, tuple[str, ...]] = FEATURE_NAMES_BY_KIND["world"]
INFO_KEYS: dict[str, tuple[str, ...]] = {"pursuer": PURSUER_KEYS, "evader": EVADER_KEYS}


def _unit(d: Tensor) -> tuple[Tensor, Tensor]:
    n = torch.linalg.vector_norm(d, dim=-1, keepdim=True)
    return n.squeeze(-1), d / n.clamp_min(1e-12)


def to_frame(v: Tensor, e: Tensor) -> Tensor:
    """Components ``[..., 2]`` of ``v`` in the orthonormal frame ``[e, perp(e)]`` (``e`` a unit vector)."""
    return torch.stack([(v * e).sum(-1), e[..., 0] * v[..., 1] - e[..., 1] * v[..., 0]], -1)


def from_frame(w: Tensor, e: Tensor) -> Tensor:
    """Inverse of :func:`to_frame`: the world vector with components ``w`` in ``[e, perp(e)]``."""
    return torch.stack([w[..., 0] * e[..., 0] - w[..., 1] * e[..., 1], w[..., 0] * e[..., 1] + w[..., 1] * e[..., 0]], -1)


def pursuer_columns(
    x_p: Tensor, x_e: Tensor, x_w0: Tensor, rho_bar: Tensor, t: Tensor, u_c: Tensor, v_c: Tensor, eps: Tensor,
    r_o: Tensor, dt: Tensor, Q: Tensor, polar: Tensor, los: bool = False,
) -> Tensor:
    """Pursuer features from the tensors of ``I_P`` (arguments named like :data:`PURSUER_KEYS`), in world
    axes or (``los``) in his line-of-sight frame. The one implementation behind :func:`pursuer_features`,
    :func:`pursuer_features_los` and the packed fast path (:mod:`learngame.policies.fast`)."""
    x_w_nom = nominal_obstacle(x_w0, rho_bar, t)
    dist_e, e = _unit(x_e - x_p)
    dist_w, _ = _unit(x_w_nom - x_p)
    S_gamma = pursuer_rcs(x_p, x_w_nom, rho_bar, t, r_o, polar).squeeze(-2)  # [..., 2] (q = 1)
    g_nom = constraint_g(x_p, x_w_nom, r_o)
    rate = risk_rate(S_gamma.unsqueeze(-2), Q)
    mask = (Q.flatten(-2)[..., [0, 3]] > 0).to(x_p.dtype)
    if los:  # Cartesian sensitivities and Q rotate with the frame; polar ones are rotation invariant
        cart = ~polar.bool()
        R = torch.stack([e, torch.stack([-e[..., 1], e[..., 0]], -1)], -1)  # columns e, perp(e)
        S_gamma = torch.where(cart.unsqueeze(-1), to_frame(S_gamma, e), S_gamma)
        Q = torch.where(cart[..., None, None], R.transpose(-1, -2) @ Q @ R, Q)
        head, vec = [dist_e.unsqueeze(-1)], lambda v: to_frame(v, e)
    else:
        head, vec = [x_e - x_p, dist_e.unsqueeze(-1), e], lambda v: v
    cols = head + [
        vec(x_w_nom - x_p), (dist_w - r_o).unsqueeze(-1), vec(rho_bar),
        torch.stack([t, r_o, eps, u_c, v_c, dt], dim=-1),
        Q.flatten(-2)[..., [0, 1, 3]], mask, polar.to(x_p.dtype).unsqueeze(-1),
        S_gamma, torch.stack([g_nom, rate], dim=-1),
    ]
    return torch.cat(cols, dim=-1)


def evader_columns(
    x_p: Tensor, x_e: Tensor, x_w0: Tensor, rho_bar: Tensor, t: Tensor, u_c: Tensor, v_c: Tensor, eps: Tensor,
    r_o: Tensor, dt: Tensor, rho: Tensor, los: bool = False,
) -> Tensor:
    """Evader features from the tensors of ``I_E`` (arguments named like :data:`EVADER_KEYS`), in world axes
    or (``los``) in her line-of-sight frame; behind :func:`evader_features` and the packed fast path."""
    x_w = true_obstacle(x_w0, rho, t)
    x_w_nom = nominal_obstacle(x_w0, rho_bar, t)
    dist_p, e = _unit(x_p - x_e)
    if los:
        cols, vec = [dist_p.unsqueeze(-1)], lambda v: to_frame(v, e)
    else:
        cols, vec = [x_p - x_e, dist_p.unsqueeze(-1), e], lambda v: v
    for a, b in ((x_w, x_e), (x_w_nom, x_e), (x_w, x_p), (x_w_nom, x_p)):
        d = a - b
        cols += [vec(d), (torch.linalg.vector_norm(d, dim=-1) - r_o).unsqueeze(-1)]
    cols += [
        vec(rho), vec(rho_bar),
        torch.stack([t, r_o, eps, u_c, v_c, dt], dim=-1),
    ]
    return torch.cat(cols, dim=-1)


COLUMNS: dict[str, Callable[..., Tensor]] = {"pursuer": pursuer_columns, "evader": evader_columns}
"""Tensor-level feature function of each player (keyword arguments: the information-set keys, ``los``)."""


def _pursuer_columns(info: TensorDict, los: bool) -> Tensor:
    """Pursuer features from ``I_P`` only: exactly the keys of :data:`PURSUER_KEYS` are read."""
    info = info.select(*PURSUER_KEYS)
    return pursuer_columns(**{k: info[k] for k in PURSUER_KEYS}, los=los)


def _evader_columns(info: TensorDict, los: bool) -> Tensor:
    """Evader features from ``I_E`` only: exactly the keys of :data:`EVADER_KEYS` are read."""
    info = info.select(*EVADER_KEYS)
    return evader_columns(**{k: info[k] for k in EVADER_KEYS}, los=los)


def pursuer_features(info: TensorDict) -> Tensor:
    """Pursuer observation ``[..., F_P]`` (columns :data:`PURSUER_FEATURES`) from ``I_P`` only."""
    return _pursuer_columns(info, los=False)


def pursuer_features_los(info: TensorDict) -> Tensor:
    """Pursuer observation in his line-of-sight frame (columns :data:`PURSUER_FEATURES_LOS`), from ``I_P``."""
    return _pursuer_columns(info, los=True)


def evader_features(info: TensorDict) -> Tensor:
    """Evader observation ``[..., F_E]`` (columns :data:`EVADER_FEATURES`) from ``I_E`` only."""
    return _evader_columns(info, los=False)


def evader_features_los(info: TensorDict) -> Tensor:
    """Evader observation in her line-of-sight frame (columns :data:`EVADER_FEATURES_LOS`), from ``I_E``."""
    return _evader_columns(info, los=True)


FEATURES: dict[str, Callable[[TensorDict], Tensor]] = {"pursuer": pursuer_features, "evader": evader_features}
"""``world`` feature function of each player."""
FEATURES_BY_KIND: dict[str, dict[str, Callable[[TensorDict], Tensor]]] = {
    "world": FEATURES, "los": {"pursuer": pursuer_features_los, "evader": evader_features_los},
}


def _check_player(player: str) -> str:
    if player not in FEATURES:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    return player


def _check_kind(kind: str) -> str:
    if kind not in FEATURES_BY_KIND:
        raise ValueError(f"feature kind must be one of {FEATURE_KINDS}, got {kind!r}")
    return kind


def feature_dim(player: str, kind: str = "world") -> int:
    """Number of feature columns ``F_P`` / ``F_E`` of ``player``."""
    return len(feature_names(player, kind))


def feature_names(player: str, kind: str = "world") -> tuple[str, ...]:
    """Column names of ``player``'s features (stored in checkpoint headers)."""
    return FEATURE_NAMES_BY_KIND[_check_kind(kind)][_check_player(player)]


def features_for(player: str, info: TensorDict, kind: str = "world") -> Tensor:
    """``player``'s features of kind ``kind`` from his/her information set."""
    return FEATURES_BY_KIND[_check_kind(kind)][_check_player(player)](info)


MEMORY_FEATURES: tuple[str, ...] = ("prev_heading_1", "prev_heading_2", "no_prev")
"""Extra input columns of a policy with memory: its own previous command as a unit heading in the policy's
frame (zeros with ``no_prev = 1`` at an episode's first decision)."""


def memory_features(prev_action: Tensor, frame: Tensor | None) -> Tensor:
    """Columns :data:`MEMORY_FEATURES` ``[..., 3]`` from the previous command ``[..., 2]`` (world axes; NaN
    rows: none yet). A player knows what he did himself, so this adds no information about the world."""
    none = torch.isnan(prev_action).any(-1, keepdim=True)
    h = torch.where(none, torch.zeros_like(prev_action), prev_action)
    h = h / torch.linalg.vector_norm(h, dim=-1, keepdim=True).clamp_min(1e-12)
    if frame is not None:
        h = to_frame(h, frame.to(h))
    return torch.cat([h, none.to(h.dtype)], -1)


def policy_input_names(player: str, kind: str = "world", memory: bool = False) -> tuple[str, ...]:
    """Input columns of a policy: its ``kind`` features, then :data:`MEMORY_FEATURES` when it has memory."""
    return feature_names(player, kind) + (MEMORY_FEATURES if memory else ())


def policy_input_dim(player: str, kind: str = "world", memory: bool = False) -> int:
    """``len(policy_input_names(player, kind, memory))``."""
    return len(policy_input_names(player, kind, memory))


def policy_inputs(
    player: str, info: TensorDict, kind: str = "world", prev_action: Tensor | None = None
) -> Tensor:
    """A policy's input ``[..., F (+3)]``: ``kind`` features of ``info``, plus the memory columns of
    ``prev_action`` (its own previous command, world axes, NaN = none) when that is given."""
    f = features_for(player, info, kind)
    if prev_action is None:
        return f
    return torch.cat([f, memory_features(prev_action.to(f), policy_frame(player, info, kind))], -1)


def mirror_signs(player: str, kind: str = "los", memory: bool = False) -> Tensor:
    """Per-column signs ``[F]`` that reflect ``kind`` features across the line of sight (``y -> -y``).

    The game is symmetric under that reflection (dynamics, constraints, relevance; the risk with ``Q``
    mapped to ``F Q F``, ``F = diag(1, -1)``, in both parametrisations), so a reflected sample with the
    reflected expert heading ``[h_1, -h_2]`` is again a valid sample. Only defined for ``los`` features."""
    if _check_kind(kind) != "los":
        raise ValueError(f"mirror_signs: reflection needs line-of-sight features, not {kind!r}")
    names = policy_input_names(player, kind, memory)
    return torch.tensor([-1.0 if n.endswith("_los_2") or n in ("Q_los_12", "prev_heading_2") else 1.0 for n in names])


def policy_frame(player: str, info: TensorDict, kind: str = "world") -> Tensor | None:
    """Unit x-axis ``[..., 2]`` of the frame a ``kind`` policy's heading is expressed in (``None``: world).

    ``los``: towards the opponent, from the player's own information set (both know both positions)."""
    if _check_kind(kind) == "world":
        return None
    keys = INFO_KEYS[_check_player(player)]
    info = info.select(*keys)
    d = info["x_e"] - info["x_p"] if player == "pursuer" else info["x_p"] - info["x_e"]
    return _unit(d)[1]
