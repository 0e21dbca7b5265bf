"""Is P_r's stall the game or the solver? (issue 17, "the yardstick's stall")

P_r (the RHC pursuer at Q > 0) times out in many evaluation games. This script replays the stalls:

1. **Closed loop.** The evaluation suite's episodes (``--suite``, default ``configs/eval/default.yaml``: its
   scenarios and true-rho draws, ``learngame.evaluation.suite.build_scenarios``) are played by P_r at each
   ``--Q`` (the suite's trade-off entries: ``Q`` times the scenario's uncertainty mask) against the RHC
   evader E_o. Every decision's information set and plans are kept.
2. **Stalled decisions.** From the timed-out games, ``--states`` pursuer decisions (at 40% and 85% of the time
   limit, seeded sample) are decided again: by the expert as in the closed loop (its warm plans rebuilt from
   the previous decision's plans), the expert cold, the expert with more starts (``--more-starts`` fans,
   every fan at the first sweep, 2x the sweeps, 3x the Newton iterations), CasADi/IPOPT in the same
   Gauss-Seidel loop from the same and more starts (``benchmarks/peers``), and the informed oracle (P_r told
   the true rho). Every plan is scored by THE GAME'S OWN VALUE, the pursuer's ``J(u, BR_E(u)) + R(u)`` in his
   model (nominal obstacle), with one shared best-response solver (SLSQP from a rich start set, as
   ``benchmarks/bench_rhc.py``'s agreement section). A decision better by ``> 1e-3`` (relative, floor 0.1)
   than the expert's is a solver fault at that state.
3. **The game's side.** At the same states: the risk of the expert's plan and of the straight pursuit plan
   (heading at the evader) and what each gains in ``J``; the same risks with the sensitivity's time counted
   from the decision (``risk_time: horizon``) instead of from ``t = 0`` (``S_g = 2 t (x_p - x_w)``, the risk
   grows like ``t^2``).
4. **Whole games again.** The timed-out games from ``t = 0`` with the expert, the expert with more starts, the
   informed oracle, ``risk_time: horizon`` and (``--ipopt-games``) the CasADi/IPOPT peer as the pursuer.

Prints JSON rows and markdown tables; ``--doc`` writes them as a generated markdown file.

    python benchmarks/diagnose_stalls.py --doc docs/expert_stalls.md
    python benchmarks/diagnose_stalls.py --Q 1 --states 12 --ipopt-games 2      # a quick look
    python benchmarks/diagnose_stalls.py --set tie_tol=0                          # the pursuer before issue 22
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.bench_rhc import REL_TOL, decision_values, gap  # noqa: E402
from benchmarks.peers import adapter  # noqa: E402
from benchmarks.peers.casadi_ipopt import IpoptInner, available  # noqa: E402
from benchmarks.peers.decisions import game_decision  # noqa: E402
from benchmarks.peers.instances import InstanceSet  # noqa: E402
from benchmarks.peers.np_problems import pursuer_problem  # noqa: E402
from benchmarks.peers.numpy_slsqp import SlsqpInner  # noqa: E402
from benchmarks.peers.stats import fmt, mcnemar_p, mean_ci, paired_difference_ci, proportion_ci  # noqa: E402

OUTCOMES = ("capture", "pursuer_collision", "evader_collision", "timeout")


def emit(row: dict) -> dict:
    print(json.dumps(row, default=float), flush=True)
    return row


def _value(v: str):
    try:
        return json.loads(v)
    except json.JSONDecodeError:
        return v


# ------------------------------------------------------------------------------------------------
# closed loop
# ------------------------------------------------------------------------------------------------


def suite_episodes(path: str, Qs: list[float]):
    """The suite's episodes once per ``Q``: params ``[len(Qs) E]`` with ``Q = q mask``, and the ``Q`` per row."""
    from learngame.evaluation.config import load_suite
    from learngame.evaluation.suite import build_scenarios

    cfg = load_suite(path)
    sc = build_scenarios(cfg)
    parts, qs = [], []
    for q in Qs:
        p = sc.params.clone()
        p["Q"] = q * torch.diag_embed(sc.mask.to(p["Q"].dtype))
        parts.append(p)
        qs += [q] * sc.E
    return cfg, sc, torch.cat(parts), torch.tensor(qs, dtype=torch.float64)


def play(params, pursuer_settings: dict, scenario, informed: bool = False, pursuer=None, record: bool = False):
    """P_r (``rhc`` with ``pursuer_settings``, or the given strategy) against E_o on ``params``."""
    from learngame.rollout import Record, rollout
    from learngame.strategies import make_strategy

    p = pursuer or make_strategy("pursuer", "rhc", pursuer_settings, scenario)
    e = make_strategy("evader", "rhc", {}, scenario)
    view = None
    if informed:
        view = params.clone()
        view["rho_bar"] = params["rho"].clone()
    rec = Record(info=("pursuer",), outputs=("pursuer",)) if record else None
    return rollout(params, p, e, record=rec, pursuer_view=view)


def outcome_row(res, rows=None) -> dict:
    out = res.outcome if rows is None else res.outcome[rows]
    n = int(out.numel())
    return {name: proportion_ci(int((out == i + 1).sum()), n) for i, name in enumerate(OUTCOMES)} | {"n": n}


# ------------------------------------------------------------------------------------------------
# stalled decisions
# ------------------------------------------------------------------------------------------------


def _headings(X: torch.Tensor, x0: torch.Tensor) -> torch.Tensor:
    """Headings of a plan from its positions ``X [.., N, 2]`` and start ``x0 [.., 2]``."""
    P = torch.cat([x0.unsqueeze(-2), X], -2)
    d = P[..., 1:, :] - P[..., :-1, :]
    return torch.atan2(d[..., 1], d[..., 0])


def stalled_states(res, n_states: int, seed: int, fracs=(0.4, 0.85)):
    """Pursuer decisions of the timed-out games at ``fracs`` of the time limit (a seeded sample of
    ``n_states``): their information sets ``[M]``, the warm plans the closed loop used ``[M, N]`` (the
    previous decision's plans shifted), the episode rows and steps."""
    dec = res.decisions
    timed_out = (res.outcome == 4).nonzero().squeeze(-1)
    T = res.steps
    n_steps = torch.ceil(res.params["t_max"] / res.params["dt"] - 1e-6).long()  # each game's own length
    want = []
    for r in timed_out.tolist():
        for f in fracs:
            want.append((r, max(1, int(round(f * int(n_steps[r]))))))
    rng = np.random.default_rng(seed)
    pick = sorted(rng.choice(len(want), size=min(n_states, len(want)), replace=False).tolist()) if want else []
    key = dec["row"] * (T + 1) + dec["step"]
    pos = {int(k): i for i, k in enumerate(key.tolist())}
    idx, prev, rows, steps = [], [], [], []
    for i in pick:
        r, k = want[i]
        if int(r * (T + 1) + k) in pos and int(r * (T + 1) + k - 1) in pos:
            idx.append(pos[int(r * (T + 1) + k)])
            prev.append(pos[int(r * (T + 1) + k - 1)])
            rows.append(r)
            steps.append(k)
    idx_t, prev_t = torch.tensor(idx, dtype=torch.long), torch.tensor(prev, dtype=torch.long)
    info = dec["pursuer", "info"][idx_t]
    pinfo = dec["pursuer", "info"][prev_t]
    out = dec["pursuer", "out"][prev_t]
    th_p = _headings(out["lookahead"], pinfo["x_p"])
    th_e = _headings(out["lookahead_opponent"], pinfo["x_e"])
    shift = lambda th: torch.cat([th[:, 1:], th[:, -1:]], 1)  # noqa: E731
    return info, shift(th_p), shift(th_e), rows, steps


def _to_np(info) -> dict[str, np.ndarray]:
    return adapter.info_to_numpy(info)


def decide_all(info, warm_p, warm_e, params_rows, more: int, ipopt_on: bool, settings: dict, progress: bool):
    """Every alternative decision at each stalled state: ``{name: (theta_p [M, N], theta_e [M, N])}``."""
    from learngame.experts.torch_backend.gauss_seidel import GSOptions, solve_game
    from learngame.experts.torch_backend.solver import SolverOptions

    s = adapter.expert_settings("rhc", settings, "pursuer")
    base = GSOptions(N=s.N, tol=s.tol, max_sweeps=s.max_sweeps, n_starts=s.n_starts, margin=s.margin,
                     relevance=s.relevance or "logistic", risk_time=s.risk_time, tie_tol=s.tie_tol,
                     solver=SolverOptions(max_iter=s.max_iter))
    from dataclasses import replace

    rich = replace(base, n_starts=more, cold_fans="always", max_sweeps=2 * base.max_sweeps,
                   solver=SolverOptions(max_iter=3 * s.max_iter))
    plans = {}
    t0 = time.perf_counter()
    sol = solve_game(info, base, "pursuer", warm_p, warm_e)
    plans["expert"] = (sol.theta_p, sol.theta_e)
    plans["expert (cold)"] = tuple(getattr(solve_game(info, base, "pursuer"), k) for k in ("theta_p", "theta_e"))
    r = solve_game(info, rich, "pursuer", warm_p, warm_e)
    plans[f"expert ({more} starts)"] = (r.theta_p, r.theta_e)
    oracle = info.clone()
    oracle["rho_bar"] = params_rows["rho"].to(oracle["rho_bar"].dtype)
    r = solve_game(oracle, base, "pursuer")
    plans["informed oracle"] = (r.theta_p, r.theta_e)
    times = {"experts_s": time.perf_counter() - t0}
    plans = {k: (a.numpy(), b.numpy()) for k, (a, b) in plans.items()}
    if ipopt_on:
        inner = IpoptInner()
        opts = adapter.peer_options(s)
        opts_more = adapter.peer_options(s)
        opts_more.n_starts = more
        x = _to_np(info)
        M = info.shape[0]
        t1 = time.perf_counter()
        for name, o, warm in (("IPOPT", opts, True), (f"IPOPT ({more} starts, cold)", opts_more, False)):
            tp, te = np.zeros((M, s.N)), np.zeros((M, s.N))
            it = range(M)
            if progress:
                from tqdm import tqdm

                it = tqdm(it, desc=name, leave=False)
            for m in it:
                row = {k: v[m] for k, v in x.items()}
                d = game_decision(row, o, "pursuer", inner, warm_p[m].numpy() if warm else None,
                                  warm_e[m].numpy() if warm else None)
                tp[m], te[m] = d.theta_p, d.theta_e
            plans[name] = (tp, te)
        times["ipopt_s"] = time.perf_counter() - t1
    return plans, times


def pursuit_plan(x: dict, N: int) -> np.ndarray:
    """Straight at the evader: the pure-pursuit heading held over the horizon ``[M, N]``."""
    d = x["x_e"] - x["x_p"]
    return np.repeat(np.arctan2(d[:, 1], d[:, 0])[:, None], N, 1)


def score(info, plans: dict, N: int, seed: int, progress: bool):
    """Game values ``{name: [M]}`` (and feasibility) of every plan, by one shared best-response solver."""
    x = _to_np(info)
    M = info.shape[0]
    s = InstanceSet("P_r", N, {k: v for k, v in x.items()} | {"rho": x["rho_bar"]}, np.zeros(M, np.int64))
    opts = adapter.peer_options(adapter.expert_settings("rhc", {"N": N}, "pursuer"))
    br = SlsqpInner(maxiter=300)
    rng = np.random.default_rng(seed)
    vals = {k: np.zeros(M) for k in plans}
    feas = {k: np.zeros(M, bool) for k in plans}
    it = range(M)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="scoring", leave=False)
    for m in it:
        v = decision_values("P_r", s, m, {k: (a[m], b[m]) for k, (a, b) in plans.items()}, opts, rng, br)
        for k, (val, f) in v.items():
            vals[k][m], feas[k][m] = val, f
    return vals, feas, s, opts


def risk_split(s: InstanceSet, opts, plans: dict, names: list[str]):
    """Per state and plan: ``J`` against the evader's planned endpoint of the expert's decision and the risk
    ``R`` with absolute and with horizon time."""
    from dataclasses import replace

    out = {k: {"J": [], "R": [], "R_horizon": []} for k in names}
    o_h = replace(opts, risk_time="horizon")
    for m in range(s.M):
        row = s.row(m)
        th_e = plans["expert"][1][m]
        from benchmarks.peers.np_problems import plan_positions

        xe_end = plan_positions(row["x_e"], th_e, float(row["v_c"]), float(row["dt"]))[-1]
        for k in names:
            th = plans[k][0][m]
            pa = pursuer_problem(row, xe_end, opts, with_risk=True)
            p0 = pursuer_problem(row, xe_end, opts, with_risk=False)
            ph = pursuer_problem(row, xe_end, o_h, with_risk=True)
            J = p0.objective(th)
            out[k]["J"].append(J)
            out[k]["R"].append(pa.objective(th) - J)
            out[k]["R_horizon"].append(ph.objective(th) - J)
    return {k: {kk: np.array(vv) for kk, vv in v.items()} for k, v in out.items()}


# ------------------------------------------------------------------------------------------------


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--suite", default=str(REPO / "configs" / "eval" / "default.yaml"))
    ap.add_argument("--Q", type=float, nargs="*", default=[0.5, 1.0, 2.5], help="P_r's risk weights (x mask)")
    ap.add_argument("--states", type=int, default=60, help="stalled decisions replayed")
    ap.add_argument("--more-starts", type=int, default=15, help="fan size of the 'more starts' solvers")
    ap.add_argument("--ipopt-games", type=int, default=12, help="timed-out games replayed by the IPOPT peer (0: none)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="P_r setting key=value")
    ap.add_argument("--compare", action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                    help="also play the closed loop with these P_r settings changed; paired differences (repeatable)")
    ap.add_argument("--closed-loop-only", action="store_true", help="sections 1 (and --compare) only")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--doc", type=Path, default=None, help="write the generated markdown here")
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    t_start = time.perf_counter()
    settings = {k: _value(v) for k, v in (o.split("=", 1) for o in args.overrides)}
    cmd = "python benchmarks/diagnose_stalls.py " + " ".join(argv if argv is not None else sys.argv[1:])
    meta = emit({"meta": {"command": cmd, "seed": args.seed, "commit": _git("rev-parse", "--short=10", "HEAD"),
                          "dirty": bool(_git("status", "--porcelain")), "load_avg": os.getloadavg(),
                          "suite": args.suite, "Q": args.Q, "settings": settings, "casadi": available()}})["meta"]
    cfg, sc, params, qs = suite_episodes(args.suite, args.Q)
    scenario = cfg.scenarios.scenario
    N = adapter.expert_settings("rhc", settings, "pursuer").N
    # 1. closed loop
    t0 = time.perf_counter()
    res = play(params, settings, scenario, record=True)
    wall_cl = time.perf_counter() - t0
    loop_rows = []
    dec = res.decisions
    dq = qs[dec["row"]]
    for q in args.Q:
        rows = (qs == q).nonzero().squeeze(-1)
        r = {"section": "closed_loop", "Q": q, **outcome_row(res, rows), "wall_s": wall_cl, "decisions": int((dq == q).sum())}
        out = dec["pursuer", "out"]
        if "tied" in out.keys():  # issue 22's census: decisions the Gauss-Seidel tie rule decided
            r["tied"] = proportion_ci(int(out["tied"][dq == q].sum()), int((dq == q).sum()))
        loop_rows.append(emit(r))
    cmp_rows = []
    for spec in args.compare:
        change = {k: _value(v) for k, v in (kv.split("=", 1) for kv in spec.split(","))}
        t1 = time.perf_counter()
        alt = play(params, {**settings, **change}, scenario)
        wall_alt = time.perf_counter() - t1
        for q in args.Q:
            rows = (qs == q).nonzero().squeeze(-1)
            r = {"section": "compare", "change": spec, "Q": q, "games": int(rows.numel()), "wall_s": wall_alt}
            for name in ("timeout", "capture", "pursuer_collision"):
                code = OUTCOMES.index(name) + 1
                a, b = (alt.outcome[rows] == code).numpy(), (res.outcome[rows] == code).numpy()
                r[name] = {"changed": float(a.mean()), "base": float(b.mean()),
                           "difference": paired_difference_ci(a, b), "mcnemar_p": mcnemar_p(a, b),
                           "discordant": [int((a & ~b).sum()), int((~a & b).sum())]}
            cmp_rows.append(emit(r))
    if args.closed_loop_only:
        md = markdown(meta, loop_rows, cmp_rows, None, None, None, None, time.perf_counter() - t_start, 0, args)
        print("\n" + md)
        if args.doc is not None:
            args.doc.write_text(md)
        return 0
    # 2. stalled decisions
    info, warm_p, warm_e, st_rows, st_steps = stalled_states(res, args.states, args.seed)
    M = info.shape[0]
    params_rows = params[torch.tensor(st_rows, dtype=torch.long)]
    plans, times = decide_all(info, warm_p, warm_e, params_rows, args.more_starts, available(), settings,
                              args.progress)
    plans["straight pursuit"] = (pursuit_plan(_to_np(info), N), plans["expert"][1])
    vals, feas, s, opts = score(info, plans, N, args.seed + 7, args.progress)
    ref = "expert"
    alt = [k for k in plans if k != ref]
    better = {}
    for k in alt:
        g = np.array([gap(vals[k][m], vals[ref][m], True) if feas[k][m] else math.inf for m in range(M)])
        better[k] = g < -REL_TOL
    any_better = np.zeros(M, bool)
    for k in alt:
        if k != "straight pursuit":
            any_better |= better[k]
    dec_rows = []
    for k in plans:
        r = {"section": "stalled_decisions", "solver": k, "states": M,
             "feasible": proportion_ci(int(feas[k].sum()), M),
             "value_mean": mean_ci(vals[k][feas[k]]) if feas[k].any() else (math.nan,) * 3}
        if k != ref:
            r["better_than_expert"] = proportion_ci(int(better[k].sum()), M)
            d = vals[ref] - vals[k]
            r["improvement_where_better"] = mean_ci(d[better[k]]) if better[k].any() else None
        dec_rows.append(emit(r))
    summary = emit({"section": "stalled_decisions", "solver": "any solver (not straight pursuit)",
                    "better_than_expert": proportion_ci(int(any_better.sum()), M),
                    "worst_states": sorted(((float(vals[ref][m] - min(vals[k][m] for k in alt if feas[k][m]
                                                                       and k != "straight pursuit")), int(m))
                                            for m in range(M) if any_better[m]), reverse=True)[:6], **times})
    # 3. the game's side: risk of the expert's plan and of straight pursuit, absolute vs horizon time
    split = risk_split(s, opts, plans, ["expert", "straight pursuit"])
    t_state = _to_np(info)["t"]
    e, p = split["expert"], split["straight pursuit"]
    game_row = emit({
        "section": "game", "states": M, "t_mean": mean_ci(t_state),
        "expert_J": mean_ci(e["J"]), "expert_R": mean_ci(e["R"]),
        "pursuit_J": mean_ci(p["J"]), "pursuit_R": mean_ci(p["R"]),
        "pursuit_J_gain": mean_ci(e["J"] - p["J"]), "pursuit_R_cost": mean_ci(p["R"] - e["R"]),
        "pursuit_R_cost_exceeds_J_gain": proportion_ci(int(((p["R"] - e["R"]) > (e["J"] - p["J"])).sum()), M),
        "pursuit_R_horizon": mean_ci(p["R_horizon"]), "pursuit_R_horizon_cost": mean_ci(p["R_horizon"] - e["R_horizon"]),
        "pursuit_R_horizon_cost_exceeds_J_gain": proportion_ci(
            int(((p["R_horizon"] - e["R_horizon"]) > (e["J"] - p["J"])).sum()), M),
        "R_absolute_over_horizon_median": float(np.median(p["R"] / np.maximum(p["R_horizon"], 1e-300)))})
    # 4. whole games again, from t = 0: the timed-out ones
    out_rows = (res.outcome == 4).nonzero().squeeze(-1)
    sub = params[out_rows]
    replay = {}
    variants = {
        "expert (again)": dict(settings),
        f"expert ({args.more_starts} starts)": {**settings, "n_starts": args.more_starts, "max_sweeps": 40,
                                                "max_iter": 300},
        "risk_time: horizon": {**settings, "risk_time": "horizon"},
        "Q = 0 (P_o)": None,
    }
    for name, st in variants.items():
        t1 = time.perf_counter()
        if st is None:
            p0 = sub.clone()
            p0["Q"] = torch.zeros_like(p0["Q"])
            r = play(p0, settings, scenario)
        else:
            r = play(sub, st, scenario)
        replay[name] = emit({"section": "replay", "pursuer": name, **outcome_row(r),
                             "wall_s": time.perf_counter() - t1})
    t1 = time.perf_counter()
    r = play(sub, settings, scenario, informed=True)
    replay["informed oracle"] = emit({"section": "replay", "pursuer": "informed oracle", **outcome_row(r),
                                      "wall_s": time.perf_counter() - t1})
    if available() and args.ipopt_games > 0 and out_rows.numel() > 0:
        from benchmarks.peers.peer_strategy import PeerStrategy

        pick = np.random.default_rng(args.seed + 1).choice(out_rows.numel(), size=min(args.ipopt_games,
                                                                                        out_rows.numel()), replace=False)
        t1 = time.perf_counter()
        peer = PeerStrategy("pursuer", "rhc", settings, scenario, inner=IpoptInner())
        r = play(sub[torch.as_tensor(np.sort(pick))], settings, scenario, pursuer=peer)
        replay["IPOPT peer"] = emit({"section": "replay", "pursuer": "CasADi/IPOPT peer (same loop)",
                                     **outcome_row(r), "wall_s": time.perf_counter() - t1})
    wall = time.perf_counter() - t_start
    md = markdown(meta, loop_rows, cmp_rows, dec_rows, summary, game_row, replay, wall, M, args)
    print("\n" + md)
    if args.doc is not None:
        args.doc.parent.mkdir(parents=True, exist_ok=True)
        args.doc.write_text(md)
    return 0


def markdown(meta, loop_rows, cmp_rows, dec_rows, summary, game_row, replay, wall, M, args) -> str:
    f = fmt
    pct = lambda v: f"{100 * v[0]:.1f}% [{100 * v[1]:.1f}, {100 * v[2]:.1f}]"  # noqa: E731
    L = ["# P_r's stalls: the game or the solver?", "",
         "Generated by `benchmarks/diagnose_stalls.py`; do not edit by hand.", "",
         f"- command: `{meta['command']}`", f"- seed: {meta['seed']}",
         f"- commit: `{meta['commit']}`" + (" (uncommitted changes)" if meta["dirty"] else ""),
         f"- wall time: {wall:.0f} s (load average {meta['load_avg'][0]:.1f}, one thread)",
         f"- suite: `{Path(meta['suite']).relative_to(REPO) if Path(meta['suite']).is_relative_to(REPO) else meta['suite']}`"
         f" (its scenarios and true-rho draws), P_r at Q = {', '.join(str(q) for q in meta['Q'])} x the scenario's "
         "uncertainty mask against E_o; pursuer settings: " + (json.dumps(meta["settings"]) if meta["settings"]
                                                               else "defaults"),
         "", "Intervals: 95% Clopper-Pearson for shares, t-intervals for means.", "",
         "## 1. Closed loop: P_r against E_o", "",
         "| Q | games | capture | pursuer collision | timeout | P_r decisions decided by the tie rule |",
         "|---|---|---|---|---|---|"]
    for r in loop_rows:
        tied = pct(r["tied"]) + f" of {r['decisions']}" if "tied" in r else "-"
        L.append(f"| {r['Q']} | {r['n']} | {pct(r['capture'])} | {pct(r['pursuer_collision'])} | {pct(r['timeout'])} "
                 f"| {tied} |")
    if cmp_rows:
        L += ["", "The same games with P_r's settings changed (paired by game; difference changed - base in "
              "percentage points with Newcombe's hybrid score interval, games taken as independent pairs; exact "
              "McNemar p):", "", "| change | Q | timeout | capture | pursuer collision |", "|---|---|---|---|---|"]
        for r in cmp_rows:
            cells = []
            for name in ("timeout", "capture", "pursuer_collision"):
                c = r[name]
                d = c["difference"]
                cells.append(f"{100 * c['base']:.1f}% -> {100 * c['changed']:.1f}%: {100 * d[0]:+.1f} "
                             f"[{100 * d[1]:+.1f}, {100 * d[2]:+.1f}] pp, p = {c['mcnemar_p']:.2g}")
            L.append(f"| `{r['change']}` | {r['Q']} | " + " | ".join(cells) + " |")
    if dec_rows is None:
        L.append("")
        return "\n".join(L)
    L += ["", f"## 2. {M} stalled decisions decided again, scored by the game's own value", "",
          "The pursuer's value `J(u, BR_E(u)) + R(u)` in his model (nominal obstacle), one shared best response "
          "(SLSQP from a rich start set). 'Better' = lower by more than 1e-3 relative (floor 0.1) than the "
          "expert's decision as in the closed loop (warm).", "",
          "| solver | feasible | mean value | better than the expert | mean improvement where better |",
          "|---|---|---|---|---|"]
    for r in dec_rows:
        b = pct(r["better_than_expert"]) if "better_than_expert" in r else "-"
        imp = f(r["improvement_where_better"]) if r.get("improvement_where_better") is not None else "-"
        L.append(f"| {r['solver']} | {pct(r['feasible'])} | {f(r['value_mean'])} | {b} | {imp} |")
    L += [f"| **any solver (straight pursuit excluded)** | | | **{pct(summary['better_than_expert'])}** | |", ""]
    g = game_row
    L += ["## 3. The game's side at the same states", "",
          f"Mean state time {f(g['t_mean'])} s. Against the evader's planned endpoint of the expert's decision:", "",
          "| plan | J | risk R (time from t = 0, the paper) | risk R (time from the decision, `risk_time: horizon`) |",
          "|---|---|---|---|",
          f"| expert | {f(g['expert_J'])} | {f(g['expert_R'])} | - |",
          f"| straight pursuit | {f(g['pursuit_J'])} | {f(g['pursuit_R'])} | {f(g['pursuit_R_horizon'])} |", "",
          f"Straight pursuit would gain {f(g['pursuit_J_gain'])} in J and cost {f(g['pursuit_R_cost'])} in risk; "
          f"the risk cost exceeds the gain at {pct(g['pursuit_R_cost_exceeds_J_gain'])} of the states. With the "
          f"sensitivity's time counted from the decision the cost would be {f(g['pursuit_R_horizon_cost'])} "
          f"(exceeding the gain at {pct(g['pursuit_R_horizon_cost_exceeds_J_gain'])}); the median ratio of the "
          f"two risks of the pursuit plan is {g['R_absolute_over_horizon_median']:.3g} "
          "(`S_g = 2 t (x_p - x_w)`: the risk grows like t^2).", "",
          "## 4. The timed-out games again, from t = 0", "",
          "| pursuer | games | capture | pursuer collision | timeout |", "|---|---|---|---|---|"]
    for name, r in replay.items():
        L.append(f"| {name} | {r['n']} | {pct(r['capture'])} | {pct(r['pursuer_collision'])} | {pct(r['timeout'])} |")
    L.append("")
    return "\n".join(L)


if __name__ == "__main__":
    sys.exit(main())
