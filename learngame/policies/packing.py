"""A player's information set as one flat tensor: the input layout of the fast path and the exported programs.

Deployed controllers take a plain array, not a TensorDict, so the information set ``I_P`` / ``I_E``
(:mod:`learngame.game.info`) is laid out as the columns of one ``[B, D]`` float64 tensor (float64 because the
library's features are computed in the information set's float64 before the network's float32 input cast;
the programs reproduce that). Layout version :data:`LAYOUT_VERSION`::

    column  pursuer (D = 19)          evader (D = 16)
    0, 1    x_p_1, x_p_2              x_p_1, x_p_2          own / opponent positions (world axes, m)
    2, 3    x_e_1, x_e_2              x_e_1, x_e_2
    4, 5    x_w0_1, x_w0_2            x_w0_1, x_w0_2        obstacle centre at t = 0
    6, 7    rho_bar_1, rho_bar_2      rho_bar_1, rho_bar_2  nominal obstacle velocity
    8       t                         t                     time since the start (s)
    9..13   u_c, v_c, eps, r_o, dt    u_c, v_c, eps, r_o, dt
    14, 15  Q_11, Q_12                rho_1, rho_2          the pursuer's risk weight (row major) / TRUE rho
    16, 17  Q_21, Q_22                -
    18      polar (0 or 1)            -                     the pursuer's parametrisation (1: speed, heading)

A policy with memory (``architecture.memory``) takes two more columns, ``prev_action_1, prev_action_2``:
its own previous command in world axes, NaN at an episode's first decision.

:func:`pack_info` is the reference packer from the information-set TensorDict; it is where the checks
happen (keys, shapes, finiteness of the state), so the programs that read the tensor do none.
:func:`info_columns` names the columns; the exported files carry them in their metadata.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torch import Tensor

from learngame.game.info import EVADER_KEYS, PURSUER_KEYS

LAYOUT_VERSION = 1
"""Version of the column layout below; exported files record it and loaders refuse another."""
KEYS: dict[str, tuple[str, ...]] = {"pursuer": PURSUER_KEYS, "evader": EVADER_KEYS}
_SHAPES: dict[str, tuple[int, ...]] = {
    "x_p": (2,), "x_e": (2,), "x_w0": (2,), "rho_bar": (2,), "rho": (2,), "Q": (2, 2),
    "t": (), "u_c": (), "v_c": (), "eps": (), "r_o": (), "dt": (), "polar": (),
}
"""Trailing shape of every information-set entry (batch ``[B]`` in front)."""
MEMORY_COLUMNS: tuple[str, ...] = ("prev_action_1", "prev_action_2")
"""Extra columns of a policy with memory: its own previous command (world axes; NaN: none yet)."""
DTYPE = torch.float64
"""dtype of the packed tensor."""


def _names(key: str) -> list[str]:
    shape = _SHAPES[key]
    if shape == ():
        return [key]
    if shape == (2,):
        return [f"{key}_1", f"{key}_2"]
    return [f"{key}_{i}{j}" for i in (1, 2) for j in (1, 2)]


def info_columns(player: str, memory: bool = False) -> tuple[str, ...]:
    """Column names of ``player``'s packed information set (plus the memory columns)."""
    if player not in KEYS:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    cols = tuple(n for k in KEYS[player] for n in _names(k))
    return cols + (MEMORY_COLUMNS if memory else ())


def info_dim(player: str, memory: bool = False) -> int:
    """``len(info_columns(player, memory))``: 19 for the pursuer, 16 for the evader (+2 with memory)."""
    return len(info_columns(player, memory))


def key_slices(player: str) -> dict[str, tuple[int, int]]:
    """``{key: (start, stop)}`` column range of each information-set key in the packed tensor."""
    out, at = {}, 0
    for k in KEYS[player]:
        n = len(_names(k))
        out[k] = (at, at + n)
        at += n
    return out


def pack_info(player: str, info: TensorDictBase, prev_action: Tensor | None = None) -> Tensor:
    """The reference packer: ``player``'s information set ``[B]`` -> float64 ``[B, D]`` (layout above).

    Reads exactly the player's keys (the pursuer's never include ``rho``). Raises ``ValueError`` naming the
    key for a missing entry, a wrong shape or a non-finite value; ``prev_action`` ``[B, 2]`` (NaN rows: no
    previous command) is appended for a policy with memory.
    """
    keys = KEYS.get(player)
    if keys is None:
        raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
    if len(info.batch_size) != 1:
        raise ValueError(f"pack_info: the information set must have one batch dimension [B], got {list(info.batch_size)}")
    B = info.batch_size[0]
    cols = []
    for k in keys:
        if k not in info.keys():
            raise ValueError(f"pack_info: the {player}'s information set lacks {k!r}")
        v = info[k]
        if tuple(v.shape) != (B, *_SHAPES[k]):
            raise ValueError(f"pack_info: {k} has shape {list(v.shape)}, expected {[B, *_SHAPES[k]]}")
        cols.append(v.reshape(B, -1).to(DTYPE))
    x = torch.cat(cols, -1)
    if not bool(torch.isfinite(x).all()):  # one check (one sync) for the whole set; the key is named after
        bad = next(k for k, v in zip(keys, cols) if not bool(torch.isfinite(v).all()))
        raise ValueError(f"pack_info: {bad} holds non-finite values")
    if prev_action is not None:
        if tuple(prev_action.shape) != (B, 2):
            raise ValueError(f"pack_info: prev_action has shape {list(prev_action.shape)}, expected {[B, 2]}")
        x = torch.cat([x, prev_action.to(device=x.device, dtype=DTYPE)], -1)
    return x


def unpack_info(player: str, x: Tensor) -> dict[str, Tensor]:
    """The information-set tensors of a packed ``[..., D]`` tensor (``polar`` as bool), views where possible.

    The inverse of :func:`pack_info` on the information-set columns; the fast path and the exported
    programs start with it, so they read the same columns the packer wrote.
    """
    out = {}
    for k, (a, b) in key_slices(player).items():
        v = x[..., a:b]
        shape = _SHAPES[k]
        if shape == ():
            v = v[..., 0]
        elif shape == (2, 2):
            v = v.unflatten(-1, (2, 2))
        out[k] = v
    if "polar" in out:
        out["polar"] = out["polar"] != 0
    return out
