"""A lean ONNX graph of the fast path, written node by node for ONNX Runtime's batch-1 latency.

``torch.onnx.export`` of :class:`~learngame.policies.fast.FusedPolicy` translates every small tensor op of the
features (slices, unsqueezes, stacks of 2-vectors) into its own node: ~140-190 nodes, and at batch 1 ONNX
Runtime spends nearly all its time in per-node dispatch (a few hundred microseconds; its bare MLP alone takes a
tenth of that). This module builds the same function in a few dozen nodes by vectorising across the feature
columns: all 2-vectors go through one norm, one division and one batched frame-rotation ``MatMul``; the
linear picks of information-set columns are constant ``MatMul``s; the feature vector is one ``Gather`` from a
pool of computed columns, indexed by the feature names of :mod:`learngame.policies.features`.

It is the ONNX twin of :func:`learngame.policies.features.pursuer_columns` / ``evader_columns`` (float64, the
same formulas in a different association order: differences of a few float64 ulps, invisible after the
network's float32 input cast) followed by :class:`~learngame.policies.mlp.HeadingPolicy` in float32 exactly as
torch evaluates it (cast, ``(f - mean) / std``, the layers, ``y / max(|y|, 1e-12)``) and the rotation back to
the world axes. ``tests/policies/test_export.py`` checks it against ``act`` for every shipped checkpoint and against
the torch module for every architecture option (world / los features, memory, activations).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from torch import nn

from learngame.policies.features import feature_names
from learngame.policies.mlp import HeadingPolicy
from learngame.policies.packing import info_columns, info_dim

OPSET = 18
"""ONNX opset of the graph (ReduceSumSquare / ReduceL2 take their axes as an input from opset 18)."""
K_ROT = np.array([[1.0, 0.0, 0.0, 1.0], [0.0, -1.0, 1.0, 0.0]])
"""``u @ K_ROT`` = the entries of ``[[u1, -u2], [u2, u1]]``: ``v @ that`` is :func:`~learngame.policies.features.to_frame`."""


class _Graph:
    """A list of ONNX nodes with named constants; :meth:`op` returns its single output's name."""

    def __init__(self) -> None:
        self.nodes: list[Any] = []
        self.inits: list[Any] = []
        self._n = 0

    def _name(self, stem: str) -> str:
        self._n += 1
        return f"{stem}_{self._n}"

    def const(self, value, dtype=np.float64) -> str:
        from onnx import numpy_helper

        name = self._name("c")
        self.inits.append(numpy_helper.from_array(np.asarray(value, dtype=dtype), name))
        return name

    def ints(self, value) -> str:
        return self.const(value, np.int64)

    def op(self, op_type: str, *inputs: str, out: str | None = None, **attrs) -> str:
        from onnx import helper

        name = out or self._name(op_type.lower())
        self.nodes.append(helper.make_node(op_type, list(inputs), [name], name=f"n_{name}", **attrs))
        return name

    def pick(self, src: str, columns: list[int], axis: int = 1) -> str:
        return self.op("Gather", src, self.ints(columns), axis=axis)

    def linear(self, src: str, n_in: int, rows: list[dict[int, float]]) -> str:
        """``src [B, n_in] @ M``: output column ``j`` is ``sum_i rows[j][i] * src[:, i]`` (exact for the
        differences and copies used here: at most two nonzero coefficients of magnitude 1)."""
        m = np.zeros((n_in, len(rows)))
        for j, row in enumerate(rows):
            for i, c in row.items():
                m[i, j] = c
        return self.op("MatMul", src, self.const(m))


def _vectors(g: _Graph, xi: str, n: int, base: list[dict[int, float]], times: list[dict[int, float]],
             t_col: int, r_col: int, with_units: bool) -> dict[str, str]:
    """Stacked 2-vectors ``v_k = base_k + times_k * t`` (``[B, K, 2]``, one ``MatMul`` of ``[xi, xi t]``), their
    norms ``[B, K, 1]``, clearances ``norm - r_o`` and (``with_units``) unit vectors ``v / max(|v|, 1e-12)``."""
    k2 = len(base)
    both = g.op("Concat", xi, g.op("Mul", xi, g.pick(xi, [t_col])), axis=1)
    lin = g.linear(both, 2 * n, [{**b, **{n + i: c for i, c in tm.items()}} for b, tm in zip(base, times)])
    v = g.op("Reshape", lin, g.ints([-1, k2 // 2, 2]))
    sq = g.op("ReduceSumSquare", v, g.ints([2]), keepdims=1)
    nrm = g.op("Sqrt", sq)
    r = g.op("Gather", xi, g.ints([[r_col]]), axis=1)  # [B, 1, 1]
    out = {"v": v, "sq": sq, "nrm": nrm, "r": r, "clr": g.op("Sub", nrm, r)}
    if with_units:
        out["u"] = g.op("Div", v, g.op("Max", nrm, g.const(1e-12)))
    return out


J_PERP = np.array([[0.0, -1.0], [1.0, 0.0]])
"""``v @ J_PERP = (v_2, -v_1)``: with ``e`` a unit vector, ``v . e`` and ``(v @ J_PERP) . e`` are
:func:`~learngame.policies.features.to_frame`'s two components (``v . e`` and ``e_1 v_2 - e_2 v_1``)."""


def _with_perp(g: _Graph, v: str) -> str:
    """``[B, K, 2] -> [B, 2K, 2]``: the vectors, then each one's ``v @ J_PERP``."""
    return g.op("Concat", v, g.op("MatMul", v, g.const(J_PERP)), axis=1)


def _rotate(g: _Graph, vv: str, e: str) -> str:
    """``to_frame`` of the ``K`` vectors of ``vv = _with_perp(v)`` in the frame of ``e [B, 1, 2]``: ``[B, 2K]``
    (first components of the ``K`` vectors, then the second ones): one product and one two-term sum each."""
    return g.op("ReduceSum", g.op("Mul", vv, e), g.ints([2]), keepdims=0)


def _frame_matrix(g: _Graph, e: str) -> str:
    """``e [B, 1, 2] -> [B, 2, 2]`` ``[[e1, -e2], [e2, e1]]`` (columns ``e``, ``perp(e)``): ``v @ R`` is ``to_frame``."""
    return g.op("Reshape", g.op("MatMul", e, g.const(K_ROT)), g.ints([-1, 2, 2]))


def _pursuer(g: _Graph, xi: str, los: bool) -> tuple[str, dict[str, int], str | None]:
    """The pursuer's feature pool and ``name -> column``; returns (pool, index, frame ``e [B, 1, 2]`` or None)."""
    n = info_dim("pursuer")
    c = {k: i for i, k in enumerate(info_columns("pursuer"))}
    xp, xe, w0, rb = ("x_p_1", "x_p_2"), ("x_e_1", "x_e_2"), ("x_w0_1", "x_w0_2"), ("rho_bar_1", "rho_bar_2")
    # rows: dx_w_nom = x_w0 + rho_bar t - x_p, dx_e = x_e - x_p, rho_bar
    base = [{c[w0[j]]: 1.0, c[xp[j]]: -1.0} for j in (0, 1)] + [{c[xe[j]]: 1.0, c[xp[j]]: -1.0} for j in (0, 1)]
    base += [{c[rb[j]]: 1.0} for j in (0, 1)]
    times = [{c[rb[0]]: 1.0}, {c[rb[1]]: 1.0}, {}, {}, {}, {}]
    vec = _vectors(g, xi, n, base, times, c["t"], c["r_o"], with_units=False)
    v, sq, nrm, r = vec["v"], vec["sq"], vec["nrm"], vec["r"]
    # unit vectors: los_e = dx_e / max(dist_e, 1e-12); (cos psi, sin psi) = rho_bar / |rho_bar| (NaN at rest)
    pol3 = g.op("Cast", g.op("Gather", xi, g.ints([[c["polar"]]]), axis=1), to=9)  # bool [B, 1, 1]
    u = g.op("Div", v, g.op("Max", nrm, g.const([[1e-12], [1e-12], [0.0]])))
    e = g.op("Gather", u, g.ints([1]), axis=1)  # [B, 1, 2]
    speed = g.op("Gather", nrm, g.ints([2]), axis=1)  # [B, 1, 1]
    cs = g.op("Where", g.op("Greater", speed, g.const(0.0)), g.op("Gather", u, g.ints([2]), axis=1), g.const([1.0, 0.0]))
    # S_g = 2 t d (Cartesian) or 2 t [d . cs, |rho_bar| (cs x d)] (polar), d = x_p - x_w_nom = -dx_w_nom: the
    # components of -2 t dx_w_nom in the frame of cs (polar) or of the output (Cartesian: los_e, or the world
    # axes), the second times |rho_bar| (polar). So S_gamma comes out in the output frame, as the polar one,
    # being rotation invariant, must.
    frame_s = g.op("Where", pol3, cs, e if los else g.const([1.0, 0.0]))
    vv = _with_perp(g, v)
    rot_e = _rotate(g, vv, e)  # [B, 6]: (dx_w_nom, dx_e, rho_bar) . e, then their perps . e
    d_rot = g.op("Gather", _rotate(g, vv, frame_s), g.ints([[0, 3]]), axis=1)  # [B, 1, 2]
    # g_nom = r_o^2 - |x_p - x_w_nom|^2, gamma = s (1 - s) with s = sigmoid(min(g, 0)) (logistic relevance)
    gn = g.op("Sub", g.op("Mul", r, r), sq)
    s = g.op("Sigmoid", g.op("Min", gn, g.const(0.0)))
    gam = g.op("Mul", s, g.op("Sub", g.const(1.0), s))
    fac = g.op("Add", g.op("Mul", g.op("Where", pol3, speed, g.const(1.0)), g.const([0.0, 1.0])), g.const([1.0, 0.0]))
    coef = g.op("Mul", g.op("Mul", g.op("Gather", xi, g.ints([[c["t"]]]), axis=1), g.const(-2.0)),
                g.op("Gather", gam, g.ints([0]), axis=1))  # -2 t gamma [B, 1, 1]
    S = g.op("Mul", g.op("Mul", d_rot, fac), coef)  # S_gamma [B, 1, 2], output frame
    q4 = g.pick(xi, [c["Q_11"], c["Q_12"], c["Q_21"], c["Q_22"]])
    Q = g.op("Reshape", q4, g.ints([-1, 2, 2]))
    back = None
    if los:  # the Cartesian Q rotates into the frame (R^T Q R); the polar one is rotation invariant
        R = _frame_matrix(g, e)
        back = g.op("Transpose", R, perm=[0, 2, 1])  # R^T: h @ R^T is from_frame
        Q = g.op("Where", pol3, Q, g.op("MatMul", g.op("MatMul", back, Q), R))
    rate = g.op("ReduceSum", g.op("Mul", g.op("MatMul", S, Q), S), g.ints([2]), keepdims=1)  # frame invariant
    mask = g.op("Cast", g.op("Greater", q4, g.const(0.0)), to=11)  # [B, 4]: diag at 0 and 3
    tail = g.op("Concat", S, g.op("Reshape", Q, g.ints([-1, 1, 4])), rate, g.op("Cast", pol3, to=11), axis=2)
    pool = g.op("Concat", g.op("Reshape", g.op("Concat", v, nrm, vec["clr"], gn, u, axis=2), g.ints([-1, 21])),
                rot_e, g.op("Reshape", tail, g.ints([-1, 8])), mask, xi, axis=1)
    # pool: row i (0 dx_w_nom, 1 dx_e, 2 rho_bar) at 7 i: v (0, 1), |v| (2), |v| - r_o (3), r_o^2 - |v|^2 (4),
    # unit (5, 6); 21 + i: v_i . e, 24 + i: perp . e; 27: tail (S, Q row major, rate, polar); 35: mask (4); 39: xi
    row = {"dx_w_nom": 0, "dx_e": 1, "rho_bar": 2}
    idx = {"dist_e": 7 + 2, "clear_w_nom": 3, "g_nom": 4, "los_e_1": 7 + 5, "los_e_2": 7 + 6}
    for k, i in row.items():
        for j in (0, 1):
            idx[f"{k}_{j + 1}"] = 7 * i + j
            idx[f"{k}_los_{j + 1}"] = 21 + 3 * j + i
    for j in (0, 1):
        idx[f"S_gamma_{j + 1}"] = idx[f"S_gamma_los_{j + 1}"] = 27 + j
    for k, o in (("11", 2), ("12", 3), ("22", 5)):
        idx[f"Q_{k}"] = idx[f"Q_los_{k}"] = 27 + o
    idx.update({"risk_rate": 33, "polar": 34, "mask_1": 35, "mask_2": 38})
    for k in ("t", "r_o", "eps", "u_c", "v_c", "dt"):
        idx[k] = 39 + c[k]
    return pool, idx, (e, back) if los else None


def _evader(g: _Graph, xi: str, los: bool) -> tuple[str, dict[str, int], str | None]:
    """The evader's feature pool and ``name -> column`` (see :func:`_pursuer`)."""
    n = info_dim("evader")
    c = {k: i for i, k in enumerate(info_columns("evader"))}

    def pair(k: str) -> tuple[int, int]:
        return c[f"{k}_1"], c[f"{k}_2"]

    xp, xe, w0, rho, rb = pair("x_p"), pair("x_e"), pair("x_w0"), pair("rho"), pair("rho_bar")
    # rows: dx_p = x_p - x_e; x_w - x_e, x_w_nom - x_e, x_w - x_p, x_w_nom - x_p (x_w = x_w0 + rho t); rho; rho_bar
    base = [{xp[j]: 1.0, xe[j]: -1.0} for j in (0, 1)]
    times: list[dict[int, float]] = [{}, {}]
    for vel, pos in ((rho, xe), (rb, xe), (rho, xp), (rb, xp)):
        base += [{w0[j]: 1.0, pos[j]: -1.0} for j in (0, 1)]
        times += [{vel[0]: 1.0}, {vel[1]: 1.0}]
    base += [{rho[j]: 1.0} for j in (0, 1)] + [{rb[j]: 1.0} for j in (0, 1)]
    times += [{}, {}, {}, {}]
    vec = _vectors(g, xi, n, base, times, c["t"], c["r_o"], with_units=True)
    v, nrm, u = vec["v"], vec["nrm"], vec["u"]
    parts = [g.op("Reshape", g.op("Concat", v, nrm, vec["clr"], u, axis=2), g.ints([-1, 42]))]
    e = g.op("Gather", u, g.ints([0]), axis=1) if los else None  # [B, 1, 2]
    if e is not None:
        parts.append(_rotate(g, _with_perp(g, v), e))  # [B, 14]
    at = 42 + (14 if los else 0)
    pool = g.op("Concat", *parts, xi, axis=1)
    # pool: row i at 6 i: v (0, 1), |v| (2), |v| - r_o (3), unit (4, 5); 42 + i: v_i . e, 49 + i: perp . e; xi
    names = ["dx_p", "dx_w", "dx_w_nom", "dpw", "dpw_nom", "rho", "rho_bar"]
    clear = {"dx_w": "clear_w", "dx_w_nom": "clear_w_nom", "dpw": "clear_p_w", "dpw_nom": "clear_p_w_nom"}
    idx = {"dist_p": 2, "los_p_1": 4, "los_p_2": 5}
    for i, k in enumerate(names):
        for j in (0, 1):
            idx[f"{k}_{j + 1}"] = 6 * i + j
            idx[f"{k}_los_{j + 1}"] = 42 + 7 * j + i
        if k in clear:
            idx[clear[k]] = 6 * i + 3
    for k in ("t", "r_o", "eps", "u_c", "v_c", "dt"):
        idx[k] = at + c[k]
    return pool, idx, (e, None) if e is not None else None


def _activation(g: _Graph, h: str, name: str) -> str:
    """torch's hidden activations (:data:`learngame.policies.mlp.ACTIVATIONS`) in float32 ONNX ops."""
    if name == "tanh":
        return g.op("Tanh", h)
    if name == "relu":
        return g.op("Relu", h)
    if name == "elu":
        return g.op("Elu", h, alpha=1.0)
    if name == "silu":
        return g.op("Mul", h, g.op("Sigmoid", h))
    if name == "gelu":  # exact GELU, 0.5 x (1 + erf(x / sqrt 2))
        half = g.op("Mul", h, g.const(0.5, np.float32))
        erf = g.op("Erf", g.op("Div", h, g.const(np.sqrt(2.0), np.float32)))
        return g.op("Mul", half, g.op("Add", erf, g.const(1.0, np.float32)))
    if name == "softplus":  # torch: x above the threshold 20
        return g.op("Where", g.op("Greater", h, g.const(20.0, np.float32)), h, g.op("Softplus", h))
    raise ValueError(f"no ONNX form of the activation {name!r}")


def _features(g: _Graph, net: HeadingPolicy, player: str, x: str) -> tuple[str, str | None]:
    """The network input ``[B, F]`` (float64: :func:`~learngame.policies.features.policy_inputs`) of the packed
    ``x`` and, for a ``los`` policy, its frame: ``(e [B, 1, 2], R^T [B, 2, 2] or None)`` (else None)."""
    net.check_player(player)
    cfg = net.cfg
    n_info = info_dim(player)
    xi = g.op("Slice", x, g.ints([0]), g.ints([n_info]), g.ints([1])) if cfg.memory else x
    pool, idx, frame = (_pursuer if player == "pursuer" else _evader)(g, xi, cfg.features == "los")
    e = frame[0] if frame is not None else None
    f = g.pick(pool, [idx[k] for k in feature_names(player, cfg.features)])
    if cfg.memory:  # learngame.policies.features.memory_features of the previous command (NaN: none)
        prev = g.op("Slice", x, g.ints([n_info]), g.ints([n_info + 2]), g.ints([1]))
        none = g.op("Cast", g.op("ReduceMax", g.op("Cast", g.op("IsNaN", prev), to=11), g.ints([1]), keepdims=1), to=9)
        h = g.op("Where", none, g.const(0.0), prev)
        h = g.op("Div", h, g.op("Max", g.op("ReduceL2", h, g.ints([1]), keepdims=1), g.const(1e-12)))
        if e is not None:
            h = _rotate(g, _with_perp(g, g.op("Unsqueeze", h, g.ints([1]))), e)
        f = g.op("Concat", f, h, g.op("Cast", none, to=11), axis=1)
    return f, frame


def _mlp(g: _Graph, h: str, net: HeadingPolicy) -> str:
    """``net.mlp`` on ``h`` (float32 ``Gemm`` layers, torch's activation between them)."""
    lin = [m for m in net.mlp if isinstance(m, nn.Linear)]
    for i, m in enumerate(lin):
        w = m.weight.detach().cpu().numpy()
        h = g.op("Gemm", h, g.const(w, w.dtype), g.const(m.bias.detach().cpu().numpy(), w.dtype), transB=1)
        if i < len(lin) - 1:
            h = _activation(g, h, net.cfg.activation)
    return h


def _model(g: _Graph, name: str, inputs: list[tuple[str, int, list]], outputs: list[tuple[str, int, list]], doc: str = ""):
    from onnx import helper

    graph = helper.make_graph(g.nodes, name, [helper.make_tensor_value_info(*i) for i in inputs],
                              [helper.make_tensor_value_info(*o) for o in outputs], g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)], doc_string=doc)
    model.ir_version = min(model.ir_version, 10)  # readable by ONNX Runtime releases since 1.20
    return model


def policy_model(net: HeadingPolicy, player: str, doc: str = ""):
    """The ONNX ``ModelProto`` ``info float64 [B, D] -> heading float64 [B, 2]`` of ``net`` for ``player``."""
    from onnx import TensorProto

    g = _Graph()
    f, frame = _features(g, net, player, "info")
    # the network exactly as HeadingPolicy.forward: float cast, (f - mean) / std, the layers, unit projection
    mean = net.obs_mean.detach().cpu().numpy()
    h = g.op("Cast", f, to=TensorProto.FLOAT if mean.dtype == np.float32 else TensorProto.DOUBLE)
    h = g.op("Div", g.op("Sub", h, g.const(mean, mean.dtype)), g.const(net.obs_std.detach().cpu().numpy(), mean.dtype))
    h = _mlp(g, h, net)
    h = g.op("Div", h, g.op("Max", g.op("ReduceL2", h, g.ints([1]), keepdims=1), g.const(1e-12, mean.dtype)))
    h = g.op("Cast", h, to=TensorProto.DOUBLE)
    if frame is not None and frame[1] is not None:  # from_frame: h @ R^T
        h = g.op("Reshape", g.op("MatMul", g.op("Unsqueeze", h, g.ints([1])), frame[1]), g.ints([-1, 2]))
    elif frame is not None:  # from_frame: h_1 e + h_2 perp(e), perp(e) = (-e_2, e_1)
        axes = g.op("Concat", frame[0], g.op("MatMul", frame[0], g.const(-J_PERP)), axis=1)  # [B, 2, 2]: e, perp(e)
        h = g.op("ReduceSum", g.op("Mul", g.op("Unsqueeze", h, g.ints([2])), axes), g.ints([1]), keepdims=0)
    g.op("Identity", h, out="heading")
    dim = info_dim(player, bool(net.cfg.memory))
    return _model(g, f"learngame_{player}_policy", [("info", TensorProto.DOUBLE, ["B", dim])],
                  [("heading", TensorProto.DOUBLE, ["B", 2])], doc)


def features_model(net: HeadingPolicy, player: str):
    """``info float64 [B, D] -> features float64 [B, F]``: the graph's network input alone (for tests against
    :func:`~learngame.policies.features.policy_inputs` and for timing the feature nodes)."""
    from onnx import TensorProto

    g = _Graph()
    f, _ = _features(g, net, player, "info")
    g.op("Identity", f, out="features")
    return _model(g, f"learngame_{player}_features", [("info", TensorProto.DOUBLE, ["B", info_dim(player, bool(net.cfg.memory))])],
                  [("features", TensorProto.DOUBLE, ["B", net.in_dim])])


def mlp_model(net: HeadingPolicy):
    """``f float32 [B, F] -> y float32 [B, 2]``: ``net.mlp`` alone on ready (standardised) features, the floor
    of any ONNX program of this network (``benchmarks/bench_policy.py``)."""
    from onnx import TensorProto

    g = _Graph()
    g.op("Identity", _mlp(g, "f", net), out="y")
    return _model(g, "learngame_mlp", [("f", TensorProto.FLOAT, ["B", net.in_dim])], [("y", TensorProto.FLOAT, ["B", 2])])
