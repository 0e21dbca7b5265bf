"""Decisions per second of a learned policy vs the RHC expert it imitates, same run, same states (issue 4).

For each player and batch size the two strategies decide on the same information sets (scenarios drawn
from the default distribution, played forward with the expert so that its warm starts are used as in
closed loop; the first, cold call is reported apart); the learned policy's time includes building its
features from the information set.
Prints one JSON row per measurement and a markdown table with the ratio (target >= 1e4 x).

    .venv/bin/python benchmarks/bench_policy.py [--batch 1 1024] [--players pursuer evader]
        [--checkpoint-pursuer PATH] [--checkpoint-evader PATH] [--expert-calls 2] [--out FILE.json]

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

from learngame.config import DistributionConfig, ScenarioConfig  # noqa: E402
from learngame.game.referee import initial_state, referee_step  # noqa: E402
from learngame.info import evader_info, pursuer_info  # noqa: E402
from learngame.policies import HeadingPolicy, PolicyConfig, PolicyStrategy, feature_dim, load_policy  # noqa: E402
from learngame.scenario import sample_params  # noqa: E402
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 1024])
    ap.add_argument("--players", nargs="+", default=["pursuer", "evader"], choices=["pursuer", "evader"])
    ap.add_argument("--checkpoint-pursuer", metavar="PATH")
    ap.add_argument("--checkpoint-evader", metavar="PATH")
    ap.add_argument("--expert-calls", type=int, default=10,
                    help="closed-loop expert decisions timed per batch size (the first is cold: no warm start)")
    ap.add_argument("--min-time", type=float, default=1.0, help="seconds of learned-policy calls per measurement")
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
    device = torch.device(args.device)
    rows = []
    for player in args.players:
        ckpt = getattr(args, f"checkpoint_{player}")
        if ckpt:
            policy = load_policy(ckpt, device=device, player=player)
        else:
            torch.manual_seed(args.seed)
            policy = PolicyStrategy(HeadingPolicy(feature_dim(player), PolicyConfig()).to(device).eval(), player)
        for B in args.batch:
            infos, ex_times = _expert_infos(player, B, args.expert_calls, args.seed, args.device)
            pol_times = _time_policy(policy, infos[-1], args.min_time, device)
            pol_s, pol_calls = sum(pol_times) / len(pol_times), len(pol_times)
            # the first call plans from scratch (t = 0 fans, no warm start); the later ones are closed-loop
            warm = ex_times[1:] or ex_times
            ex_s = sum(warm) / len(warm)
            rate = _ci((warm,), lambda x, B=B: B / np.mean(x), args.seed)
            ratio_ci = _ci((warm, pol_times), lambda x, y: np.mean(x) / np.mean(y), args.seed)
            row = {
                "player": player, "expert": EXPERT_SPEC[player], "policy": ckpt or "untrained (128, 128) tanh",
                "batch": B, "device": str(device), "threads": torch.get_num_threads(),
                "expert_s_per_call": ex_s, "expert_first_call_s": ex_times[0], "expert_calls": len(ex_times),
                "expert_decisions_per_s": B / ex_s, "expert_decisions_per_s_ci95": rate,
                "expert_first_call_decisions_per_s": B / ex_times[0],
                "policy_s_per_call": pol_s, "policy_calls": pol_calls, "policy_decisions_per_s": B / pol_s,
                "ratio": ex_s / pol_s, "ratio_ci95": ratio_ci, "ratio_first_call": ex_times[0] / pol_s,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    print("\n| player | expert | batch | expert dec/s (closed loop) | expert dec/s (first, cold) | policy dec/s "
          "| ratio (closed loop) | ratio (cold) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        lo, hi = r["expert_decisions_per_s_ci95"]
        rlo, rhi = r["ratio_ci95"]
        print(f"| {r['player']} | {r['expert']} | {r['batch']} | {r['expert_decisions_per_s']:.3g} [{lo:.3g}, {hi:.3g}] | "
              f"{r['expert_first_call_decisions_per_s']:.3g} | {r['policy_decisions_per_s']:.3g} | "
              f"{r['ratio']:.3g}x [{rlo:.3g}, {rhi:.3g}] | {r['ratio_first_call']:.3g}x |")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
