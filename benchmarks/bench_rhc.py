"""Decisions per second of the batched torch RHC experts vs SciPy SLSQP on the same instances.

Games: P_r (Pursuer_Game of Algorithm 1 with the RCS risk, Gauss-Seidel) and E_d (deceptive evader,
one optimisation). For every batch size B the torch solver makes B cold-start decisions at once
(B = 1: several decisions one after another); SLSQP makes decisions one by one on the first
``--slsqp`` instances of the same set (per-decision time extrapolated to decisions/s). The objective
gap compares, on those instances, the deciding player's exact objective at the torch plan with
SLSQP's (positive = torch worse; relative to max(|SLSQP|, 0.1)).

Also (``--inner``): on ``--inner`` random single optimisations per game (P_o, P_r Cartesian, P_r polar,
E_o, E_d) the share where torch is within 1e-3 of SLSQP's best-of-starts or better, and the largest
constraint violation. Prints one JSON row per measurement and a markdown table at the end.

    python benchmarks/bench_rhc.py --quick
    python benchmarks/bench_rhc.py --threads 1 --inner 200
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time

import numpy as np
import torch

from learngame.experts.gauss_seidel import (
    GSOptions,
    inner_problem_starts,
    solve_deceptive,
    solve_game,
)
from learngame.experts.slsqp import (
    GAMES,
    random_info,
    random_inner_problems,
    reference_starts,
    slsqp_deceptive,
    slsqp_game,
    slsqp_solve,
)
from learngame.experts.solver import solve_multistart
from learngame.experts.strategies import DeceptiveSettings, RHCSettings


def _gap(ours: np.ndarray, ref: np.ndarray, minimise: bool) -> np.ndarray:
    s = 1.0 if minimise else -1.0
    return s * (ours - ref) / np.maximum(np.abs(ref), 0.1)


def _stats(g: np.ndarray) -> dict:
    return {
        "gap_median": float(np.median(g)),
        "gap_max": float(g.max()),
        "frac_within_1e-3": float((g <= 1e-3).mean()),
        "frac_better": float((g < -1e-6).mean()),
    }


def torch_decisions(game: str, info, opts: GSOptions, reps: int = 1):
    """(seconds per call, solution) of B decisions at once."""
    fn = (lambda: solve_game(info, opts, "pursuer")) if game == "P_r" else (lambda: solve_deceptive(info, opts, 0.0, 1.0))
    best, sol = float("inf"), None
    for _ in range(reps):
        t0 = time.perf_counter()
        sol = fn()
        best = min(best, time.perf_counter() - t0)
    return best, sol


def bench_speed(game: str, sizes: list[int], n_slsqp: int, opts: GSOptions, seed: int) -> list[dict]:
    gname = "P_r_cartesian" if game == "P_r" else "E_o"
    info = random_info(gname, max(sizes + [n_slsqp]), seed=seed)
    # SLSQP, decision by decision, on the first n_slsqp instances
    sub = info[:n_slsqp]
    t0 = time.perf_counter()
    if game == "P_r":
        ref = slsqp_game(sub, opts, "pursuer")
        from learngame.experts.gauss_seidel import _finish

        B = n_slsqp
        th_p = torch.as_tensor(ref["theta_p"])
        th_e = torch.as_tensor(ref["theta_e"])
        ones = torch.ones(B, dtype=torch.bool)
        ref_sol = _finish(sub, opts, "pursuer", th_p, th_e, ones, torch.as_tensor(ref["sweeps"]), ones, ones)
        ref_obj = ref_sol.objective.numpy()
        ref_sweeps = float(np.mean(ref["sweeps"]))
    else:
        ref = slsqp_deceptive(sub, opts, 0.0, 1.0)
        ref_obj = ref.objective
        ref_sweeps = 1.0
    t_slsqp = (time.perf_counter() - t0) / n_slsqp
    rows = []
    for B in sizes:
        if B == 1:
            k = min(n_slsqp, 10)
            times, objs = [], []
            for b in range(k):
                dt_, sol = torch_decisions(game, info[b : b + 1], opts)
                times.append(dt_)
                objs.append(float(sol.objective[0]))
            per = float(np.mean(times))
            ours = np.array(objs)
            sweeps = float("nan")
            conv = float("nan")
            feas = float("nan")
            g = _gap(ours, ref_obj[:k], game != "E_d" and game == "P_r")
        else:
            dt_, sol = torch_decisions(game, info[:B], opts)
            per = dt_ / B
            m = min(B, n_slsqp)
            ours = sol.objective[:m].numpy()
            g = _gap(ours, ref_obj[:m], game == "P_r")
            sweeps = float(sol.sweeps.double().mean())
            conv = float(sol.converged.double().mean())
            feas = float(sol.feasible.double().mean())
        row = {
            "game": game, "B": B, "torch_decisions_per_s": 1.0 / per, "slsqp_decisions_per_s": 1.0 / t_slsqp,
            "ratio": t_slsqp / per, "slsqp_instances": n_slsqp, "torch_sweeps_mean": sweeps,
            "slsqp_sweeps_mean": ref_sweeps, "converged": conv, "feasible": feas, **_stats(g),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def bench_inner(M: int, N: int, seed: int, n_random: int) -> list[dict]:
    rows = []
    for game in GAMES:
        prob, base = random_inner_problems(game, M, N=N, seed=seed)
        spread = math.pi / 2 if game.startswith("P") else 2 * math.pi / 3
        # the experts' own cold starts (their default counts)
        starts = inner_problem_starts(prob, base, (DeceptiveSettings() if game == "E_d" else RHCSettings()).n_starts)
        t0 = time.perf_counter()
        res, feas = solve_multistart(prob, starts)
        t_torch = time.perf_counter() - t0
        ours = prob.objective(res.theta).numpy()
        t0 = time.perf_counter()
        ref = slsqp_solve(prob, reference_starts(base, N, 5, spread, n_random, seed=seed + 7))
        t_ref = time.perf_counter() - t0
        g = _gap(ours, ref.objective, game.startswith("P"))
        row = {
            "inner_game": game, "instances": M, "torch_s": t_torch, "slsqp_s": t_ref,
            "torch_max_violation": float(res.violation.max()), "torch_feasible": float(feas.double().mean()),
            "slsqp_feasible": float(ref.feasible.mean()), "slsqp_max_violation": float(ref.violation.max()), **_stats(g),
        }
        print(json.dumps(row), flush=True)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="small sizes and samples (a smoke run)")
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--sizes", type=int, nargs="*", default=None)
    ap.add_argument("--slsqp", type=int, default=None, help="instances solved by SLSQP per game")
    ap.add_argument("--inner", type=int, default=None, help="random single optimisations per game (0 = skip)")
    ap.add_argument("--N", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    sizes = args.sizes or ([1, 64] if args.quick else [1, 64, 1024, 8192])
    n_slsqp = args.slsqp or (4 if args.quick else 20)
    n_inner = args.inner if args.inner is not None else (10 if args.quick else 200)
    opts = GSOptions(N=args.N)
    meta = {"machine": platform.processor() or platform.machine(), "torch": torch.__version__,
            "threads": torch.get_num_threads(), "N": args.N, "cpu_count": __import__("os").cpu_count()}
    print(json.dumps({"meta": meta}), flush=True)
    opts_ed = GSOptions(N=args.N, n_starts=DeceptiveSettings().n_starts)  # the deceptive expert's defaults
    speed = bench_speed("P_r", sizes, n_slsqp, opts, args.seed) + bench_speed("E_d", sizes, n_slsqp, opts_ed, args.seed)
    inner = bench_inner(n_inner, args.N, args.seed + 100, 3) if n_inner > 0 else []
    print("\n| game | B | torch dec/s | SLSQP dec/s | ratio | gap median | gap max | within 1e-3 | conv | feas |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in speed:
        print(f"| {r['game']} | {r['B']} | {r['torch_decisions_per_s']:.1f} | {r['slsqp_decisions_per_s']:.2f} | "
              f"{r['ratio']:.1f}x | {r['gap_median']:.1e} | {r['gap_max']:.1e} | {r['frac_within_1e-3']:.2f} | "
              f"{r['converged']:.2f} | {r['feasible']:.2f} |")
    if inner:
        print("\n| inner game | n | within 1e-3 or better | torch better | gap max | torch max viol | torch s | SLSQP s |")
        print("|---|---|---|---|---|---|---|---|")
        for r in inner:
            print(f"| {r['inner_game']} | {r['instances']} | {r['frac_within_1e-3']:.3f} | {r['frac_better']:.3f} | "
                  f"{r['gap_max']:.1e} | {r['torch_max_violation']:.1e} | {r['torch_s']:.2f} | {r['slsqp_s']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
