"""Decisions per second of a learned policy vs the RHC expert it imitates, and of its deployment paths (issues 4, 19).

Part 1 (``--batch``): for each player and batch size the learned policy and the expert decide on the same
information sets (scenarios drawn from the default distribution, played forward with the expert so that its
warm starts are used as in closed loop; the first, cold call is reported apart). The learned policy is timed
through ``PolicyStrategy.act`` (TensorDict in, features, network) and through the fast path
(``FastPolicy.decide``: packed information set in, heading out; the numba kernel at small batches).

Part 2 (``--latency``, batch 1, same states as part 1): per-decision time of ``act``, the fast path (tensor and
numpy entry points), ONNX Runtime and TorchScript programs written by ``learngame export``, and the bare MLP
(``nn.Sequential`` on ready features), with the ratio expert / path; and ONNX Runtime's floors with the export's
session options: the bare MLP, the feature nodes alone, an empty graph (the cost of one session run), plus the
``torch.onnx.export`` graph the export used before :mod:`learngame.policies.onnx_graph` (with onnxscript).
Median and p95 with distribution-free 95% intervals, mean with a bootstrap one.

Part 3 (``--throughput``): decisions/s of the fast path (packed information set -> heading) against the bare
MLP on ready features, interleaved in one run, at each batch size (issue 19's target: >= 80%).

Every ratio comes from one run with 95% percentile-bootstrap intervals (scipy.stats.bootstrap) over per-call
times. Prints JSON rows and markdown tables.

    .venv/bin/python benchmarks/bench_policy.py --threads 1 [--batch 1 1024] [--players pursuer evader]
        [--checkpoint-pursuer PATH] [--checkpoint-evader PATH] [--latency] [--throughput 1024 65536]
        [--expert-calls 10] [--out FILE.json]

Without a checkpoint an untrained network of the default architecture (128, 128, tanh) is timed: the
cost of a forward pass does not depend on the weights.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from learngame.game.config import DistributionConfig, ScenarioConfig  # noqa: E402
from learngame.game.info import evader_info, pursuer_info  # noqa: E402
from learngame.game.referee import initial_state, referee_step  # noqa: E402
from learngame.game.scenario import sample_params  # noqa: E402
from learngame.policies import HeadingPolicy, PolicyConfig, PolicyStrategy, feature_dim, load_policy  # noqa: E402
from learngame.policies.fast import FastPolicy  # noqa: E402
from learngame.policies.packing import pack_info  # noqa: E402
from learngame.strategies.base import Flee, PurePursuit  # noqa: E402
from learngame.strategies.registry import make_strategy  # noqa: E402

EXPERT_SPEC = {"pursuer": "rhc", "evader": "deceptive"}
INFO = {"pursuer": pursuer_info, "evader": evader_info}


def _experts_available() -> str | None:
    try:
        make_strategy("pursuer", "rhc")
        make_strategy("evader", "deceptive")
    except (ImportError, AttributeError) as e:
        return f"{type(e).__name__}: {e}"
    return None


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _time_policy(strategy, info, min_time: float, device: torch.device) -> list[float]:
    """Per-call wall times of ``strategy.act(info)`` (after 3 warm-up calls), at least 5 calls and ``min_time`` s."""
    for _ in range(3):
        strategy.act(info)
    _sync(device)
    times: list[float] = []
    while sum(times) < min_time or len(times) < 5:
        t0 = time.perf_counter()
        strategy.act(info)
        _sync(device)
        times.append(time.perf_counter() - t0)
    return times


def _ci(samples: tuple[list[float], ...], stat, seed: int) -> list[float]:
    """95% percentile-bootstrap interval of ``stat`` over independent resamples of each sample."""
    from scipy.stats import bootstrap

    if min(len(x) for x in samples) < 2:
        return [float("nan"), float("nan")]
    res = bootstrap(tuple(np.asarray(x) for x in samples), stat, n_resamples=2000, paired=False,
                    vectorized=False, method="percentile", random_state=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def _quantile_ci(x, q: float) -> list[float]:
    """Distribution-free 95% interval of the ``q``-quantile of i.i.d. samples ``x``: the order statistics at
    the binomial(n, q) 2.5% and 97.5% ranks (instant, where a bootstrap of a quantile of ~1e5 calls is not)."""
    from scipy.stats import binom

    a = np.sort(np.asarray(x))
    n = len(a)
    if n < 2:
        return [float("nan"), float("nan")]
    lo, hi = int(binom.ppf(0.025, n, q)), int(binom.ppf(0.975, n, q))
    return [float(a[max(lo - 1, 0)]), float(a[min(hi, n - 1)])]


def _expert_infos(player: str, B: int, calls: int, seed: int, device: str):
    """Information sets along ``calls`` closed-loop steps (opponent: the cheap baseline) and the timings."""
    params = sample_params(DistributionConfig(), ScenarioConfig(), B, torch.Generator().manual_seed(seed)).to(device)
    state = initial_state(params)
    expert = make_strategy(player, EXPERT_SPEC[player], device=device)
    opponent = Flee() if player == "pursuer" else PurePursuit()
    expert.reset(INFO[player](state, params))
    infos, times = [], []
    for _ in range(calls):
        info = INFO[player](state, params)
        infos.append(info)
        _sync(torch.device(device))
        t0 = time.perf_counter()
        own = expert.act(info)["action"]
        _sync(torch.device(device))
        times.append(time.perf_counter() - t0)
        other = opponent(INFO["evader" if player == "pursuer" else "pursuer"](state, params))
        u, v = (own, other) if player == "pursuer" else (other, own)
        state = referee_step(state, params, u, v)
    return infos, times


def _per_call(fn, min_time: float, device: torch.device, min_calls: int = 5) -> list[float]:
    """Per-call wall times of ``fn()`` (after 3 warm-up calls): at least ``min_calls`` calls and ``min_time`` s."""
    for _ in range(3):
        fn()
    _sync(device)
    times: list[float] = []
    while sum(times) < min_time or len(times) < min_calls:
        t0 = time.perf_counter()
        fn()
        _sync(device)
        times.append(time.perf_counter() - t0)
    return times


def _interleaved(fns: dict, rounds: int, min_time: float, device: torch.device) -> dict[str, list[float]]:
    """Per-call times of several callables, measured in ``rounds`` alternating slices (same machine load)."""
    out: dict[str, list[float]] = {k: [] for k in fns}
    for _ in range(rounds):
        for k, fn in fns.items():
            out[k] += _per_call(fn, min_time / rounds, device, min_calls=2)
    return out


def _programs(ckpt: str | None, tmp: Path) -> dict[str, object]:
    """The exported programs of ``ckpt`` (ONNX Runtime when installed, TorchScript), by label."""
    from learngame.policies.export import export_policy, load_exported

    progs: dict[str, object] = {}
    if ckpt is None:
        return progs
    try:
        import onnxruntime  # noqa: F401

        progs["onnxruntime"] = load_exported(export_policy(ckpt, "onnx", tmp / "p.onnx"), threads=1)
    except ImportError as e:
        print(f"bench_policy: no ONNX Runtime row ({e})", file=sys.stderr)
    progs["torchscript"] = load_exported(export_policy(ckpt, "torchscript", tmp / "p.ts"))
    return progs


def _ort_floors(net, feats: torch.Tensor, player: str, x: torch.Tensor) -> dict[str, object]:
    """ONNX Runtime sessions that bound the exported program from below, with the export's session options:
    the bare MLP on ready float32 features (``learngame.policies.onnx_graph.mlp_model``), the feature nodes
    alone (``features_model``) and an empty graph (one Identity: the per-call cost of a session run)."""
    try:
        import onnxruntime as ort
        from onnx import TensorProto, helper
    except ImportError:
        return {}
    from learngame.policies.export import _ort_session_options
    from learngame.policies.onnx_graph import OPSET, features_model, mlp_model

    empty = helper.make_model(helper.make_graph(
        [helper.make_node("Identity", ["info"], ["y"])], "empty",
        [helper.make_tensor_value_info("info", TensorProto.DOUBLE, ["B", x.shape[1]])],
        [helper.make_tensor_value_info("y", TensorProto.DOUBLE, ["B", x.shape[1]])]),
        opset_imports=[helper.make_opsetid("", OPSET)])
    empty.ir_version = min(empty.ir_version, 10)
    cases = [
        ("bare MLP on ONNX Runtime (ready features)", mlp_model(net), "f", feats.numpy()),
        ("ONNX Runtime, feature nodes only", features_model(net, player), "info", x.numpy()),
        ("ONNX Runtime, empty graph (call overhead)", empty, "info", x.numpy()),
    ]
    traced = _ort_traced(net, player, x)
    if traced is not None:
        cases.append(("ONNX Runtime, torch.onnx.export graph of FusedPolicy (the export before onnx_graph)", traced, "info",
                      x.numpy()))
    out = {}
    for label, model, name, arr in cases:
        sess = ort.InferenceSession(model.SerializeToString(), _ort_session_options(ort, 1), providers=["CPUExecutionProvider"])
        out[label] = (lambda s=sess, n=name, a=arr: s.run(None, {n: a}))
    return out


def _ort_traced(net, player: str, x: torch.Tensor):
    """``torch.onnx.export`` (dynamo) of :class:`FusedPolicy`, the ONNX export up to the hand-built graph: the
    in-run baseline of its latency (None without onnxscript)."""
    try:
        import contextlib
        import io
        import logging

        import onnxscript  # noqa: F401
    except ImportError:
        return None
    from learngame.policies.fast import FusedPolicy

    logging.getLogger("torch.onnx").setLevel(logging.ERROR)
    batch = torch.export.Dim("batch", min=1)
    with contextlib.redirect_stdout(io.StringIO()), torch.no_grad():
        prog = torch.onnx.export(FusedPolicy(net, player).eval(), (x.repeat(3, 1),), dynamo=True, input_names=["info"],
                                 output_names=["heading"], dynamic_shapes={"x": {0: batch}}, optimize=True)
    return prog.model_proto


def _stats(times: list[float]) -> dict[str, float]:
    a = np.asarray(times)
    return {"mean_us": float(a.mean() * 1e6), "median_us": float(np.median(a) * 1e6), "calls": len(a)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1024])
    ap.add_argument("--players", nargs="+", default=["pursuer", "evader"], choices=["pursuer", "evader"])
    ap.add_argument("--checkpoint-pursuer", metavar="PATH")
    ap.add_argument("--checkpoint-evader", metavar="PATH")
    ap.add_argument("--expert-calls", type=int, default=10,
                    help="closed-loop expert decisions timed per batch size (the first is cold: no warm start)")
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds of learned-policy calls per measurement")
    ap.add_argument("--latency", action="store_true",
                    help="batch-1 latency of every deployment path (needs B = 1 in --batch)")
    ap.add_argument("--throughput", type=int, nargs="*", default=[], metavar="B",
                    help="batch sizes of the fast path vs bare MLP throughput comparison (e.g. 1024 65536)")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved slices of the latency/throughput timings")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--threads", type=int, help="torch.set_num_threads (default: torch's choice)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", metavar="FILE", help="also write the rows as a JSON list")
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    why = _experts_available()
    if why is not None:
        print(f"bench_policy: the RHC experts (learngame.experts: pursuer 'rhc', evader 'deceptive') are not "
              f"available, nothing to compare against ({why})", file=sys.stderr)
        return 2
    if args.latency and 1 not in args.batch:
        ap.error("--latency needs batch 1 in --batch (it uses the same states as the expert)")
    device = torch.device(args.device)
    rows, lat_rows, thr_rows = [], [], []
    import tempfile

    tmp = Path(tempfile.mkdtemp(prefix="bench_policy_"))
    for player in args.players:
        ckpt = getattr(args, f"checkpoint_{player}")
        if ckpt:
            policy = load_policy(ckpt, device=device, player=player)
        else:
            torch.manual_seed(args.seed)
            policy = PolicyStrategy(HeadingPolicy(feature_dim(player), PolicyConfig()).to(device).eval(), player)
        fast = FastPolicy(policy.net, player, policy.header)
        label = ckpt or "untrained (128, 128) tanh"
        for B in args.batch:
            infos, ex_times = _expert_infos(player, B, args.expert_calls, args.seed, args.device)
            info = infos[-1]
            x = pack_info(player, info)
            pol_times = _time_policy(policy, info, args.min_time, device)
            fast_times = _per_call(lambda x=x, f=fast: f.decide(x), args.min_time, device)
            pol_s, pol_calls = sum(pol_times) / len(pol_times), len(pol_times)
            fast_s = float(np.mean(fast_times))
            # the first call plans from scratch (t = 0 fans, no warm start); the later ones are closed-loop
            warm = ex_times[1:] or ex_times
            ex_s = sum(warm) / len(warm)
            rate = _ci((warm,), lambda x, B=B: B / np.mean(x), args.seed)
            ratio_ci = _ci((warm, pol_times), lambda x, y: np.mean(x) / np.mean(y), args.seed)
            fast_ci = _ci((warm, fast_times), lambda x, y: np.mean(x) / np.mean(y), args.seed)
            row = {
                "player": player, "expert": EXPERT_SPEC[player], "policy": label,
                "batch": B, "device": str(device), "threads": torch.get_num_threads(),
                "expert_s_per_call": ex_s, "expert_first_call_s": ex_times[0], "expert_calls": len(ex_times),
                "expert_decisions_per_s": B / ex_s, "expert_decisions_per_s_ci95": rate,
                "expert_first_call_decisions_per_s": B / ex_times[0],
                "policy_s_per_call": pol_s, "policy_calls": pol_calls, "policy_decisions_per_s": B / pol_s,
                "ratio": ex_s / pol_s, "ratio_ci95": ratio_ci, "ratio_first_call": ex_times[0] / pol_s,
                "fast_s_per_call": fast_s, "fast_decisions_per_s": B / fast_s,
                "fast_ratio": ex_s / fast_s, "fast_ratio_ci95": fast_ci,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
            if args.latency and B == 1:
                lat_rows.append(_latency(player, label, policy, fast, info, x, warm, _programs(ckpt, tmp / player),
                                         args, device))
                print(json.dumps(lat_rows[-1]), flush=True)
        for B in args.throughput:
            thr_rows.append(_throughput(player, label, policy, fast, B, args, device))
            print(json.dumps(thr_rows[-1]), flush=True)
    print("\n| player | expert | batch | expert dec/s (closed loop) | expert dec/s (first, cold) | act dec/s "
          "| ratio act (closed loop) | fast path dec/s | ratio fast path (closed loop) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        lo, hi = r["expert_decisions_per_s_ci95"]
        rlo, rhi = r["ratio_ci95"]
        flo, fhi = r["fast_ratio_ci95"]
        print(f"| {r['player']} | {r['expert']} | {r['batch']} | {r['expert_decisions_per_s']:.3g} [{lo:.3g}, {hi:.3g}] | "
              f"{r['expert_first_call_decisions_per_s']:.3g} | {r['policy_decisions_per_s']:.3g} | "
              f"{r['ratio']:.3g}x [{rlo:.3g}, {rhi:.3g}] | {r['fast_decisions_per_s']:.3g} | "
              f"{r['fast_ratio']:.3g}x [{flo:.3g}, {fhi:.3g}] |")
    if lat_rows:
        print("\n| player | path | us per decision, median [95% CI] | p95 [95% CI] | mean [95% CI] | expert / path |")
        print("|---|---|---:|---:|---:|---:|")
        for r in lat_rows:
            for k, v in r["paths"].items():
                ratio = v.get("expert_ratio")
                rtxt = f"{ratio:.3g}x [{v['expert_ratio_ci95'][0]:.3g}, {v['expert_ratio_ci95'][1]:.3g}]" if ratio else "-"
                (ml, mh), (pl, ph), (al, ah) = v["median_us_ci95"], v["p95_us_ci95"], v["mean_us_ci95"]
                print(f"| {r['player']} | {k} | {v['median_us']:.1f} [{ml:.1f}, {mh:.1f}] | {v['p95_us']:.1f} [{pl:.1f}, {ph:.1f}] "
                      f"| {v['mean_us']:.1f} [{al:.1f}, {ah:.1f}] | {rtxt} |")
    if thr_rows:
        print("\n| player | batch | fast path dec/s | bare MLP dec/s | fast / MLP [95% CI] |")
        print("|---|---:|---:|---:|---:|")
        for r in thr_rows:
            lo, hi = r["ratio_ci95"]
            print(f"| {r['player']} | {r['batch']} | {r['fast_decisions_per_s']:.3g} | {r['mlp_decisions_per_s']:.3g} | "
                  f"{r['ratio']:.3f} [{lo:.3f}, {hi:.3f}] |")
    if args.out:
        Path(args.out).write_text(json.dumps({"expert": rows, "latency": lat_rows, "throughput": thr_rows}, indent=2) + "\n")
    return 0


def _latency(player, label, policy, fast, info, x, warm, programs, args, device) -> dict:
    """Batch-1 per-decision times of every path on the same information set, interleaved, vs the expert."""
    feats = policy.features(info).to(torch.float32)
    xn = x.numpy()
    fns = {
        "act (PolicyStrategy, TensorDict)": lambda: policy.act(info),
        "fast path (FastPolicy.decide, tensor)": lambda: fast.decide(x),
        "fast path (decide_numpy)": lambda: fast.decide_numpy(xn),
        "bare MLP (nn.Sequential, ready features)": lambda: policy.net.mlp(feats),
    }
    for name, prog in programs.items():
        fns[f"{name} (exported file, ExportedPolicy.decide)"] = (lambda p=prog: p.decide(x))
    if "onnxruntime" in programs:
        sess = programs["onnxruntime"].session
        fns["onnxruntime (exported file, session.run on numpy)"] = lambda: sess.run(None, {"info": xn})
        fns.update(_ort_floors(policy.net, ((feats - policy.net.obs_mean) / policy.net.obs_std), player, x))
    with torch.inference_mode():
        times = _interleaved(fns, args.rounds, args.min_time * len(fns), device)
    paths = {}
    for k, t in times.items():
        v = _stats(t)
        v["mean_us_ci95"] = [c * 1e6 for c in _ci((t,), np.mean, args.seed)]
        v["median_us_ci95"] = [c * 1e6 for c in _quantile_ci(t, 0.5)]
        v["p95_us"] = float(np.percentile(t, 95) * 1e6)
        v["p95_us_ci95"] = [c * 1e6 for c in _quantile_ci(t, 0.95)]
        if "bare MLP" not in k and "ONNX Runtime," not in k:
            v["expert_ratio"] = float(np.mean(warm) / np.mean(t))
            v["expert_ratio_ci95"] = _ci((warm, t), lambda a, b: np.mean(a) / np.mean(b), args.seed)
        paths[k] = v
    return {"kind": "latency", "player": player, "policy": label, "batch": 1, "threads": torch.get_num_threads(),
            "expert": EXPERT_SPEC[player], "expert_us_per_call": float(np.mean(warm) * 1e6), "paths": paths}


def _throughput(player, label, policy, fast, B, args, device) -> dict:
    """Fast path (packed info -> heading, torch module) vs the bare MLP on ready features, same states."""
    params = sample_params(DistributionConfig(), ScenarioConfig(), B, torch.Generator().manual_seed(args.seed)).to(device)
    state = initial_state(params)
    for _ in range(3):
        state = referee_step(state, params, PurePursuit()(pursuer_info(state, params)), Flee()(evader_info(state, params)))
    info = INFO[player](state, params)
    x = pack_info(player, info)
    feats = policy.features(info).to(torch.float32)
    net = policy.net
    with torch.inference_mode():
        times = _interleaved({"fast": lambda: fast.decide(x), "mlp": lambda: net.mlp(feats)}, args.rounds,
                             2 * args.min_time, device)
    f, m = times["fast"], times["mlp"]
    return {"kind": "throughput", "player": player, "policy": label, "batch": B, "threads": torch.get_num_threads(),
            "fast_decisions_per_s": B / float(np.mean(f)), "mlp_decisions_per_s": B / float(np.mean(m)),
            "fast_calls": len(f), "mlp_calls": len(m), "ratio": float(np.mean(m) / np.mean(f)),
            "ratio_ci95": _ci((m, f), lambda a, b: np.mean(a) / np.mean(b), args.seed)}


if __name__ == "__main__":
    sys.exit(main())
