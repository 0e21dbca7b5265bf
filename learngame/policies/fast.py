"""The fast inference path: packed information set in, unit heading out, features and MLP in one function.

``PolicyStrategy.act`` builds a TensorDict, selects keys, computes ~80 small tensor ops of features and
runs the network through ``nn.Sequential``; at batch 1 on a CPU nearly all of its ~1 ms is dispatch.
This module computes the SAME numbers from the packed tensor of :mod:`learngame.policies.packing`:

- :class:`FusedPolicy` (``nn.Module``): ``unpack_info`` -> :func:`learngame.policies.features.pursuer_columns`
  / ``evader_columns`` (the library's one feature implementation, which calls the game module's RCS) ->
  the checkpoint's :class:`~learngame.policies.mlp.HeadingPolicy` -> world-frame heading. Plain tensor ops,
  no TensorDict, no host synchronisation in traced form: the batched path, and the program that
  ``learngame export`` traces into TorchScript / ``torch.export`` (its ONNX graph, written node by node in
  :mod:`learngame.policies.onnx_graph`, is tested against this module).
- a numba kernel (:func:`_decide_rows`) for small CPU batches: the features row by row with the game's
  scalar formulas (:mod:`learngame.game.scalar`) and the MLP with BLAS matrix-vector products, in float32
  on the same float32 input as the network. ``tests/policies/test_fastpath.py`` checks it against the torch module
  and both against ``act`` on held-out information sets for every shipped checkpoint.

:class:`FastPolicy` picks between them (``small_batch``) and is an ordinary :class:`Strategy`, so simulate,
the evaluation harness and a safety shield use it like any other. Its inputs are checked once where they
enter (:meth:`FastPolicy.decide`: shape and dtype; :func:`~learngame.policies.packing.pack_info`: keys,
shapes, finiteness); the kernels themselves check nothing.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import torch
from numba import njit
from tensordict import TensorDict
from torch import Tensor, nn

from learngame.game import scalar as gs
from learngame.game.info import PLAYERS
from learngame.policies.features import COLUMNS, _unit, from_frame, memory_features
from learngame.policies.mlp import HeadingPolicy, MemoryRows
from learngame.policies.packing import DTYPE, info_dim, pack_info, unpack_info
from learngame.strategies.base import Strategy

ACTIVATION_CODES = {"tanh": 0, "relu": 1, "elu": 2, "gelu": 3, "silu": 4, "softplus": 5}
"""Integer code of each activation of :data:`learngame.policies.mlp.ACTIVATIONS` in the numba kernel."""
SMALL_BATCH = 16
"""Default largest batch that :class:`FastPolicy` sends to the numba kernel on a CPU (above: the torch module)."""


def _frame(player: str, info: dict[str, Tensor]) -> Tensor:
    """Unit vector towards the opponent (the ``los`` frame's x-axis), as :func:`~learngame.policies.features.policy_frame`."""
    d = info["x_e"] - info["x_p"] if player == "pursuer" else info["x_p"] - info["x_e"]
    return _unit(d)[1]


class FusedPolicy(nn.Module):
    """``packed information set [B, D] (float64) -> world unit heading [B, 2] (float64)`` in tensor ops.

    The same math as :meth:`learngame.policies.mlp.PolicyStrategy.act` divided by the speed: the features of
    :mod:`learngame.policies.features` on the unpacked columns, the memory columns for a memory policy, the
    checkpoint's network (float32 input cast, normalisation, MLP, unit projection), the ``los`` frame rotated
    back to the world axes. Traceable (``torch.jit.trace``, ``torch.export``, ``torch.onnx.export``)."""

    def __init__(self, net: HeadingPolicy, player: str) -> None:
        super().__init__()
        net.check_player(player)
        self.net = net
        self.player = player
        self.los = net.cfg.features == "los"
        self.memory = bool(net.cfg.memory)
        self.n_info = info_dim(player)

    def forward(self, x: Tensor) -> Tensor:
        info = unpack_info(self.player, x)
        f = COLUMNS[self.player](**info, los=self.los)
        e = _frame(self.player, info) if self.los else None
        if self.memory:
            f = torch.cat([f, memory_features(x[..., self.n_info: self.n_info + 2], e)], -1)
        h = self.net(f).to(x.dtype)
        return from_frame(h, e.to(h)) if e is not None else h


# ------------------------------------------------------------------------------------------------------
# numba kernel: one row at a time (small CPU batches)
# ------------------------------------------------------------------------------------------------------


@njit(cache=True, error_model="numpy")
def _to_frame(v1, v2, e1, e2):
    return v1 * e1 + v2 * e2, e1 * v2 - e2 * v1


@njit(cache=True, error_model="numpy")
def _unit2(d1, d2):
    n = math.sqrt(d1 * d1 + d2 * d2)
    m = max(n, 1e-12)
    return n, d1 / m, d2 / m


@njit(cache=True, error_model="numpy")
def _pursuer_row(x, los, rid, f):
    """:func:`learngame.policies.features.pursuer_columns` of one packed row ``x`` into ``f``; returns the frame."""
    xp1, xp2, xe1, xe2, w01, w02, rb1, rb2 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    t, u_c, v_c, eps, r_o, dt = x[8], x[9], x[10], x[11], x[12], x[13]
    Q11, Q12, Q21, Q22 = x[14], x[15], x[16], x[17]
    polar = x[18] != 0.0
    wn1, wn2 = gs.obstacle_position(w01, w02, rb1, rb2, t)
    dist_e, e1, e2 = _unit2(xe1 - xp1, xe2 - xp2)
    dist_w = math.sqrt((wn1 - xp1) ** 2 + (wn2 - xp2) ** 2)
    S1, S2 = gs.pursuer_rcs(xp1, xp2, wn1, wn2, rb1, rb2, t, r_o, polar, rid)
    g_nom = gs.constraint_g(xp1, xp2, wn1, wn2, r_o)
    rate = gs.risk_rate(S1, S2, Q11, Q12, Q21, Q22)
    i = 0
    if los:
        a1, a2 = _to_frame(wn1 - xp1, wn2 - xp2, e1, e2)
        b1, b2 = _to_frame(rb1, rb2, e1, e2)
        if not polar:  # R^T Q R with R = [e, perp(e)], perp(e) = (-e2, e1); S_gamma in the frame
            p1, p2 = -e2, e1
            q11 = e1 * (Q11 * e1 + Q12 * e2) + e2 * (Q21 * e1 + Q22 * e2)
            q12 = e1 * (Q11 * p1 + Q12 * p2) + e2 * (Q21 * p1 + Q22 * p2)
            q22 = p1 * (Q11 * p1 + Q12 * p2) + p2 * (Q21 * p1 + Q22 * p2)
            s1, s2 = _to_frame(S1, S2, e1, e2)
        else:
            q11, q12, q22, s1, s2 = Q11, Q12, Q22, S1, S2
        f[0] = dist_e
        i = 1
    else:
        a1, a2, b1, b2 = wn1 - xp1, wn2 - xp2, rb1, rb2
        q11, q12, q22, s1, s2 = Q11, Q12, Q22, S1, S2
        f[0], f[1], f[2], f[3], f[4] = xe1 - xp1, xe2 - xp2, dist_e, e1, e2
        i = 5
    f[i], f[i + 1], f[i + 2], f[i + 3], f[i + 4] = a1, a2, dist_w - r_o, b1, b2
    f[i + 5], f[i + 6], f[i + 7], f[i + 8], f[i + 9], f[i + 10] = t, r_o, eps, u_c, v_c, dt
    f[i + 11], f[i + 12], f[i + 13] = q11, q12, q22
    f[i + 14] = 1.0 if Q11 > 0 else 0.0
    f[i + 15] = 1.0 if Q22 > 0 else 0.0
    f[i + 16] = 1.0 if polar else 0.0
    f[i + 17], f[i + 18], f[i + 19], f[i + 20] = s1, s2, g_nom, rate
    return i + 21, e1, e2


@njit(cache=True, error_model="numpy")
def _evader_row(x, los, f):
    """:func:`learngame.policies.features.evader_columns` of one packed row ``x`` into ``f``; returns the frame."""
    xp1, xp2, xe1, xe2, w01, w02, rb1, rb2 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    t, u_c, v_c, eps, r_o, dt = x[8], x[9], x[10], x[11], x[12], x[13]
    r1, r2 = x[14], x[15]
    w1, w2 = gs.obstacle_position(w01, w02, r1, r2, t)
    wn1, wn2 = gs.obstacle_position(w01, w02, rb1, rb2, t)
    dist_p, e1, e2 = _unit2(xp1 - xe1, xp2 - xe2)
    if los:
        f[0] = dist_p
        i = 1
    else:
        f[0], f[1], f[2], f[3], f[4] = xp1 - xe1, xp2 - xe2, dist_p, e1, e2
        i = 5
    for k in range(4):
        if k == 0:
            d1, d2 = w1 - xe1, w2 - xe2
        elif k == 1:
            d1, d2 = wn1 - xe1, wn2 - xe2
        elif k == 2:
            d1, d2 = w1 - xp1, w2 - xp2
        else:
            d1, d2 = wn1 - xp1, wn2 - xp2
        n = math.sqrt(d1 * d1 + d2 * d2)
        if los:
            d1, d2 = _to_frame(d1, d2, e1, e2)
        f[i], f[i + 1], f[i + 2] = d1, d2, n - r_o
        i += 3
    if los:
        r1, r2 = _to_frame(r1, r2, e1, e2)
        rb1, rb2 = _to_frame(rb1, rb2, e1, e2)
    f[i], f[i + 1], f[i + 2], f[i + 3] = r1, r2, rb1, rb2
    f[i + 4], f[i + 5], f[i + 6], f[i + 7], f[i + 8], f[i + 9] = t, r_o, eps, u_c, v_c, dt
    return i + 10, e1, e2


@njit(cache=True, error_model="numpy")
def _activate(v, code):
    """The hidden activation in float64 (torch's definitions; ELU alpha 1, exact GELU, softplus threshold 20)."""
    if code == 0:
        return math.tanh(v)
    if code == 1:
        return max(v, 0.0)
    if code == 2:
        return v if v > 0.0 else math.expm1(v)
    if code == 3:
        return 0.5 * v * (1.0 + math.erf(v / math.sqrt(2.0)))
    if code == 4:
        return v / (1.0 + math.exp(-v))
    return v if v > 20.0 else math.log1p(math.exp(v))


@njit(cache=True, error_model="numpy")
def _inputs_rows(x, pursuer, los, memory, n_info, rid, mean, std, X, E):
    """The network's standardised float32 inputs ``X [B, F]`` of packed rows ``x [B, D]`` (and the frames
    ``E [B, 2]``): :func:`~learngame.policies.features.policy_inputs` then ``HeadingPolicy.raw``'s float32 cast and
    standardisation, one row at a time."""
    F = mean.shape[0]
    f = np.empty(F + 3, dtype=np.float64)
    for b in range(x.shape[0]):
        row = x[b]
        if pursuer:
            n, e1, e2 = _pursuer_row(row, los, rid, f)
        else:
            n, e1, e2 = _evader_row(row, los, f)
        if memory:  # learngame.policies.features.memory_features
            a1, a2 = row[n_info], row[n_info + 1]
            none = math.isnan(a1) or math.isnan(a2)
            if none:
                a1, a2 = 0.0, 0.0
            m = max(math.sqrt(a1 * a1 + a2 * a2), 1e-12)
            a1, a2 = a1 / m, a2 / m
            if los:
                a1, a2 = _to_frame(a1, a2, e1, e2)
            f[n], f[n + 1], f[n + 2] = a1, a2, 1.0 if none else 0.0
        for j in range(F):
            X[b, j] = (np.float32(f[j]) - mean[j]) / std[j]
        E[b, 0], E[b, 1] = e1, e2


@njit(cache=True, error_model="numpy")
def _decide_rows(x, pursuer, los, memory, n_info, rid, mean, std, theta, shapes, act, width, out):
    """World unit headings ``out [B, 2]`` of packed rows ``x [B, D]``: :class:`FusedPolicy` in scalar code.

    ``theta`` holds every layer's weight ``[n_out, n_in]`` (row major) then its bias, ``shapes [L, 2]`` their
    sizes, ``width`` the widest layer. Each layer is a float32 BLAS matrix-vector product per row (for the
    small batches this serves, a matrix product's packing of the weights costs more than it saves)."""
    B, F = x.shape[0], mean.shape[0]
    X = np.empty((B, F), dtype=np.float32)
    E = np.empty((B, 2), dtype=np.float64)
    _inputs_rows(x, pursuer, los, memory, n_info, rid, mean, std, X, E)
    h_a = np.empty(width, dtype=np.float32)
    h_b = np.empty(width, dtype=np.float32)
    L = shapes.shape[0]
    for b in range(B):
        h_a[:F] = X[b]
        src, dst = h_a, h_b
        off = 0
        for layer in range(L):
            n_out, n_in = shapes[layer, 0], shapes[layer, 1]
            W = theta[off: off + n_out * n_in].reshape((n_out, n_in))
            off += n_out * n_in
            np.dot(W, src[:n_in], dst[:n_out])
            for j in range(n_out):
                v = dst[j] + theta[off + j]
                dst[j] = v if layer == L - 1 else np.float32(_activate(np.float64(v), act))
            off += n_out
            src, dst = dst, src
        y1, y2 = src[0], src[1]
        nrm = max(np.float32(math.sqrt(np.float64(y1) * y1 + np.float64(y2) * y2)), np.float32(1e-12))
        h1, h2 = np.float64(y1 / nrm), np.float64(y2 / nrm)
        if los:
            e1, e2 = E[b, 0], E[b, 1]
            h1, h2 = h1 * e1 - h2 * e2, h1 * e2 + h2 * e1
        out[b, 0], out[b, 1] = h1, h2
    return out


class PackedStrategy(MemoryRows, Strategy):
    """A program ``packed information set [B, D] -> world unit heading [B, 2]`` as an ordinary Strategy.

    ``act`` packs the player's information set (:func:`~learngame.policies.packing.pack_info`: the checks),
    calls :meth:`decide` and scales the heading to the player's speed; a policy with memory keeps its
    previous command per episode row (:class:`~learngame.policies.mlp.MemoryRows`). Subclasses implement
    :meth:`decide`: the fast path, and the exported programs (ONNX Runtime, TorchScript, ``torch.export``).
    """

    player: str
    header: dict
    memory: bool = False
    dim: int = 0

    @property
    def uses_memory(self) -> bool:
        return self.memory

    def decide(self, x: Tensor) -> Tensor:  # pragma: no cover - abstract
        raise NotImplementedError

    def _check(self, x: Tensor) -> None:
        if x.dim() != 2 or x.shape[1] != self.dim or x.dtype != DTYPE:
            raise ValueError(f"decide: expected a float64 tensor [B, {self.dim}], got {x.dtype} {list(x.shape)}")

    def act_given(self, info: TensorDict, prev_action: Tensor | None = None) -> TensorDict:
        if self.memory and prev_action is None:
            prev_action = torch.full(info["x_p"].shape, torch.nan, dtype=DTYPE, device=info["x_p"].device)
        x = pack_info(self.player, info, prev_action if self.memory else None)
        speed = info["u_c"] if self.player == "pursuer" else info["v_c"]
        h = self.decide(x).to(dtype=speed.dtype, device=speed.device)
        return TensorDict({"action": speed.unsqueeze(-1) * h}, batch_size=info.batch_size, device=info.device)


class FastPolicy(PackedStrategy):
    """A checkpoint's policy on the fast path: ``decide(packed [B, D]) -> world unit heading [B, 2]``.

    The same decisions as :class:`~learngame.policies.mlp.PolicyStrategy` (``tests/policies/test_fastpath.py``).
    Batches up to ``small_batch`` rows on a CPU go through the numba kernel (microseconds per decision);
    larger CPU batches take the kernel's features and torch's network; other devices run :class:`FusedPolicy`
    (no autograd). :meth:`decide_numpy` is the
    kernel with numpy in and out, for a caller without tensors.
    """

    def __init__(self, net: HeadingPolicy, player: str, header: dict | None = None,
                 small_batch: int = SMALL_BATCH) -> None:
        if player not in PLAYERS:
            raise ValueError(f"player must be 'pursuer' or 'evader', got {player!r}")
        self.module = FusedPolicy(net.eval(), player)
        self.net = net
        self.player = player  # type: ignore[misc]
        self.header = dict(header or {})
        self.small_batch = int(small_batch)
        self.memory = bool(net.cfg.memory)
        self.dim = info_dim(player, self.memory)
        self._init_memory()
        lin = [m for m in net.mlp if isinstance(m, nn.Linear)]
        self._shapes = np.array([list(m.weight.shape) for m in lin], dtype=np.int64)
        self._theta = np.concatenate(
            [np.concatenate([m.weight.detach().cpu().float().numpy().ravel(), m.bias.detach().cpu().float().numpy()])
             for m in lin]
        ).astype(np.float32)
        self._width = max([net.in_dim, *(int(s[0]) for s in self._shapes)])
        self._mean = net.obs_mean.detach().cpu().float().numpy().copy()
        self._std = net.obs_std.detach().cpu().float().numpy().copy()
        # the features' relevance function is the paper's logistic one (learngame.policies.features)
        self._static = (player == "pursuer", net.cfg.features == "los", bool(net.cfg.memory), info_dim(player),
                        gs.RELEVANCE_CODES["logistic"])
        self._act = ACTIVATION_CODES[net.cfg.activation]
        self._kernel_ok = net.obs_mean.dtype == torch.float32  # the kernel computes the network in float32

    @property
    def device(self) -> torch.device:
        return self.net.obs_mean.device

    def decide_numpy(self, x: np.ndarray) -> np.ndarray:
        """World unit headings ``[B, 2]`` of packed float64 rows ``x [B, D]`` through the numba kernel."""
        if x.ndim != 2 or x.shape[1] != self.dim or x.dtype != np.float64:
            raise ValueError(f"decide: expected a float64 array [B, {self.dim}], got {x.dtype} {list(x.shape)}")
        if not self._kernel_ok:
            return self.module(torch.from_numpy(x)).detach().numpy()
        pursuer, los, memory, n_info, rid = self._static
        out = np.empty((x.shape[0], 2), dtype=np.float64)
        return _decide_rows(np.ascontiguousarray(x), pursuer, los, memory, n_info, rid, self._mean, self._std,
                            self._theta, self._shapes, self._act, self._width, out)

    def decide(self, x: Tensor) -> Tensor:
        """World unit headings ``[B, 2]`` (float64, on ``x``'s device) of the packed information sets ``x [B, D]``.

        On a CPU: the numba kernel up to ``small_batch`` rows; above, the kernel's features (one pass over the
        rows, no tensor ops) and torch's network on them (the MLP is then all the work). Elsewhere: the
        :class:`FusedPolicy` module."""
        self._check(x)
        if x.device.type == "cpu" and self._kernel_ok and self.device.type == "cpu":
            if x.shape[0] <= self.small_batch:
                return torch.from_numpy(self.decide_numpy(x.detach().numpy()))
            return self._decide_large_cpu(x.detach().numpy())
        with torch.inference_mode():
            return self.module(x.to(self.device)).to(x.device)

    def _decide_large_cpu(self, x: np.ndarray) -> Tensor:
        """Features and standardisation in the numba kernel, the network in torch (``HeadingPolicy.forward``'s
        MLP and unit projection on the same float32 input), the frame rotation in float64."""
        pursuer, los, memory, n_info, rid = self._static
        B = x.shape[0]
        X = np.empty((B, self.net.in_dim), dtype=np.float32)
        E = np.empty((B, 2), dtype=np.float64)
        _inputs_rows(np.ascontiguousarray(x), pursuer, los, memory, n_info, rid, self._mean, self._std, X, E)
        with torch.inference_mode():
            y = self.net.mlp(torch.from_numpy(X))
            h = (y / torch.linalg.vector_norm(y, dim=-1, keepdim=True).clamp_min(1e-12)).to(DTYPE)
            return from_frame(h, torch.from_numpy(E)) if los else h

    def __repr__(self) -> str:
        c = self.net.cfg
        return f"FastPolicy(player={self.player!r}, hidden={c.hidden}, activation={c.activation!r}, features={c.features!r})"


def load_fast_policy(path: str | Path, device: str | torch.device = "cpu", player: str | None = None,
                     small_batch: int = SMALL_BATCH) -> FastPolicy:
    """A checkpoint (verified by :func:`learngame.policies.checkpoint.load_policy`) on the fast path."""
    from learngame.policies.checkpoint import load_policy

    pol = load_policy(path, device=device, player=player)
    return FastPolicy(pol.net, pol.player, pol.header, small_batch=small_batch)
