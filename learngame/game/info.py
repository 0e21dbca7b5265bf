"""Information sets (Sec. 2): what each player is allowed to see.

``I_P(t) = {x_p, x_e, x_w0, rho_bar}`` plus time and common knowledge (speeds, radii, dt) and the
pursuer's own risk settings (Q, uncertainty parametrisation); ``I_E(t)`` adds the TRUE ``rho``.
Strategies are only ever called with these TensorDicts, never with the full state, so a pursuer
strategy cannot read the true obstacle even by accident.
"""

from __future__ import annotations

from tensordict import TensorDict

PLAYERS = ("pursuer", "evader")
"""The two players, in the order every table, record and loop uses."""
OTHER = {"pursuer": "evader", "evader": "pursuer"}
"""Each player's opponent."""

COMMON_KEYS = ("x_p", "x_e", "x_w0", "rho_bar", "t", "u_c", "v_c", "eps", "r_o", "dt")
PURSUER_KEYS = COMMON_KEYS + ("Q", "polar")
EVADER_KEYS = COMMON_KEYS + ("rho",)


def _gather(state: TensorDict, params: TensorDict, keys: tuple[str, ...]) -> TensorDict:
    out = {}
    for k in keys:
        out[k] = state[k] if k in ("x_p", "x_e", "t") else params[k]
    return TensorDict(out, batch_size=state.batch_size, device=state.device)


def pursuer_info(state: TensorDict, params: TensorDict) -> TensorDict:
    """``I_P``: positions, time, ``x_w0``, ``rho_bar``, common knowledge, his Q. Never ``rho`` or ``x_w``."""
    return _gather(state, params, PURSUER_KEYS)


def evader_info(state: TensorDict, params: TensorDict) -> TensorDict:
    """``I_E``: everything in ``I_P`` except the pursuer's private risk settings, plus the true ``rho``."""
    return _gather(state, params, EVADER_KEYS)


def info_for(player: str, state: TensorDict, params: TensorDict) -> TensorDict:
    if player == "pursuer":
        return pursuer_info(state, params)
    if player == "evader":
        return evader_info(state, params)
    raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
