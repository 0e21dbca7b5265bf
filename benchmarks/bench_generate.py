"""Decisions/s of ``learngame generate`` (and the label chatter of its pursuer data), optionally against
another git commit in the same run.

Each measurement is one worker subprocess that imports ``learngame.jobs.generate`` from a source tree (this
checkout, or ``--against COMMIT`` checked out with ``git worktree add`` into a temporary folder and put
first on ``PYTHONPATH``) and runs ``generate`` on that tree's ``configs/generate.yaml`` in-process with
``episodes = batch_size = --batch-size`` (one chunk) plus ``--set`` overrides, one thread, no progress bar.
Workers for the two trees alternate ``--reps`` times. Decisions = 2 x recorded steps (one pursuer and one
evader decision per step); the rate is decisions / wall time of the ``generate`` call.

Chatter (from the generated dataset, ``learngame.evaluation.imitation``'s definition, reused): with
``expert_turns`` the angle between each command and the previous / next one of the same episode,
``chatter`` = share of decisions with ``max(prev, next) > CHATTER_DEG`` (30 deg; ``expert_chatter_frac``),
``chatter_prev`` = share with ``prev > CHATTER_DEG`` (turning from the previous decision), each with a
Clopper-Pearson 95% interval (decisions of one episode are correlated, so read them as descriptive).

    python benchmarks/bench_generate.py --batch-size 16 --set game.scenario.t_max=4
    python benchmarks/bench_generate.py --batch-size 32 --against main --reps 2
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def worker(root: Path, batch: int, overrides: list[str], out_json: Path) -> None:
    """Run ``generate`` from the tree ``root`` (already first on ``sys.path``) and write the measurement."""
    import time

    import torch

    torch.set_num_threads(1)
    import learngame
    from learngame.data.records import load_dataset
    from learngame.evaluation.imitation import CHATTER_DEG, expert_turns
    from learngame.jobs.generate import generate, load_generate_config

    with tempfile.TemporaryDirectory() as tmp:
        cfg_path = root / "configs" / "generate.yaml"
        over = [f"episodes={batch}", f"batch_size={batch}", f"out={tmp}/data", "progress=false", *overrides]
        cfg = load_generate_config(cfg_path, over)
        t0 = time.perf_counter()
        generate(cfg)
        wall = time.perf_counter() - t0
        data = load_dataset(f"{tmp}/data")
        steps = int(data.batch_size[0])
        res = {"root": str(root), "learngame_file": learngame.__file__, "batch_size": batch, "overrides": overrides,
               "config_sha256": hashlib.sha256(cfg_path.read_bytes()).hexdigest()[:12], "steps": steps,
               "decisions": 2 * steps, "wall_s": wall, "decisions_per_s": 2 * steps / wall, "chatter_deg": CHATTER_DEG}
        row = data["episode"]
        # issue 22's states: decisions the Gauss-Seidel tie rule decided (this tree's 'tied' output, if it has
        # one), the evader inside the pursuer's reach (gap < (u_c - v_c) N dt + eps), exactly axis-aligned lines of
        # sight; and the timeouts of the P_r episodes (Q != 0)
        keys = data["pursuer"].keys()
        for player in ("pursuer", "evader"):
            if "tied" in data[player].keys():
                res[f"{player}_tied_k"] = int(data[player, "tied"].sum())
        info = data["pursuer", "info"]
        d = info["x_e"] - info["x_p"]
        N = data["pursuer", "lookahead"].shape[1] if "lookahead" in keys else 10
        reach = (info["u_c"] - info["v_c"]) * N * info["dt"] + info["eps"]
        res["reachable_k"] = int((torch.linalg.vector_norm(d, dim=-1) < reach).sum())
        res["axis_aligned_k"] = int(((d == 0).any(-1)).sum())
        first = torch.ones_like(row, dtype=torch.bool)  # one row per episode (its first decision)
        first[1:] = row[1:] != row[:-1]
        qs = data["params", "Q"].flatten(1).abs().amax(-1) > 0
        res["pr_episodes"] = int((qs & first).sum())
        res["pr_timeouts"] = int((qs & first & (data["outcome"] == 4)).sum())
        for player in ("pursuer", "evader"):
            prev, nxt = expert_turns(data[player, "action"], row)
            res[f"{player}_chatter_k"] = int((torch.maximum(prev, nxt) > CHATTER_DEG).sum())
            res[f"{player}_chatter_prev_k"] = int((prev > CHATTER_DEG).sum())
            res[f"{player}_turn_deg_mean"] = float(prev.mean())
        out_json.write_text(json.dumps(res))


def run_worker(root: Path, batch: int, overrides: list[str]) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "res.json"
        env = dict(os.environ, PYTHONPATH=str(root) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", str(root), "--batch-size", str(batch),
               "--out-json", str(out)] + [a for o in overrides for a in ("--set", o)]
        subprocess.run(cmd, env=env, check=True, cwd=tmp)
        res = json.loads(out.read_text())
    if not Path(res["learngame_file"]).resolve().is_relative_to(root.resolve()):
        raise RuntimeError(f"worker for {root} imported learngame from {res['learngame_file']}")
    return res



def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--batch-size", type=int, default=16, help="episodes stepped together (= episodes, one chunk)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], help="generate.yaml override key=value")
    ap.add_argument("--against", default=None, help="another git commit/branch (or an existing checkout's folder) to measure in the same run")
    ap.add_argument("--reps", type=int, default=1, help="interleaved repetitions per tree")
    ap.add_argument("--worker", type=Path, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--out-json", type=Path, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker is not None:
        worker(args.worker, args.batch_size, args.overrides, args.out_json)
        return 0
    sys.path.insert(0, str(REPO))
    from benchmarks.peers.stats import fmt, paired_log_ratio_ci, proportion_ci, rate_ci
    from benchmarks.peers.trees import comparison_trees, git_head

    head = git_head(REPO)
    dirty = bool(subprocess.run(["git", "-C", str(REPO), "status", "--porcelain"], capture_output=True,
                                text=True).stdout.strip())
    print(json.dumps({"meta": {"current_head": head, "current_dirty": dirty, "argv": sys.argv[1:],
                               "load_avg": os.getloadavg()}}), flush=True)
    with comparison_trees(REPO, args.against, "bench-generate-") as trees:
        runs: dict[str, list[dict]] = {k: [] for k in trees}
        for _ in range(args.reps):
            for name, root in trees.items():
                r = run_worker(root, args.batch_size, args.overrides)
                r["tree"] = name
                print(json.dumps(r), flush=True)
                runs[name].append(r)
    rows = []
    for name, rs in runs.items():
        per = [r["wall_s"] / r["decisions"] for r in rs]
        n = sum(r["steps"] for r in rs)
        row = {"tree": name, "reps": len(rs), "decisions": rs[0]["decisions"], "decisions_per_s": rate_ci(per),
               "pursuer_chatter": proportion_ci(sum(r["pursuer_chatter_k"] for r in rs), n),
               "pursuer_chatter_prev": proportion_ci(sum(r["pursuer_chatter_prev_k"] for r in rs), n),
               "evader_chatter": proportion_ci(sum(r["evader_chatter_k"] for r in rs), n),
               "reachable": proportion_ci(sum(r["reachable_k"] for r in rs), n),
               "axis_aligned": proportion_ci(sum(r["axis_aligned_k"] for r in rs), n),
               "pr_timeouts": proportion_ci(sum(r.get("pr_timeouts", 0) for r in rs), sum(r.get("pr_episodes", 0)
                                                                                          for r in rs))}
        if all("pursuer_tied_k" in r for r in rs):
            row["pursuer_tied"] = proportion_ci(sum(r["pursuer_tied_k"] for r in rs), n)
        if name != "current":
            # paired by repetition (interleaved): geometric mean of (this tree's time / current's) per decision
            row["speedup_current_vs_this"] = paired_log_ratio_ci(per, [r["wall_s"] / r["decisions"] for r in runs["current"]])
        rows.append(row)
        print(json.dumps({"summary": row}, default=float), flush=True)
    print("\n| tree | B | decisions | decisions/s | pursuer chatter (prev or next > 30 deg) | pursuer turns > 30 deg "
          "from previous | evader chatter | P_r timeouts (episodes) | pursuer decisions by the tie rule | evader "
          "within reach | axis-aligned LOS | current / this |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        sp = fmt(r["speedup_current_vs_this"]) + "x" if "speedup_current_vs_this" in r else "-"
        tied = fmt(r["pursuer_tied"]) if "pursuer_tied" in r else "-"
        print(f"| {r['tree']} | {args.batch_size} | {r['decisions']} | {fmt(r['decisions_per_s'])} | "
              f"{fmt(r['pursuer_chatter'])} | {fmt(r['pursuer_chatter_prev'])} | {fmt(r['evader_chatter'])} | "
              f"{fmt(r['pr_timeouts'])} | {tied} | {fmt(r['reachable'])} | {fmt(r['axis_aligned'])} | {sp} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
