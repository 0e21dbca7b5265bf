"""Issue 20's acceptance numbers for the safety shield, on the default evaluation suite's episodes, paired.

The default suite (configs/eval/default.yaml: 8 paper cases + 56 sampled scenarios, K = 2 true-rho draws,
128 episodes) is built with the harness's own functions (``load_suite``, ``build_scenarios``) and played with
the rollout engine (:func:`learngame.rollout.rollout`, one batched rollout per opponent with the shielded and
unshielded variants side by side in a :class:`~learngame.rollout.RowSplit`), so every variant plays the same
games. Until the harness reports shielded entries itself (issue 20, item 4), this script is that report:

- shielded learned E_d evaders (``shielded:checkpoint:checkpoints/evader_ed_{dagger,finetuned}.pt``) against
  the main block's pursuers: own collisions (``evader_collision``, and any referee sample inside the true
  obstacle) with their 95% interval, capture rate shielded vs unshielded (paired: cluster bootstrap over
  scenarios, BCa, and exact McNemar), the intervention rate (cluster bootstrap of the ratio);
- shielded learned pursuers (``..._risk_{dagger,finetuned}.pt``) against the main block's evaders: violations
  of his NOMINAL constraint at any referee sample (and of the look-ahead check on every shielded decision),
  true-obstacle collisions split into ``nominal_constraint`` and ``rho_mismatch`` causes
  (:func:`learngame.shield.collision_causes`), paired collision and capture differences, intervention rate.

Prints one JSON row per pairing and markdown tables; ``--out FILE`` also writes the rows.

    python benchmarks/shield_acceptance.py [--players evader pursuer] [--margin 0.02] [--lookahead 10] [--out F]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from learngame.evaluation import metrics as M  # noqa: E402
from learngame.evaluation.config import load_suite  # noqa: E402
from learngame.evaluation.suite import build_scenarios  # noqa: E402
from learngame.game.events import Outcome  # noqa: E402
from learngame.rollout import Record, RowSplit, rollout  # noqa: E402
from learngame.shield import ConstraintMonitor, collision_causes  # noqa: E402
from learngame.shield.strategy import FALLBACK_NAMES  # noqa: E402
from learngame.strategies.registry import make_strategy  # noqa: E402

EVADERS = {"learned E_d (DAgger)": "checkpoints/evader_ed_dagger.pt",
           "learned E_d (fine-tuned)": "checkpoints/evader_ed_finetuned.pt"}
PURSUERS = {"learned P (DAgger)": "checkpoints/pursuer_risk_dagger.pt",
            "learned P (fine-tuned)": "checkpoints/pursuer_risk_finetuned.pt"}
MAIN_PURSUERS = {"P_r": "rhc", "learned P (DAgger)": "checkpoint:checkpoints/pursuer_risk_dagger.pt",
                 "learned P (BC)": "checkpoint:checkpoints/pursuer_risk_bc.pt",
                 "learned P (fine-tuned)": "checkpoint:checkpoints/pursuer_risk_finetuned.pt",
                 "pure pursuit": "pure_pursuit"}
MAIN_EVADERS = {"E_o": "rhc", "E_d": "deceptive", "learned E_o (DAgger)": "checkpoint:checkpoints/evader_eo_dagger.pt",
                "learned E_o (BC)": "checkpoint:checkpoints/evader_eo_bc.pt",
                "learned E_d (DAgger)": "checkpoint:checkpoints/evader_ed_dagger.pt",
                "learned E_d (BC)": "checkpoint:checkpoints/evader_ed_bc.pt",
                "learned E_d (fine-tuned)": "checkpoint:checkpoints/evader_ed_finetuned.pt"}


def _ratio_ci(num: np.ndarray, den: np.ndarray, seed: int) -> list[float]:
    """95% cluster-bootstrap (percentile) interval of ``sum(num) / sum(den)`` over scenarios (rows)."""
    from scipy.stats import bootstrap

    if num.sum() == 0:
        return [0.0, 0.0]
    res = bootstrap((num, den), lambda a, b, axis=-1: a.sum(axis) / b.sum(axis), paired=True, vectorized=True,
                    n_resamples=2000, method="percentile", random_state=np.random.default_rng(seed))
    return [float(res.confidence_interval.low), float(res.confidence_interval.high)]


def _rate(x: torch.Tensor, S: int, K: int) -> dict:
    r = M.rate(x.reshape(S, K).numpy())
    return {"k": r["k"], "n": r["n"], "rate": r["rate"], "ci95": [r["lo"], r["hi"]]}


def _paired(a: torch.Tensor, b: torch.Tensor, S: int, K: int, seed: int) -> dict:
    d = M.paired_difference(a.reshape(S, K).numpy(), b.reshape(S, K).numpy(), 2000, seed)
    m = M.mcnemar_exact(a.numpy(), b.numpy())
    return {"shielded": float(a.double().mean()), "unshielded": float(b.double().mean()), "diff": d["diff"],
            "ci95": [d["lo"], d["hi"]], "mcnemar_p": m["p"], "discordant": m["n10"] + m["n01"]}


def _interventions(strat, S: int, K: int, seed: int) -> tuple[dict, object]:
    """Intervention rate of a shielded strategy over its ``S K`` episode rows (cluster bootstrap), and its events."""
    c = strat.log.counts()
    dec, inter = c["decisions"].numpy().reshape(S, K).sum(1), c["interventions"].numpy().reshape(S, K).sum(1)
    ev = strat.log.events()
    by = {FALLBACK_NAMES[int(k)]: int((ev["fallback"] == k).sum()) for k in ev["fallback"].unique()}
    return {"decisions": int(dec.sum()), "interventions": int(inter.sum()), "rate": float(inter.sum() / dec.sum()),
            "ci95": _ratio_ci(inter.astype(float), dec.astype(float), seed),
            "episodes_with_intervention": int((c["interventions"] > 0).sum()), "by_fallback": by}, ev


def _shield(player: str, ckpt: str, args) -> object:
    settings = {"margin": args.margin, "lookahead": args.lookahead, "fallback": args.fallback}
    return make_strategy(player, f"shielded:checkpoint:{ckpt}", settings)


def evader_rows(params, S: int, K: int, args) -> list[dict]:
    E = params.batch_size[0]
    rows = []
    members, names = [], []
    for name, ckpt in EVADERS.items():
        for shielded in (False, True):
            strat = _shield("evader", ckpt, args) if shielded else make_strategy("evader", f"checkpoint:{ckpt}")
            members.append(strat)
            names.append((name, shielded))
    P = len(members)
    big = torch.cat([params] * P)
    for p_name, p_spec in MAIN_PURSUERS.items():
        t0 = time.perf_counter()
        fresh = [(_shield("evader", EVADERS[n], args) if sh else make_strategy("evader", f"checkpoint:{EVADERS[n]}"))
                 for n, sh in names]
        split = RowSplit("evader", [(f"{n}{' shielded' if sh else ''}", s, torch.arange(j * E, (j + 1) * E))
                                    for j, ((n, sh), s) in enumerate(zip(names, fresh))])
        res = rollout(big, make_strategy("pursuer", p_spec), split, progress=args.progress and f"vs {p_name}")
        wall = time.perf_counter() - t0
        out = res.final
        for j in range(0, P, 2):
            base, sh = out[j * E:(j + 1) * E], out[(j + 1) * E:(j + 2) * E]
            name = names[j][0]
            iv, ev = _interventions(fresh[j + 1], S, K, args.seed)
            margin_ok = bool((ev["clearance"][ev["fallback"] != 2] >= args.margin - 1e-9).all()) if ev.shape[0] else True
            row = {
                "part": "evader", "evader": name, "pursuer": p_name, "episodes": E, "wall_s": wall,
                "own_collisions_shielded": _rate(sh["outcome"] == Outcome.evader_collision, S, K),
                "own_collisions_unshielded": _rate(base["outcome"] == Outcome.evader_collision, S, K),
                "inside_true_obstacle_at_a_sample_shielded": _rate(sh["clear_e"] < 0, S, K),
                "min_clearance_shielded": float(sh["clear_e"].min()),
                "capture": _paired(sh["outcome"] == Outcome.capture, base["outcome"] == Outcome.capture, S, K, args.seed),
                "pursuer_collision": _paired(sh["outcome"] == Outcome.pursuer_collision,
                                             base["outcome"] == Outcome.pursuer_collision, S, K, args.seed),
                "evader_collision": _paired(sh["outcome"] == Outcome.evader_collision,
                                            base["outcome"] == Outcome.evader_collision, S, K, args.seed),
                "interventions": iv, "applied_clearance_ge_margin_where_a_safe_heading_exists": margin_ok,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def pursuer_rows(params, S: int, K: int, args) -> list[dict]:
    E = params.batch_size[0]
    rows = []
    names = [(n, sh) for n in PURSUERS for sh in (False, True)]
    P = len(names)
    big = torch.cat([params] * P)
    for e_name, e_spec in MAIN_EVADERS.items():
        t0 = time.perf_counter()
        fresh = [(_shield("pursuer", PURSUERS[n], args) if sh else make_strategy("pursuer", f"checkpoint:{PURSUERS[n]}"))
                 for n, sh in names]
        split = RowSplit("pursuer", [(f"{n}{' shielded' if sh else ''}", s, torch.arange(j * E, (j + 1) * E))
                                     for j, ((n, sh), s) in enumerate(zip(names, fresh))])
        mon = ConstraintMonitor(big)
        res = rollout(big, split, make_strategy("evader", e_spec), observers=[mon],
                      progress=args.progress and f"vs {e_name}")
        wall = time.perf_counter() - t0
        causes = collision_causes(res.final["outcome"], mon)
        for j in range(0, P, 2):
            b_sl, s_sl = slice(j * E, (j + 1) * E), slice((j + 1) * E, (j + 2) * E)
            base, sh = res.final[b_sl], res.final[s_sl]
            cb, cs = causes[b_sl], causes[s_sl]
            iv, ev = _interventions(fresh[j + 1], S, K, args.seed)
            lookahead_ok = bool((ev["clearance"][ev["fallback"] != 2] >= args.margin - 1e-9).all()) if ev.shape[0] else True
            row = {
                "part": "pursuer", "pursuer": names[j][0], "evader": e_name, "episodes": E, "wall_s": wall,
                "nominal_violations_shielded": _rate(cs["nominal_violation"], S, K),
                "nominal_violations_unshielded": _rate(cb["nominal_violation"], S, K),
                "min_nominal_clearance_shielded": float(mon.nominal_min[s_sl].min()),
                "lookahead_check_held_on_every_shielded_decision": lookahead_ok,
                "empty_safe_set_decisions": int((ev["fallback"] == 2).sum()),
                "collisions_shielded": {"total": _rate(cs["pursuer_collision"], S, K),
                                        "nominal_constraint": _rate(cs["nominal_constraint"], S, K),
                                        "rho_mismatch": _rate(cs["rho_mismatch"], S, K)},
                "collisions_unshielded": {"total": _rate(cb["pursuer_collision"], S, K),
                                          "nominal_constraint": _rate(cb["nominal_constraint"], S, K),
                                          "rho_mismatch": _rate(cb["rho_mismatch"], S, K)},
                "pursuer_collision": _paired(cs["pursuer_collision"], cb["pursuer_collision"], S, K, args.seed),
                "capture": _paired(sh["outcome"] == Outcome.capture, base["outcome"] == Outcome.capture, S, K, args.seed),
                "interventions": iv,
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def figures(params, folder: Path, args) -> list[str]:
    """One episode each where the shield changes the outcome: the learned E_d (DAgger) evader against the
    fine-tuned pursuer (she hits the obstacle unshielded), the learned pursuer (DAgger) against E_o (he enters
    his nominal obstacle unshielded); unshielded and shielded side by side, interventions marked."""
    import matplotlib

    matplotlib.use("Agg")
    from learngame.plots import episode_figure

    folder.mkdir(parents=True, exist_ok=True)
    cases = [("evader", EVADERS["learned E_d (DAgger)"], "checkpoint:checkpoints/pursuer_risk_finetuned.pt",
              Outcome.evader_collision, "ed_dagger_vs_finetuned_p"),
             ("pursuer", PURSUERS["learned P (DAgger)"], "rhc", Outcome.pursuer_collision, "p_dagger_vs_eo")]
    written = []
    for player, ckpt, opp, bad, stem in cases:
        def play(p, shielded, record=False, ckpt=ckpt, player=player, opp=opp):
            me = _shield(player, ckpt, args) if shielded else make_strategy(player, f"checkpoint:{ckpt}")
            other = make_strategy("evader" if player == "pursuer" else "pursuer", opp)
            pair = (me, other) if player == "pursuer" else (other, me)
            rec = Record(state=True, outputs=(player,)) if record else None
            mon = ConstraintMonitor(p)
            return rollout(p, *pair, record=rec, observers=[mon]), mon
        (base, mon_b), (shl, _) = play(params, False), play(params, True)
        hit = (base.outcome == bad) & (shl.outcome != bad)
        if player == "pursuer":
            hit &= collision_causes(base.outcome, mon_b)["nominal_constraint"]
        idx = hit.nonzero()[:, 0]
        if idx.numel() == 0:
            continue
        e = int(idx[0])
        one = params[e:e + 1]
        for shielded in (False, True):
            res, _ = play(one, shielded, record=True)
            fr = res.frames()
            who = "evader" if player == "evader" else "pursuer"
            fig = episode_figure(fr, one, 0, risk=False, title=f"{'shielded' if shielded else 'unshielded'} "
                                 f"{Path(ckpt).stem} ({who}), episode {e}: {Outcome(int(res.outcome[0])).name}")
            if shielded:
                iv = fr[who, "intervened"][0] & fr["valid"][0]
                pos = fr["x_e" if who == "evader" else "x_p"][0][iv].numpy()
                ax = fig.axes[0]
                ax.scatter(pos[:, 0], pos[:, 1], marker="x", s=18, color="tab:orange", zorder=5,
                           label=f"shield intervened ({int(iv.sum())} decisions)")
                ax.legend(loc="upper left", fontsize=7, frameon=False)
            path = folder / f"{stem}_{'shielded' if shielded else 'unshielded'}.png"
            fig.savefig(path, dpi=110)
            written.append(str(path))
    return written


def _ci(x: dict) -> str:
    return f"{x['rate']:.3f} [{x['ci95'][0]:.3f}, {x['ci95'][1]:.3f}]"


def _pd(x: dict) -> str:
    return f"{x['diff']:+.3f} [{x['ci95'][0]:+.3f}, {x['ci95'][1]:+.3f}] (p={x['mcnemar_p']:.2g})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--players", nargs="+", default=["evader", "pursuer"], choices=["evader", "pursuer"])
    ap.add_argument("--suite", default="default", help="evaluation suite whose episodes are played")
    ap.add_argument("--margin", type=float, default=0.02)
    ap.add_argument("--lookahead", type=int, default=10)
    ap.add_argument("--fallback", default="project", choices=["project", "rhc"])
    ap.add_argument("--seed", type=int, default=0, help="bootstrap seed")
    ap.add_argument("--progress", action="store_true")
    ap.add_argument("--out", metavar="FILE")
    ap.add_argument("--figures", metavar="DIR", help="also draw episodes where the shield changes the outcome")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    os.chdir(ROOT)  # checkpoint paths are relative to the repository
    t0 = time.perf_counter()
    load = " / ".join(f"{x:.1f}" for x in os.getloadavg())
    cfg = load_suite(args.suite)
    sc = build_scenarios(cfg)
    params, S, K = sc.params, sc.S, sc.K
    rows = []
    if "evader" in args.players:
        rows += evader_rows(params, S, K, args)
    if "pursuer" in args.players:
        rows += pursuer_rows(params, S, K, args)
    if args.figures:
        print("figures:", ", ".join(figures(params, Path(args.figures), args)))
    meta = {"suite": cfg.name, "seed": cfg.seed, "scenarios": S, "K": K, "episodes": S * K, "margin": args.margin,
            "lookahead": args.lookahead, "fallback": args.fallback, "load_at_start": load,
            "wall_s": time.perf_counter() - t0}
    print(json.dumps({"meta": meta}))
    ev = [r for r in rows if r["part"] == "evader"]
    if ev:
        print("\n| evader (shielded) | pursuer | own collisions shielded | unshielded | capture shielded - unshielded "
              "| pursuer collisions shielded - unshielded | intervention rate |")
        print("|---|---|---|---|---|---|---|")
        for r in ev:
            print(f"| {r['evader']} | {r['pursuer']} | {_ci(r['own_collisions_shielded'])} | "
                  f"{_ci(r['own_collisions_unshielded'])} | {_pd(r['capture'])} | {_pd(r['pursuer_collision'])} | "
                  f"{_ci(r['interventions'])} |")
    pu = [r for r in rows if r["part"] == "pursuer"]
    if pu:
        print("\n| pursuer (shielded) | evader | nominal violations shielded / unshielded | collisions shielded: total "
              "/ nominal-constraint / rho != rho_bar | unshielded: total / nominal-constraint / rho != rho_bar "
              "| collisions shielded - unshielded | capture shielded - unshielded | intervention rate |")
        print("|---|---|---|---|---|---|---|---|")
        for r in pu:
            cs, cb = r["collisions_shielded"], r["collisions_unshielded"]
            print(f"| {r['pursuer']} | {r['evader']} | {r['nominal_violations_shielded']['k']} / "
                  f"{r['nominal_violations_unshielded']['k']} | {_ci(cs['total'])} / {cs['nominal_constraint']['k']} / "
                  f"{cs['rho_mismatch']['k']} | {_ci(cb['total'])} / {cb['nominal_constraint']['k']} / "
                  f"{cb['rho_mismatch']['k']} | {_pd(r['pursuer_collision'])} | {_pd(r['capture'])} | "
                  f"{_ci(r['interventions'])} |")
    if args.out:
        Path(args.out).write_text(json.dumps({"meta": meta, "rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
