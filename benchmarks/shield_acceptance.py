"""Issue 20's acceptance criteria for the safety shield, checked on the evaluation harness's own output.

The numbers are the harness's (one evaluation path: ``learngame evaluate``, the report's *Safety shield*
section, :mod:`learngame.evaluation.shield_report`); this script only reads them and says, criterion by
criterion, whether they meet the issue:

- the shielded E_d evaders: own collisions 0 in every pairing (the 95% upper bound reported), capture rate not
  worse than the unshielded one's beyond its interval (the paired difference's 95% interval reaches 0 or below:
  for an evader, more captures are worse);
- the shielded pursuers: no game in which he entered his nominal obstacle at a referee sample, no
  nominal-constraint collision, no played command that broke the look-ahead check where a safe heading existed;
  his true-obstacle collisions split into nominal-constraint / rho != rho_bar (reported);
- latency at batch 1: the expert's median decision >= 10x the shield's own median time (``fallback: project``).

Either plays a suite (default: configs/eval/shield.yaml, the default suite's shield blocks on its episodes) or
reads a finished run (``--results runs/eval-default/results.json``: the default suite's, the report of
record). Prints one JSON row per check and a markdown table; exit status 1 if a check fails. ``--figures DIR``
also draws, for the first episodes where the shield changed the outcome, the game without and with it (the
episode replayed alone, the replaced decisions marked).

    python benchmarks/shield_acceptance.py [--suite shield | --results FILE] [--out FILE] [--figures DIR]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LATENCY_RATIO = 10.0
"""The issue's bound: the expert's batch-1 decision over the shield's own time."""


def checks(shield: list[dict[str, Any]], latency: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (criterion, row of the shield section): ``ok`` and the numbers it rests on."""
    out = []

    def add(criterion: str, r: dict[str, Any], ok: bool, value: str) -> None:
        out.append({"criterion": criterion, "shielded": r["shielded"], "opponent": r.get("opponent", ""),
                    "ok": bool(ok), "value": value})

    for r in shield:
        n = r["episodes"]
        if r["player"] == "evader":
            add("own collisions 0", r, r["own_collision_shielded_k"] == 0,
                f"{r['own_collision_shielded_k']} of {n}, rate {r['own_collision_shielded_rate']:.3f} "
                f"[{r['own_collision_shielded_lo']:.3f}, {r['own_collision_shielded_hi']:.3f}] "
                f"(unshielded {r['own_collision_base_k']})")
            lo = r["capture_diff_lo"]
            add("capture not worse beyond its interval", r, r["capture_note"] != "" or lo <= 0,
                r["capture_note"] or f"{r['capture_diff']:+.3f} [{lo:+.3f}, {r['capture_diff_hi']:+.3f}]")
        else:
            add("never inside his nominal obstacle", r, r["nominal_violation_shielded_k"] == 0,
                f"{r['nominal_violation_shielded_k']} of {n} (unshielded {r['nominal_violation_base_k']})")
            add("nominal-constraint collisions 0", r, r["nominal_constraint_shielded_k"] == 0,
                f"{r['nominal_constraint_shielded_k']} of {n}; rho != rho_bar {r['rho_mismatch_shielded_k']} "
                f"(unshielded: {r['nominal_constraint_base_k']} / {r['rho_mismatch_base_k']})")
        add("look-ahead check kept where a heading was safe", r, r["unsafe_decisions"] == 0,
            f"{r['unsafe_decisions']} broken, {r['empty_decisions']} without a safe heading, of {r['decisions']}")
    for r in latency:
        if not r.get("expert"):
            continue  # the pair names no expert to compare with
        ratio = r.get("expert_over_added_batch1", float("nan"))
        add(f"batch-1 latency: expert / shield >= {LATENCY_RATIO:g}x", r, math.isfinite(ratio) and ratio >= LATENCY_RATIO,
            f"{ratio:.1f}x ({r.get('expert')}: {1e6 * r.get('expert_batch1_median', float('nan')):.0f} us, shield "
            f"{1e6 * r.get('added_batch1_median', float('nan')):.0f} us)")
    return out


def figures(res, folder: Path, per_player: int = 1) -> list[str]:
    """Episodes where the shield changed the outcome (its own collision avoided), without and with it."""
    from learngame.evaluation.shield_report import SUFFIX
    from learngame.game.events import Outcome
    from learngame.plotting.scene import episode_figure
    from learngame.rollout import Record, rollout

    written: list[str] = []
    done = {"pursuer": 0, "evader": 0}
    for r in res.shield:
        me = r["player"]
        if done[me] >= per_player:
            continue
        other = "evader" if me == "pursuer" else "pursuer"
        pa = (r["shielded"], r["opponent"]) if me == "pursuer" else (r["opponent"], r["shielded"])
        pb = (r["base"], r["opponent"]) if me == "pursuer" else (r["opponent"], r["base"])
        bad = Outcome.pursuer_collision if me == "pursuer" else Outcome.evader_collision
        a, b = res.episodes_of(*pa), res.episodes_of(*pb)
        changed = ((b["outcome"] == bad) & (a["outcome"] != bad) & (a[f"shield_interventions_{SUFFIX[me]}"] > 0))
        for e in changed.nonzero()[:, 0].tolist():
            one = res.scenarios.params[e:e + 1]
            runs = []
            for label in (r["base"], r["shielded"]):
                mine = res.entries[me][label].make(res.config)
                opp = res.entries[other][r["opponent"]].make(res.config)
                pair = (mine, opp) if me == "pursuer" else (opp, mine)
                shielded = label == r["shielded"]
                runs.append(rollout(one, *pair, record=Record(state=True, outputs=(me,) if shielded else ())))
            if int(runs[0].outcome[0]) != bad or int(runs[1].outcome[0]) == bad:
                continue  # alone at batch 1 the float32 policy rounds differently: not the same game
            for res_one, label in zip(runs, ("unshielded", "shielded")):
                fr = res_one.frames()
                fig = episode_figure(fr, one, 0, risk=False, title=f"{label} {r['base']} vs {r['opponent']}, episode "
                                     f"{e}: {Outcome(int(res_one.outcome[0])).name}")
                if label == "shielded":
                    iv = fr[me, "intervened"][0] & fr["valid"][0]
                    pos = fr["x_p" if me == "pursuer" else "x_e"][0][iv].numpy()
                    ax = fig.axes[0]
                    ax.scatter(pos[:, 0], pos[:, 1], marker="x", s=18, color="tab:orange", zorder=5,
                               label=f"shield intervened ({int(iv.sum())} decisions)")
                    ax.legend(loc="upper left", fontsize=7, frameon=False)
                stem = f"{me}_{r['base']}_vs_{r['opponent']}".replace(" ", "_").replace("(", "").replace(")", "")
                path = folder / f"{stem}_{label}.png"
                folder.mkdir(parents=True, exist_ok=True)
                fig.savefig(path, dpi=110)
                written.append(str(path))
            done[me] += 1
            break
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group()
    src.add_argument("--suite", default="shield", help="suite to play (name in configs/eval or a YAML path)")
    src.add_argument("--results", metavar="FILE", help="results.json of a finished `learngame evaluate` run")
    ap.add_argument("--run", metavar="DIR", help="run folder of the evaluation played here (report.md, ...)")
    ap.add_argument("--out", metavar="FILE", help="also write the checks as JSON")
    ap.add_argument("--figures", metavar="DIR", help="draw episodes where the shield changed the outcome")
    ap.add_argument("--progress", action="store_true")
    args = ap.parse_args(argv)
    if args.results:
        if args.figures:
            ap.error("--figures needs the games: play a --suite")
        data = json.loads(Path(args.results).read_text())
        shield, latency, source = data.get("shield", []), data.get("shield_latency", []), args.results
        res = None
    else:
        import learngame
        from learngame.evaluation.shield_report import latency as shield_latency

        res = learngame.evaluate(args.suite, out=args.run, progress=args.progress)
        shield, latency, source = res.shield, shield_latency(res), f"learngame.evaluate({args.suite!r})"
    if not shield:
        print(f"{source}: no shield rows (the suite has no `shield` pairs)", file=sys.stderr)
        return 1
    rows = checks(shield, latency)
    for row in rows:
        print(json.dumps(row))
    print(f"\nAcceptance of issue 20 on {source}:\n")
    print("| criterion | shielded | opponent | ok | value |")
    print("|---|---|---|---|---|")
    for row in rows:
        print(f"| {row['criterion']} | {row['shielded']} | {row['opponent']} | {'yes' if row['ok'] else '**NO**'} | "
              f"{row['value']} |")
    if args.figures and res is not None:
        print("\nfigures:", ", ".join(figures(res, Path(args.figures))))
    if args.out:
        Path(args.out).write_text(json.dumps({"source": source, "checks": rows}, indent=2) + "\n")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
