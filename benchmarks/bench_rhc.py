"""The torch RHC experts against honest peers: decisions/s and solution quality, in one run, one thread each.

Peers (``benchmarks/peers``): **numpy SLSQP** (SciPy SLSQP on NumPy closed-form value/gradient/Jacobian,
the expert's starts, serial) and **CasADi + IPOPT** (built once per problem kind, warm-started, exact
Hessian; skipped if casadi is missing: ``pip install -e ".[bench]"``). Both make the same decisions as the
expert (Algorithm 1 for P_r / E_o with the same sweeps and test, E_d's single optimisation).

Sections (each prints JSON rows as it goes; markdown tables at the end):

``speed``      For each game (P_r, E_o, E_d) and batch size B: torch decisions/s of B cold decisions at
               once (B = 1: one decision per call, on the peers' sample); the peers decide a sample of
               ``--peer-sample`` decisions one by one (spread over the repetitions, distinct instances) and
               their per-decision rate is extrapolated. Repetitions are interleaved (torch at every B, then
               the peers, ``--reps`` times). Ratio = peer time per decision / torch time per decision (> 1:
               torch faster), 95% percentile-bootstrap interval (paired over instances at B = 1).
``agreement``  ``--instances`` held-out decisions per game, decided by torch (one batch) and by both peers,
               each scored by the GAME'S value: pursuer ``J(u, BR_E(u)) + R(u)`` (BR in his model, nominal
               obstacle), evader ``min_u J(u, v)`` (her model of his argmin: nominal, no risk), E_d its
               objective; best responses by SLSQP from a shared rich start set (fans, zig-zag, every solver's
               own opponent plan, 8 random). Share of instances where torch is within 1e-3 relative
               (``(torch - best) / max(|best|, 0.1)`` in the minimised sense) of the best peer or better,
               Clopper-Pearson 95% interval; torch infeasible where a peer is feasible is counted.
``inner``      (``--inner M``) M held-out single optimisations per inner game (P_o, P_r Cartesian/polar, E_o,
               E_d) at N = 5 and 10: torch ``solve_multistart`` from the expert's starts vs the peers from the
               same starts vs the reference best (SLSQP from 32 starts, 500 iterations, + IPOPT). Instances
               where torch is worse by > 1e-3 are saved with ``--save-fixtures DIR``.
``methods``    (``--methods M``) M held-out single optimisations per inner game and N, as ``inner``: the expert's
               inner solver with ``method: trust_region`` (the default) against ``method: line_search`` from the
               same starts (CPU default backend), paired: instances where one is worse than the other by
               > 1e-3 relative, infeasible where the other is feasible, wall time of each (median of
               ``--reps``). Decides whether the line search still earns its place (issue 18).
``against``    (``--against COMMIT``) the expert of this checkout against the expert of another commit, same
               run: the same ``--peer-sample`` held-out decisions per game (saved once, loaded by both), each
               tree in its own worker subprocess (``git worktree add`` of COMMIT first on ``PYTHONPATH``;
               only ``learngame`` is imported there), alternating ``--reps`` times; B = 1 decisions one by one
               and one batch of B = 64. Ratio = the other tree's time per decision / this tree's (> 1: this
               tree faster), paired over instances (B = 1) or repetitions (B = 64), 95% bootstrap interval.

``--tie-tol`` sets the expert's and the peers' Gauss-Seidel tie tolerance (``RHCSettings.tie_tol``; 0 is the
rule before issue 22) in the ``speed`` and ``agreement`` sections.

Instances (``benchmarks/peers/instances.py``): configs/generate.yaml's scenario distribution, a third each
of generic states, states near the obstacle (clearance < 0.5) and near capture range.

    python benchmarks/bench_rhc.py --quick
    python benchmarks/bench_rhc.py --sizes 1 64 1024 4096 --reps 3 --peer-sample 36 --instances 200 --inner 100
    python benchmarks/bench_rhc.py --sections against --against 5147813 --reps 3 --peer-sample 48
    python benchmarks/bench_rhc.py --sections methods --methods 150 --reps 3
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def _time_worker(inst_dir: Path, games: list[str], N: int, out_json: Path) -> None:
    """Time this tree's expert (``learngame`` from ``PYTHONPATH``; nothing else of the checkout is imported) on
    the saved instances: per-instance seconds at B = 1 and the per-decision seconds of one B = 64 batch."""
    from tensordict import TensorDict

    import learngame
    from learngame.experts.torch_backend.gauss_seidel import GSOptions, solve_deceptive, solve_game

    torch.set_num_threads(1)
    res = {"learngame_file": learngame.__file__}
    for game in games:
        with np.load(inst_dir / f"{game}.npz") as z:
            info = {k[5:]: torch.as_tensor(z[k]) for k in z.files if k.startswith("info_")}
        info = {k: v if v.dtype == torch.bool else v.to(torch.float64) for k, v in info.items()}
        M = info["x_p"].shape[0]
        td = TensorDict(info, batch_size=[M])
        opts = GSOptions(N=N, n_starts=9) if game == "E_d" else GSOptions(N=N)

        def decide(x, game=game, opts=opts):
            if game == "E_d":
                return solve_deceptive(x, opts, 0.0, 1.0)
            return solve_game(x, opts, "pursuer" if game == "P_r" else "evader")

        decide(td[-1:])  # warm-up (numba load) on the spare last instance
        t1 = []
        for i in range(M - 1):
            t0 = time.perf_counter()
            decide(td[i: i + 1])
            t1.append(time.perf_counter() - t0)
        B = min(64, M - 1)
        t0 = time.perf_counter()
        decide(td[:B])
        res[game] = {"b1": t1, "b64": (time.perf_counter() - t0) / B}
    out_json.write_text(json.dumps(res))


if __name__ == "__main__" and "--time-worker" in sys.argv:
    _a = sys.argv
    _time_worker(Path(_a[_a.index("--time-worker") + 1]), _a[_a.index("--games") + 1].split(","),
                 int(_a[_a.index("--N") + 1]), Path(_a[_a.index("--out-json") + 1]))
    sys.exit(0)

sys.path.insert(0, str(REPO))

from benchmarks.peers import adapter  # noqa: E402
from benchmarks.peers.casadi_ipopt import IpoptInner, available  # noqa: E402
from benchmarks.peers.decisions import deceptive_decision, game_decision  # noqa: E402
from benchmarks.peers.instances import FAMILIES, INNER_GAMES, reference_best, sample_inner, sample_states  # noqa: E402
from benchmarks.peers.np_problems import (  # noqa: E402
    PeerOptions,
    evader_problem,
    expert_starts,
    fan_starts,
    heading,
    plan_positions,
    pursuer_problem,
    zigzag_start,
)
from benchmarks.peers.numpy_slsqp import SlsqpInner  # noqa: E402
from benchmarks.peers.stats import fmt, proportion_ci, rate_ci, ratio_ci  # noqa: E402

GAMES = ("P_r", "E_o", "E_d")
REL_TOL = 1e-3
FLOOR = 0.1


def emit(row: dict) -> dict:
    print(json.dumps(row, default=float), flush=True)
    return row


TIE_TOL: float | None = None
"""``--tie-tol``: the Gauss-Seidel tie tolerance of the expert and the peers (``None``: the default)."""


def game_options(game: str, N: int) -> PeerOptions:
    """The expert's defaults for ``game`` (E_d: the deceptive expert's start fan)."""
    spec = "deceptive" if game == "E_d" else "rhc"
    st = {"N": N} if TIE_TOL is None else {"N": N, "tie_tol": TIE_TOL}
    return adapter.peer_options(adapter.expert_settings(spec, st, "pursuer" if game == "P_r" else "evader"))


def peer_decide(game: str, row: dict, opts: PeerOptions, inner):
    if game == "E_d":
        return deceptive_decision(row, opts, 0.0, 1.0, inner)
    return game_decision(row, opts, "pursuer" if game == "P_r" else "evader", inner)


def make_peers() -> dict:
    peers = {"numpy_slsqp": SlsqpInner()}
    if available():
        peers["casadi_ipopt"] = IpoptInner()
    else:
        print(json.dumps({"note": "casadi not installed: the CasADi/IPOPT peer is skipped"}), flush=True)
    return peers


def gap(ours: float, best: float, minimise: bool) -> float:
    s = 1.0 if minimise else -1.0
    return s * (ours - best) / max(abs(best), FLOOR)


# ------------------------------------------------------------------------------------------------
# speed
# ------------------------------------------------------------------------------------------------


def bench_speed(game: str, sizes: list[int], reps: int, n_peer: int, N: int, seed: int, peers: dict) -> list[dict]:
    opts = game_options(game, N)
    Bmax = max(sizes)
    s = sample_states(game, max(Bmax, n_peer + 1), N, seed)
    td = adapter.to_tensordict(s.info)
    # warm-up (imports, IPOPT builds) on the last instance, which no timed peer call uses
    adapter.torch_decisions(game, td[-2:], opts)
    for inner in peers.values():
        peer_decide(game, s.row(s.M - 1), opts, inner)
    chunks = np.array_split(np.arange(n_peer), reps)
    torch_t = {B: [] for B in sizes}  # per-decision seconds (B = 1: per instance of the peer sample)
    torch_diag = {B: [] for B in sizes}
    peer_t = {k: np.zeros(n_peer) for k in peers}
    for r in range(reps):
        for B in sizes:
            if B == 1:
                for i in chunks[r]:
                    t0 = time.perf_counter()
                    adapter.torch_decisions(game, td[int(i): int(i) + 1], opts)
                    torch_t[1].append((int(i), time.perf_counter() - t0))
            else:
                t0 = time.perf_counter()
                out = adapter.torch_decisions(game, td[:B], opts)
                torch_t[B].append((time.perf_counter() - t0) / B)
                torch_diag[B].append(out)
        for name, inner in peers.items():
            for i in chunks[r]:
                t0 = time.perf_counter()
                peer_decide(game, s.row(int(i)), opts, inner)
                peer_t[name][i] = time.perf_counter() - t0
    rows = []
    for B in sizes:
        if B == 1:
            order = sorted(torch_t[1])
            tt = np.array([t for _, t in order])
            idx = np.array([i for i, _ in order])
        else:
            tt = np.array(torch_t[B])
        row = {"section": "speed", "game": game, "N": N, "B": B, "reps": reps, "peer_sample": n_peer,
               "torch_decisions_per_s": rate_ci(tt)}
        if B > 1:
            d = torch_diag[B][-1]
            row.update({"torch_converged": float(d["converged"].mean()), "torch_feasible": float(d["feasible"].mean()),
                        "torch_sweeps_mean": float(d["sweeps"].mean())})
        for name in peers:
            pt = peer_t[name]
            row[f"{name}_decisions_per_s"] = rate_ci(pt)
            if B == 1:
                row[f"ratio_vs_{name}"] = ratio_ci(pt[idx], tt, paired=True)
            else:
                row[f"ratio_vs_{name}"] = ratio_ci(pt, tt)
        rows.append(emit(row))
    return rows


# ------------------------------------------------------------------------------------------------
# agreement: decisions scored by the game's value
# ------------------------------------------------------------------------------------------------


def _best_response(prob, starts: np.ndarray, br: SlsqpInner) -> float:
    r = br.solve(prob, starts)
    return r.objective if r.feasible else (math.inf if not prob.maximise else -math.inf)


def decision_values(game: str, s, m: int, plans: dict[str, tuple[np.ndarray, np.ndarray]], opts: PeerOptions,
                    rng: np.random.Generator, br: SlsqpInner) -> dict[str, tuple[float, bool]]:
    """``{solver: (value, feasible)}`` of each solver's decision at state ``m`` by the game's definition."""
    row = s.row(m)
    N = opts.N
    x_p, x_e = row["x_p"], row["x_e"]
    u_c, v_c, dt, r_o = float(row["u_c"]), float(row["v_c"]), float(row["dt"]), float(row["r_o"])
    out = {}
    rnd = rng.uniform(-math.pi, math.pi, (8, N))
    for name, (th_p, th_e) in plans.items():
        if game == "E_d":
            from benchmarks.peers.np_problems import deceptive_problem

            prob = deceptive_problem(row, opts, 0.0, 1.0)
            X = prob.positions(th_e)
            feas = float((r_o * r_o - ((X - prob.w) ** 2).sum(1)).max()) <= opts.viol_tol
            out[name] = (prob.objective(th_e), feas)
        elif game == "P_r":
            Xp = plan_positions(x_p, th_p, u_c, dt)
            w = pursuer_problem(row, Xp[-1], opts, True).w
            feas = float((r_o * r_o - ((Xp - w) ** 2).sum(1)).max()) <= opts.viol_tol
            pe = evader_problem(row, Xp[-1], opts, true_world=False)
            st = np.vstack([fan_starts(heading(Xp[-1], x_e), opts.n_starts, 2 * math.pi / 3, N),
                            np.stack([te for _, te in plans.values()]), rnd])
            xe_end = plan_positions(x_e, br.solve(pe, st).theta, v_c, dt)[-1]
            out[name] = (pursuer_problem(row, xe_end, opts, True).objective(th_p), feas)
        else:  # E_o
            Xe = plan_positions(x_e, th_e, v_c, dt)
            w = evader_problem(row, Xe[-1], opts, true_world=True).w
            feas = float((r_o * r_o - ((Xe - w) ** 2).sum(1)).max()) <= opts.viol_tol
            pp = pursuer_problem(row, Xe[-1], opts, with_risk=False)
            st = np.vstack([fan_starts(heading(x_p, Xe[-1]), opts.n_starts, math.pi / 2, N),
                            zigzag_start(x_p, Xe[-1], u_c * dt, N), np.stack([tp for tp, _ in plans.values()]), rnd])
            out[name] = (br.solve(pp, st).objective, feas)
    return out


def bench_agreement(game: str, n: int, N: int, seed: int, peers: dict, progress: bool,
                    fixtures: Path | None = None) -> dict:
    opts = game_options(game, N)
    s = sample_states(game, n, N, seed)
    t0 = time.perf_counter()
    tor = adapter.torch_decisions(game, adapter.to_tensordict(s.info), opts)
    t_torch = time.perf_counter() - t0
    br = SlsqpInner(maxiter=300)
    rng = np.random.default_rng(seed + 5)
    minimise = game == "P_r"
    agree = worse_infeasible = n_cmp = better = 0
    gaps, fam_ok, fam_n, worst = [], np.zeros(3), np.zeros(3), []
    it = range(n)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc=f"agreement {game}", leave=False)
    t_peer = {k: 0.0 for k in peers}
    kept: dict[int, tuple[dict, dict]] = {}
    for m in it:
        plans = {"torch": (tor["theta_p"][m], tor["theta_e"][m])}
        for name, inner in peers.items():
            t1 = time.perf_counter()
            d = peer_decide(game, s.row(m), opts, inner)
            t_peer[name] += time.perf_counter() - t1
            plans[name] = (d.theta_p, d.theta_e)
        vals = decision_values(game, s, m, plans, opts, rng, br)
        kept[m] = (plans, vals)
        feas_peers = [vals[k][0] for k in peers if vals[k][1]]
        if not feas_peers:
            continue
        n_cmp += 1
        best = min(feas_peers) if minimise else max(feas_peers)
        tv, tf = vals["torch"]
        f = int(s.family[m])
        fam_n[f] += 1
        if not tf:
            worse_infeasible += 1
            continue
        g = gap(tv, best, minimise)
        gaps.append(g)
        ok = g <= REL_TOL
        agree += ok
        fam_ok[f] += ok
        better += g < -REL_TOL
        if not ok:
            worst.append((g, m))
    gaps = np.array(gaps) if gaps else np.zeros(1)
    worst.sort(reverse=True)
    row = {"section": "agreement", "game": game, "N": N, "instances": n, "compared": n_cmp,
           "torch_within_1e-3_or_better": proportion_ci(agree, n_cmp),
           "torch_infeasible_where_peer_feasible": worse_infeasible,
           "torch_better_by_1e-3": better, "gap_median": float(np.median(gaps)), "gap_max": float(gaps.max()),
           "by_family": {FAMILIES[f]: proportion_ci(int(fam_ok[f]), int(fam_n[f])) for f in range(3)},
           "worst_instances": [[int(m), float(g)] for g, m in worst[:5]],
           "torch_converged": float(tor["converged"].mean()), "torch_s": t_torch,
           **{f"{k}_s": v for k, v in t_peer.items()}}
    if fixtures is not None and worst:
        fixtures.mkdir(parents=True, exist_ok=True)
        idx = [m for _, m in worst]
        arrays = {"gap": np.array([g for g, _ in worst])}
        for who in kept[idx[0]][0]:
            arrays[f"theta_p_{who}"] = np.stack([kept[m][0][who][0] for m in idx])
            arrays[f"theta_e_{who}"] = np.stack([kept[m][0][who][1] for m in idx])
            arrays[f"value_{who}"] = np.array([kept[m][1][who][0] for m in idx])
        path = fixtures / f"torch_worse_decision_{game}_N{N}.npz"
        s.subset(np.array(idx)).save(path, **arrays)
        row["fixture"] = str(path)
    return emit(row)


# ------------------------------------------------------------------------------------------------
# inner problems
# ------------------------------------------------------------------------------------------------


def inner_instances(game: str, M: int, N: int, seed: int, families: tuple[str, ...]):
    """``M`` held-out inner instances of ``game``: the peers' options, the instance set, its numpy problems, the
    expert's starts ``[M, K, N]`` and the expert's (torch) problem."""
    opts = PeerOptions(N=N)
    n_starts = 9 if game == "E_d" else opts.n_starts
    s = sample_inner(game, M, N, seed, families)
    probs = [s.problem(m, opts) for m in range(M)]
    starts = np.stack([expert_starts(probs[m], s.base_heading(m), n_starts) for m in range(M)])
    tp = adapter.torch_inner_problem(game, adapter.to_tensordict(s.info),
                                     None if s.target is None else torch.as_tensor(s.target), opts)
    return opts, s, probs, starts, tp


def bench_inner(game: str, M: int, N: int, seed: int, peers: dict, fixtures: Path | None, progress: bool,
                families: tuple[str, ...] = FAMILIES) -> dict:
    opts, s, probs, starts, tp = inner_instances(game, M, N, seed, families)
    t0 = time.perf_counter()
    tr = adapter.torch_inner_solve(tp, starts, opts)
    t_torch = time.perf_counter() - t0
    res = {"torch": [(probs[m].objective(tr["theta"][m]), probs[m].violation(tr["theta"][m]) <= opts.viol_tol)
                     for m in range(M)]}
    t_peer = {}
    for name, inner in peers.items():
        t0 = time.perf_counter()
        rr = [inner.solve(probs[m], starts[m]) for m in range(M)]
        t_peer[name] = time.perf_counter() - t0
        res[name] = [(r.objective, r.feasible) for r in rr]
    ref = reference_best(s, opts, 32, peers.get("casadi_ipopt"), SlsqpInner(maxiter=500), seed=seed + 3,
                         progress=progress)
    sign = probs[0].sign
    minimise = sign > 0
    row = {"section": "inner", "game": game, "N": N, "instances": M, "families": list(families), "torch_s": t_torch,
           **{f"{k}_s": v for k, v in t_peer.items()},
           "torch_converged": float(tr["converged"].mean()), "torch_max_violation": float(tr["violation"].max())}
    bad = []
    for who in ["torch", *peers]:
        ok = inf_where = 0
        n_cmp = 0
        for m in range(M):
            if not ref["feasible"][m]:
                continue
            n_cmp += 1
            v, f = res[who][m]
            if not f:
                inf_where += 1
                continue
            g = gap(v, ref["objective"][m], minimise)
            ok += g <= REL_TOL
            if who == "torch" and g > REL_TOL:
                bad.append((g, m))
        row[f"{who}_within_1e-3_of_reference"] = proportion_ci(ok, n_cmp)
        row[f"{who}_infeasible_where_reference_feasible"] = inf_where
    # the acceptance measure: against the best of both peers
    ok = n_cmp = better = 0
    fam_ok, fam_n, worse_peer = np.zeros(3), np.zeros(3), []
    for m in range(M):
        feas = [res[k][m][0] for k in peers if res[k][m][1]]
        if not feas:
            continue
        n_cmp += 1
        best = min(feas) if minimise else max(feas)
        v, f = res["torch"][m]
        g = gap(v, best, minimise) if f else math.inf
        ok += g <= REL_TOL
        better += g < -REL_TOL
        f_ = int(s.family[m])
        fam_n[f_] += 1
        fam_ok[f_] += g <= REL_TOL
        if g > REL_TOL:
            worse_peer.append([int(m), float(g), FAMILIES[f_]])
    row["torch_within_1e-3_of_best_peer"] = proportion_ci(ok, n_cmp)
    row["torch_better_than_best_peer_by_1e-3"] = better
    row["torch_vs_best_peer_by_family"] = {FAMILIES[f]: proportion_ci(int(fam_ok[f]), int(fam_n[f])) for f in range(3)
                                           if fam_n[f]}
    row["torch_worse_than_best_peer"] = worse_peer
    bad.sort(reverse=True)
    row["torch_worse_instances"] = [[int(m), float(g), FAMILIES[int(s.family[m])]] for g, m in bad[:8]]
    if fixtures is not None and bad:
        fixtures.mkdir(parents=True, exist_ok=True)
        idx = np.array([m for _, m in bad])
        path = fixtures / f"torch_worse_{game}_N{N}.npz"
        s.subset(idx).save(path, theta_torch=tr["theta"][idx], theta_reference=ref["theta"][idx],
                           objective_torch=np.array([res["torch"][m][0] for m in idx]),
                           objective_reference=ref["objective"][idx], starts=starts[idx])
        row["fixture"] = str(path)
    return emit(row)


# ------------------------------------------------------------------------------------------------
# methods: the inner solver's trust region against its line search
# ------------------------------------------------------------------------------------------------


def bench_methods(game: str, M: int, N: int, seed: int, reps: int, families: tuple[str, ...] = FAMILIES) -> dict:
    """``trust_region`` vs ``line_search`` on ``M`` held-out inner instances of ``game``, the expert's starts."""
    opts, s, probs, starts, tp = inner_instances(game, M, N, seed, families)
    methods = ("trust_region", "line_search")
    res, secs = {}, {m: [] for m in methods}
    for _ in range(reps):  # interleaved repetitions (the first also loads the compiled kernels)
        for method in methods:
            t0 = time.perf_counter()
            res[method] = adapter.torch_inner_solve(tp, starts, opts, method=method)
            secs[method].append(time.perf_counter() - t0)
    minimise = probs[0].sign > 0
    val = {k: np.array([probs[m].objective(res[k]["theta"][m]) for m in range(M)]) for k in methods}
    feas = {k: np.array([probs[m].violation(res[k]["theta"][m]) <= opts.viol_tol for m in range(M)]) for k in methods}
    both = feas["trust_region"] & feas["line_search"]
    g = np.array([gap(val["trust_region"][m], val["line_search"][m], minimise) for m in range(M)])
    n = int(both.sum())
    row = {"section": "methods", "game": game, "N": N, "instances": M, "families": list(families), "both_feasible": n,
           "tr_worse_by_1e-3": proportion_ci(int((g[both] > REL_TOL).sum()), n),
           "ls_worse_by_1e-3": proportion_ci(int((g[both] < -REL_TOL).sum()), n),
           "tr_infeasible_ls_feasible": int((~feas["trust_region"] & feas["line_search"]).sum()),
           "ls_infeasible_tr_feasible": int((feas["trust_region"] & ~feas["line_search"]).sum()),
           "tr_worse_instances": [[int(m), float(g[m]), FAMILIES[int(s.family[m])]]
                                  for m in np.flatnonzero(both & (g > REL_TOL))],
           "ls_worse_instances": [[int(m), float(-g[m]), FAMILIES[int(s.family[m])]]
                                  for m in np.flatnonzero(both & (g < -REL_TOL))],
           **{f"{k}_s": float(np.median(secs[k][1:] if reps > 1 else secs[k])) for k in methods},
           **{f"{k}_iters_mean": float(res[k]["iters"].mean()) for k in methods},
           **{f"{k}_converged": float(res[k]["converged"].mean()) for k in methods}}
    return emit(row)


# ------------------------------------------------------------------------------------------------
# against: this checkout's expert vs another commit's, same run
# ------------------------------------------------------------------------------------------------


def bench_against(commit: str, games: list[str], n: int, reps: int, N: int, seed: int) -> list[dict]:
    from benchmarks.peers.stats import paired_log_ratio_ci

    tmp = Path(tempfile.mkdtemp(prefix="bench-rhc-"))
    existing = Path(commit).is_dir()  # an existing checkout (its numba cache is kept)
    wt = Path(commit).resolve() if existing else tmp / "tree"
    if not existing:
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(wt), commit], check=True,
                       capture_output=True)
    sha = subprocess.run(["git", "-C", str(wt), "rev-parse", "HEAD"], capture_output=True, text=True).stdout.strip()
    other = f"{wt.name if existing else commit}@{sha[:10]}"
    try:
        inst = tmp / "instances"
        inst.mkdir()
        for g in games:
            sample_states(g, n + 1, N, seed).save(inst / f"{g}.npz")
        trees = {"current": REPO, other: wt}
        runs: dict[str, list[dict]] = {k: [] for k in trees}
        for r in range(reps):
            for name, root in trees.items():
                out = tmp / f"{r}_{len(runs[name])}_{name[:7]}.json"
                env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
                subprocess.run([sys.executable, str(Path(__file__).resolve()), "--time-worker", str(inst), "--games",
                                ",".join(games), "--N", str(N), "--out-json", str(out)], env=env, check=True, cwd=tmp)
                res = json.loads(out.read_text())
                if not Path(res["learngame_file"]).resolve().is_relative_to(root.resolve()):
                    raise RuntimeError(f"worker for {root} imported learngame from {res['learngame_file']}")
                runs[name].append(res)
                emit({"section": "against", "tree": name, "rep": r,
                      **{g: {"b1_mean_s": float(np.mean(res[g]["b1"])), "b64_s": res[g]["b64"]} for g in games}})
    finally:
        if not existing:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(wt)], capture_output=True)
        shutil.rmtree(tmp, ignore_errors=True)
    rows = []
    for g in games:
        cur = np.mean([r[g]["b1"] for r in runs["current"]], 0)  # per instance, mean over repetitions
        oth = np.mean([r[g]["b1"] for r in runs[other]], 0)
        rows.append(emit({
            "section": "against", "game": g, "N": N, "other": other, "instances": n, "reps": reps,
            "current_decisions_per_s_b1": rate_ci(cur), "other_decisions_per_s_b1": rate_ci(oth),
            "ratio_b1": ratio_ci(oth, cur, paired=True),
            "current_decisions_per_s_b64": rate_ci([r[g]["b64"] for r in runs["current"]]),
            "other_decisions_per_s_b64": rate_ci([r[g]["b64"] for r in runs[other]]),
            "ratio_b64": paired_log_ratio_ci([r[g]["b64"] for r in runs[other]], [r[g]["b64"] for r in runs["current"]]),
        }))
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny sizes (a smoke run, ~1 min)")
    ap.add_argument("--sizes", type=int, nargs="*", default=None, help="torch batch sizes (default 1 64 1024 4096)")
    ap.add_argument("--games", nargs="*", default=list(GAMES), choices=GAMES)
    ap.add_argument("--reps", type=int, default=None, help="interleaved repetitions of the speed section")
    ap.add_argument("--peer-sample", type=int, default=None, help="decisions the peers make per game (speed)")
    ap.add_argument("--instances", type=int, default=None, help="decisions per game scored by game value (0 = skip)")
    ap.add_argument("--inner", type=int, default=None, help="inner instances per game and N (0 = skip)")
    ap.add_argument("--inner-N", type=int, nargs="*", default=[5, 10])
    ap.add_argument("--methods", type=int, default=None, help="inner instances per game and N of 'methods' (default 150)")
    ap.add_argument("--inner-games", nargs="*", default=list(INNER_GAMES), choices=INNER_GAMES)
    ap.add_argument("--inner-families", nargs="*", default=list(FAMILIES), choices=FAMILIES,
                    help="state families of the inner instances (e.g. near_obstacle only)")
    ap.add_argument("--sections", nargs="*", default=["speed", "agreement", "inner"])
    ap.add_argument("--N", type=int, default=10, help="horizon of the speed and agreement sections")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--save-fixtures", type=Path, default=None)
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--against", default=None, help="another commit (or an existing checkout's folder) for the 'against' section")
    ap.add_argument("--tie-tol", type=float, default=None, help="Gauss-Seidel tie tolerance (speed, agreement)")
    args = ap.parse_args(argv)
    global TIE_TOL
    TIE_TOL = args.tie_tol
    torch.set_num_threads(1)
    q = args.quick
    sizes = args.sizes or ([1, 8] if q else [1, 64, 1024, 4096])
    reps = args.reps or (2 if q else 3)
    n_peer = args.peer_sample or (4 if q else 36)
    n_inst = args.instances if args.instances is not None else (6 if q else 200)
    n_inner = args.inner if args.inner is not None else (4 if q else 100)
    import scipy

    meta = {"machine": platform.processor() or platform.machine(), "cpu_count": os.cpu_count(),
            "torch": torch.__version__, "scipy": scipy.__version__, "torch_threads": torch.get_num_threads(),
            "casadi": available() and __import__("casadi").__version__, "argv": sys.argv[1:],
            "load_avg": os.getloadavg()}
    emit({"meta": meta})
    peers = make_peers() if set(args.sections) - {"against", "methods"} else {}
    speed, agree, inner = [], [], []
    if "speed" in args.sections:
        for g in args.games:
            speed += bench_speed(g, sizes, reps, n_peer, args.N, args.seed, peers)
    if "agreement" in args.sections and n_inst > 0:
        for g in args.games:
            agree.append(bench_agreement(g, n_inst, args.N, args.seed + 1000, peers, args.progress,
                                         args.save_fixtures))
    if "inner" in args.sections and n_inner > 0:
        for N in args.inner_N:
            for g in args.inner_games:
                inner.append(bench_inner(g, n_inner, N, args.seed + 2000, peers, args.save_fixtures, args.progress,
                                         tuple(args.inner_families)))
    methods = []
    if "methods" in args.sections:
        n_m = args.methods if args.methods is not None else (4 if q else 150)
        for N in args.inner_N:
            for g in args.inner_games:
                methods.append(bench_methods(g, n_m, N, args.seed + 4000, reps, tuple(args.inner_families)))
    against = []
    if "against" in args.sections:
        if not args.against:
            raise SystemExit("bench_rhc: the 'against' section needs --against COMMIT")
        against = bench_against(args.against, args.games, n_peer, reps, args.N, args.seed + 3000)
    names = list(peers)
    if against:
        print(f"\n| game | B | current dec/s | {against[0]['other']} dec/s | current / other (time ratio) |")
        print("|---|---|---|---|---|")
        for r in against:
            for B in ("b1", "b64"):
                print(f"| {r['game']} | {B[1:]} | {fmt(r['current_decisions_per_s_' + B])} | "
                      f"{fmt(r['other_decisions_per_s_' + B])} | {fmt(r['ratio_' + B])}x |")
    if speed:
        print("\n| game | B | torch dec/s | " + " | ".join(f"{k} dec/s | torch / {k}" for k in names) + " |")
        print("|---|---|---|" + "---|---|" * len(names))
        for r in speed:
            cells = [fmt(r["torch_decisions_per_s"])]
            for k in names:
                cells += [fmt(r[f"{k}_decisions_per_s"]), fmt(r[f"ratio_vs_{k}"]) + "x"]
            print(f"| {r['game']} | {r['B']} | " + " | ".join(cells) + " |")
        print(f"\n(peers: {n_peer} decisions per game, extrapolated; torch: {reps} interleaved repetitions; "
              "95% intervals)")
    if agree:
        print("\n| game | compared | torch within 1e-3 of best peer or better | torch better | torch infeasible, peer feasible | gap max |")
        print("|---|---|---|---|---|---|")
        for r in agree:
            print(f"| {r['game']} | {r['compared']} | {fmt(r['torch_within_1e-3_or_better'])} | {r['torch_better_by_1e-3']} | "
                  f"{r['torch_infeasible_where_peer_feasible']} | {r['gap_max']:.2g} |")
    if methods:
        print("\n| inner game | N | both feasible | trust region worse by 1e-3 | line search worse by 1e-3 | "
              "TR infeasible (LS feasible) | LS infeasible (TR feasible) | TR s | LS s | TR iters | LS iters |")
        print("|---|---|---|---|---|---|---|---|---|---|---|")
        for r in methods:
            print(f"| {r['game']} | {r['N']} | {r['both_feasible']} | {fmt(r['tr_worse_by_1e-3'])} | "
                  f"{fmt(r['ls_worse_by_1e-3'])} | {r['tr_infeasible_ls_feasible']} | {r['ls_infeasible_tr_feasible']} | "
                  f"{r['trust_region_s']:.3g} | {r['line_search_s']:.3g} | {r['trust_region_iters_mean']:.3g} | "
                  f"{r['line_search_iters_mean']:.3g} |")
    if inner:
        cols = ["torch", *names]
        print("\n| inner game | N | n | torch vs best peer | torch better than best peer | "
              + " | ".join(f"{k} vs reference" for k in cols) + " | torch infeasible (ref feasible) |")
        print("|---|---|---|---|---|" + "---|" * len(cols) + "---|")
        for r in inner:
            print(f"| {r['game']} | {r['N']} | {r['instances']} | {fmt(r['torch_within_1e-3_of_best_peer'])} | "
                  f"{r['torch_better_than_best_peer_by_1e-3']} | "
                  + " | ".join(fmt(r[f"{k}_within_1e-3_of_reference"]) for k in cols)
                  + f" | {r['torch_infeasible_where_reference_feasible']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
