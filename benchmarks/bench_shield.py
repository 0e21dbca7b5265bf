"""Latency the safety shield adds to a learned policy, against the RHC expert it would replace (issue 20).

Per player (pursuer: a learned P_r policy vs the ``rhc`` expert; evader: a learned E_d policy vs the
``deceptive`` expert), every strategy plays the same scenarios in closed loop against the cheap baseline
(flee / pure pursuit) through :func:`learngame.rollout.rollout`, which times every call (as the evaluation
harness does). Batch 1: ``--scenarios`` games of up to ``--decisions`` steps each, strategies interleaved per
scenario; the expert's first (cold) call of a game is left out. Batched: one rollout of ``--batch`` games.

- ``shield added``: per call, the shielded policy's time minus its wrapped policy's own time in that call
  (the wrapped policy is timed inside the shield), split into calls where it intervened (projection or
  max-min) and calls where it let the proposal through;
- ``peer``: the same projection (nearest heading subject to the ``L`` clearance constraints) solved by SciPy
  SLSQP with numpy callbacks from the proposal and 7 more starts, on the states where the shield intervened;
  its agreement with the closed form is reported.

Ratios are of medians, with 95% percentile-bootstrap intervals over the calls (scipy.stats.bootstrap).
Prints one JSON row per measurement and a markdown table.

    python benchmarks/bench_shield.py [--scenarios 16] [--decisions 40] [--batch 1024] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from learngame.game.config import DistributionConfig, ScenarioConfig  # noqa: E402
from learngame.game.scenario import sample_params  # noqa: E402
from learngame.rollout import Record, Timed, rollout  # noqa: E402
from learngame.shield.geometry import lookahead_model, project_heading, unit  # noqa: E402
from learngame.shield.strategy import ShieldedStrategy, ShieldSettings  # noqa: E402
from learngame.strategies.base import Flee, PurePursuit, Strategy  # noqa: E402
from learngame.strategies.registry import make_strategy  # noqa: E402

PLAYERS = {
    "pursuer": {"checkpoint": "checkpoints/pursuer_risk_dagger.pt", "expert": "rhc", "opponent": Flee},
    "evader": {"checkpoint": "checkpoints/evader_ed_dagger.pt", "expert": "deceptive", "opponent": PurePursuit},
}


def _ci(samples: tuple[np.ndarray, ...], stat, seed: int) -> list[float]:
    from scipy.stats import bootstrap

    if min(len(x) for x in samples) < 2:
        return [float("nan"), float("nan")]
    res = bootstrap(samples, stat, n_resamples=2000, paired=False, vectorized=False, method="percentile",
                    random_state=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def _stats(x: np.ndarray) -> dict[str, float]:
    return {"n": int(x.size), "median_us": float(np.median(x) * 1e6) if x.size else float("nan"),
            "p95_us": float(np.quantile(x, 0.95) * 1e6) if x.size else float("nan")}


def _shielded(player: str, ckpt: str, backend: str, margin: float, lookahead: int) -> tuple[ShieldedStrategy, Timed]:
    inner = Timed(make_strategy(player, f"checkpoint:{ckpt}"))
    s = ShieldedStrategy(player, inner, ShieldSettings(lookahead=lookahead, margin=margin, backend=backend))
    s.spec = f"shielded:checkpoint:{ckpt}"
    return s, inner


def _play(player: str, strat: Strategy, opponent: Strategy, params, steps: int, record: bool = False):
    p, e = (strat, opponent) if player == "pursuer" else (opponent, strat)
    rec = Record(info=(player,), outputs=(player,)) if record else None
    return rollout(params, p, e, steps=steps, record=rec)


def _peer_projection(look, proposal: torch.Tensor, margin: float) -> tuple[list[float], list[float]]:
    """SLSQP (numpy callbacks) on ``min 1 - cos(theta - theta_0)`` s.t. ``|x_i(theta) - w_i| >= r_o + margin``;
    per row: seconds and the angle between its answer and the closed form's."""
    from scipy.optimize import minimize

    h_cf, _, _ = project_heading(look, proposal, margin)
    secs, gaps = [], []
    for b in range(proposal.shape[0]):
        x, w = look.x[b].numpy(), look.w[b].numpy()
        s = (look.speed[b] * look.tau[b]).numpy()
        R = float(look.r_o[b]) + margin
        th0 = math.atan2(float(proposal[b, 1]), float(proposal[b, 0]))

        def cons(v, x=x, w=w, s=s, R=R):
            h = np.array([np.cos(v[0]), np.sin(v[0])])
            d = x[None] + s[:, None] * h[None] - w
            return (d * d).sum(-1) - R * R

        t0 = time.perf_counter()
        best = None
        for k in range(8):
            start = th0 + (0.0 if k == 0 else (-1) ** k * math.pi * ((k + 1) // 2) / 4)
            res = minimize(lambda v, th0=th0: 1.0 - math.cos(v[0] - th0), [start], method="SLSQP",
                           constraints=[{"type": "ineq", "fun": cons}], options={"ftol": 1e-12, "maxiter": 200})
            if res.success and cons(res.x).min() >= -1e-9 and (best is None or res.fun < best.fun):
                best = res
        secs.append(time.perf_counter() - t0)
        if best is not None:
            h = np.array([math.cos(best.x[0]), math.sin(best.x[0])])
            gaps.append(float(np.arccos(np.clip(h @ h_cf[b].numpy(), -1, 1))))
        else:
            gaps.append(float("nan"))
    return secs, gaps


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", nargs="+", default=list(PLAYERS), choices=list(PLAYERS))
    ap.add_argument("--scenarios", type=int, default=16, help="batch-1 games per strategy")
    ap.add_argument("--decisions", type=int, default=40, help="steps per batch-1 game")
    ap.add_argument("--batch", type=int, default=1024, help="games in the batched rollout (0: skip)")
    ap.add_argument("--margin", type=float, default=0.02)
    ap.add_argument("--lookahead", type=int, default=10)
    ap.add_argument("--peer-states", type=int, default=40, help="intervened states solved by the SLSQP peer")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", metavar="FILE", help="also write the rows as a JSON list")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    rows = []
    for player in args.players:
        cfg = PLAYERS[player]
        ckpt, expert_spec = cfg["checkpoint"], cfg["expert"]
        params = sample_params(DistributionConfig(), ScenarioConfig(t_max=12.0), args.scenarios,
                               torch.Generator().manual_seed(args.seed), dtype=torch.float64)
        lat = {k: [] for k in ("expert", "policy", "shielded", "shielded_torch")}
        added, added_torch, inter = [], [], []
        states = []
        for sc in range(args.scenarios):  # interleaved: every strategy plays scenario sc before the next one
            p1 = params[sc:sc + 1]
            ex = make_strategy(player, expert_spec)
            lat["expert"] += _play(player, ex, cfg["opponent"](), p1, args.decisions).latency[player].seconds[1:]
            pol = make_strategy(player, f"checkpoint:{ckpt}")
            lat["policy"] += _play(player, pol, cfg["opponent"](), p1, args.decisions).latency[player].seconds
            for backend, key, sink in (("auto", "shielded", added), ("torch", "shielded_torch", added_torch)):
                s, inner = _shielded(player, ckpt, backend, args.margin, args.lookahead)
                res = _play(player, s, cfg["opponent"](), p1, args.decisions, record=backend == "auto")
                tot = np.asarray(res.latency[player].seconds)
                lat[key] += tot.tolist()
                sink += (tot - np.asarray(inner.latency.seconds)).tolist()
                if backend == "auto":
                    iv = res.decisions[player, "out", "intervened"].numpy()
                    inter += iv.tolist()
                    if iv.any():
                        states.append((res.decisions[player, "info"][torch.from_numpy(iv)],
                                       res.decisions[player, "out", "proposal"][torch.from_numpy(iv)]))
        arr = {k: np.asarray(v) for k, v in lat.items()}
        add, add_t, iv = np.asarray(added), np.asarray(added_torch), np.asarray(inter, dtype=bool)
        ex = arr["expert"]
        med = lambda x: float(np.median(x))  # noqa: E731
        row = {
            "player": player, "batch": 1, "policy": ckpt, "margin": args.margin,
            "lookahead": args.lookahead, "load": load, "threads": torch.get_num_threads(),
            "expert": {**_stats(ex), "spec": expert_spec}, "policy_alone": _stats(arr["policy"]),
            "shielded_total": _stats(arr["shielded"]), "shielded_total_torch": _stats(arr["shielded_torch"]),
            "shield_added": _stats(add), "shield_added_intervened": _stats(add[iv]),
            "shield_added_passed": _stats(add[~iv]), "shield_added_torch": _stats(add_t),
            "intervention_rate": float(iv.mean()),
            "ratio_expert_over_added": med(ex) / med(add),
            "ratio_expert_over_added_ci95": _ci((ex, add), lambda a, b: np.median(a) / np.median(b), args.seed),
            "ratio_expert_over_added_intervened": med(ex) / med(add[iv]) if iv.any() else float("nan"),
            "ratio_expert_over_added_intervened_ci95": _ci((ex, add[iv]), lambda a, b: np.median(a) / np.median(b),
                                                           args.seed) if iv.sum() > 1 else [float("nan")] * 2,
            "ratio_expert_over_shielded_total": med(ex) / med(arr["shielded"]),
            "ratio_expert_over_shielded_total_ci95": _ci((ex, arr["shielded"]),
                                                         lambda a, b: np.median(a) / np.median(b), args.seed),
        }
        if states and args.peer_states > 0:
            info = torch.cat([s[0] for s in states])[: args.peer_states]
            prop = torch.cat([s[1] for s in states])[: args.peer_states]
            look = lookahead_model(player, info, args.lookahead)
            secs, gaps = _peer_projection(look, unit(prop), args.margin)
            secs, gaps = np.asarray(secs), np.asarray(gaps)
            row["peer_slsqp"] = {**_stats(secs), "agree_1e-6_rad": float(np.mean(gaps < 1e-6)),
                                 "max_gap_rad": float(np.nanmax(gaps)), "failed": int(np.isnan(gaps).sum())}
            row["ratio_peer_over_added_intervened"] = med(secs) / med(add[iv])
            row["ratio_peer_over_added_intervened_ci95"] = _ci((secs, add[iv]), lambda a, b: np.median(a) / np.median(b),
                                                               args.seed)
        rows.append(row)
        print(json.dumps(row), flush=True)
        if args.batch > 0:
            pb = sample_params(DistributionConfig(), ScenarioConfig(t_max=12.0), args.batch,
                               torch.Generator().manual_seed(args.seed + 1), dtype=torch.float64)
            brow = {"player": player, "batch": args.batch, "load": " / ".join(f"{x:.1f}" for x in os.getloadavg())}
            summ = _play(player, make_strategy(player, f"checkpoint:{ckpt}"), cfg["opponent"](), pb,
                         args.decisions).latency[player].summary()
            brow["policy"] = {"decision_us_median": summ["decision_s_median"] * 1e6,
                              "decision_us_p95": summ["decision_s_p95"] * 1e6, "calls": summ["calls"]}
            for name, backend in (("shielded", "auto"), ("shielded_torch", "torch")):
                s, inner = _shielded(player, ckpt, backend, args.margin, args.lookahead)
                lat = _play(player, s, cfg["opponent"](), pb, args.decisions).latency[player]
                n = np.asarray(lat.rows, dtype=float)
                tot, own = np.asarray(lat.seconds) / n, (np.asarray(lat.seconds) - np.asarray(inner.latency.seconds)) / n
                brow[name] = {"decision_us_median": float(np.median(tot) * 1e6),
                              "decision_us_p95": float(np.quantile(tot, 0.95) * 1e6), "calls": int(n.size),
                              "added_us_median": float(np.median(own) * 1e6),
                              "added_us_p95": float(np.quantile(own, 0.95) * 1e6)}
            brow["shield_added_per_decision_us"] = brow["shielded"]["added_us_median"]
            rows.append(brow)
            print(json.dumps(brow), flush=True)
    print("\n| player | batch-1 expert median / p95 (us) | policy | shielded policy | shield added (all / intervened / passed) "
          "| expert / shield added | expert / shield added (intervened) | expert / shielded policy | SLSQP peer (intervened) |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["batch"] != 1:
            continue
        f = lambda d: f"{d['median_us']:.0f} / {d['p95_us']:.0f}"  # noqa: E731
        ci = lambda k, r=r: "[{:.3g}, {:.3g}]".format(*r[k])  # noqa: E731
        peer = (f"{r['peer_slsqp']['median_us']:.0f} us, {r['ratio_peer_over_added_intervened']:.3g}x "
                f"{ci('ratio_peer_over_added_intervened_ci95')} slower, agrees {r['peer_slsqp']['agree_1e-6_rad']:.0%}"
                if "peer_slsqp" in r else "n/a")
        print(f"| {r['player']} | {f(r['expert'])} | {f(r['policy_alone'])} | {f(r['shielded_total'])} | "
              f"{r['shield_added']['median_us']:.0f} / {r['shield_added_intervened']['median_us']:.0f} / "
              f"{r['shield_added_passed']['median_us']:.0f} | {r['ratio_expert_over_added']:.3g}x "
              f"{ci('ratio_expert_over_added_ci95')} | {r['ratio_expert_over_added_intervened']:.3g}x "
              f"{ci('ratio_expert_over_added_intervened_ci95')} | {r['ratio_expert_over_shielded_total']:.3g}x "
              f"{ci('ratio_expert_over_shielded_total_ci95')} | {peer} |")
    batched = [r for r in rows if r["batch"] != 1]
    if batched:
        print("\n| player | batch | policy us/decision | shielded policy (numba / torch) | shield added us/decision "
              "median / p95 (numba) | (torch) |")
        print("|---|---|---|---|---|---|")
        for r in batched:
            sn, st = r["shielded"], r["shielded_torch"]
            print(f"| {r['player']} | {r['batch']} | {r['policy']['decision_us_median']:.3g} | "
                  f"{sn['decision_us_median']:.3g} / {st['decision_us_median']:.3g} | "
                  f"{sn['added_us_median']:.3g} / {sn['added_us_p95']:.3g} | "
                  f"{st['added_us_median']:.3g} / {st['added_us_p95']:.3g} |")
    if args.out:
        Path(args.out).write_text(json.dumps(rows, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
