"""Expert generation, local vs Ray: episodes/s and decisions/s with 1 and 2 Ray workers, and Ray's overhead.

Each setting generates the same dataset (``configs/generate.yaml``: RHC pursuer vs RHC evader, ``--chunks``
chunks of ``--batch`` episodes, ``--set`` overrides) into a fresh folder, ``--reps`` times after one warm-up
run (which pays numba's cache load and, for Ray, the workers' start and imports; reported as ``cold_s``):

- ``local``: ``generate(cfg)`` in this process, one thread (what ``learngame generate`` does);
- ``ray-1`` / ``ray-2``: ``generate(cfg, backend=ray)`` on a local Ray instance started with ``num_cpus`` 1 /
  2, one task per chunk, one thread per task.

One local Ray instance per worker count; in each, local and Ray runs alternate (so both see the same load).
Rates are episodes (decisions = 2 x recorded steps) over the wall time of the ``generate`` call, with a 95%
t-interval of log time over the repetitions (``benchmarks/peers/stats.rate_ci``). "Outside play" is the time
per chunk not spent playing its games (``workers x wall - sum of the chunks' play times``, from their
``meta.json``): writing the chunk, plus for Ray scheduling, shipping the config and collecting the result.
Ray's overhead per chunk = outside play of ray-1 minus that of the local run it alternated with (t-interval
over the pairs); the bare task round trip is timed with ``--null-tasks`` no-op tasks. Every Ray dataset is
checked equal (the SHA-256 of every file) to the local one.
Prints one JSON row per setting, then a markdown table. On a shared machine run it under ``nice``:

    nice python benchmarks/bench_scale.py --chunks 8 --batch 8 --reps 3 --set game.scenario.t_max=6
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.peers.stats import fmt, mean_ci, rate_ci, ratio_ci  # noqa: E402
from learngame.infra.scale import Backend, run_chunks  # noqa: E402
from learngame.jobs.generate import completed_chunks, generate, load_generate_config  # noqa: E402


def _hashes(root: Path) -> dict[int, dict]:
    return {i: json.loads((root / "chunks" / f"chunk_{i:06d}" / "meta.json").read_text())["files"]
            for i in completed_chunks(root)}


def _run(cfg_args: list[str], out: Path, backend: Backend | None) -> dict:
    """One timed generate call: wall s, episodes, decisions, and the time spent outside the chunks' games."""
    if out.exists():
        shutil.rmtree(out)
    cfg = load_generate_config(REPO / "configs" / "generate.yaml", cfg_args + [f"out={out}"])
    t0 = time.perf_counter()
    generate(cfg, backend=backend)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text())
    # summary["wall_s"] sums the chunks' own play time (meta.json); the rest is writing + scheduling + transfer
    return {"wall": wall, "episodes": int(summary["episodes"]), "decisions": 2 * int(summary["steps"]),
            "play_s": float(summary["wall_s"]), "hashes": _hashes(out)}


def _row(name: str, runs: list[dict], cold: float, reference: dict | None, workers: int) -> dict:
    walls = [r["wall"] for r in runs]
    eps, dec = runs[0]["episodes"], runs[0]["decisions"]
    ep_rate, dec_rate = rate_ci(walls, per=eps), rate_ci(walls, per=dec)
    n_chunks = len(runs[0]["hashes"])
    # time per chunk outside its game: (workers x wall - sum of play times) / chunks
    outside = [1e3 * (workers * r["wall"] - r["play_s"]) / n_chunks for r in runs]
    return {"setting": name, "episodes": eps, "decisions": dec, "reps": len(runs), "wall_s": walls, "cold_s": cold,
            "episodes_per_s": ep_rate[0], "episodes_per_s_ci": ep_rate[1:], "decisions_per_s": dec_rate[0],
            "decisions_per_s_ci": dec_rate[1:], "outside_play_ms_per_chunk": mean_ci(outside),
            "outside_play_ms": outside, "play_s": [r["play_s"] for r in runs],
            "identical_to_local": None if reference is None else all(r["hashes"] == reference for r in runs)}


def _null_overhead(n: int, backend: Backend) -> tuple[float, float, float]:
    """Per-task round trip of a no-op Ray task (ms), over ``n`` tasks after a warm-up, 95% t-interval of 5 batches."""
    run_chunks(math.factorial, list(range(8)), backend)
    per = []
    for _ in range(5):
        t0 = time.perf_counter()
        run_chunks(math.factorial, list(range(n)), backend)
        per.append(1e3 * (time.perf_counter() - t0) / n)
    return mean_ci(per)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--chunks", type=int, default=8)
    ap.add_argument("--batch", type=int, default=8, help="episodes per chunk")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--null-tasks", type=int, default=200)
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    args = ap.parse_args()
    import ray

    torch.set_num_threads(1)
    cfg_args = [f"episodes={args.chunks * args.batch}", f"batch_size={args.batch}", "progress=false",
                *args.overrides]
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    runs: dict[str, list[dict]] = {"local": [], "ray-1": [], "ray-2": []}
    cold: dict[str, float] = {}
    null = None
    try:
        for n in (1, 2):  # one Ray instance per worker count; local runs alternate with Ray runs in both
            ray.init(num_cpus=n, include_dashboard=False, logging_level="WARNING")
            try:
                backend = Backend("ray", num_cpus=n)
                for name, b in (("local", None), (f"ray-{n}", backend)):  # warm-up: numba cache, Ray workers
                    cold.setdefault(name, _run(cfg_args, tmp / "warmup", b)["wall"])
                for r in range(args.reps):
                    for name, b in (("local", None), (f"ray-{n}", backend)):
                        runs[name].append(_run(cfg_args, tmp / f"{name}-{r}", b))
                        print(f"  {name} rep {r}: {runs[name][-1]['wall']:.2f} s", file=sys.stderr, flush=True)
                if n == 1:
                    null = _null_overhead(args.null_tasks, backend)
            finally:
                ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    reference = runs["local"][0]["hashes"]
    rows = [_row("local", runs["local"], cold["local"], None, 1),
            _row("ray-1", runs["ray-1"], cold["ray-1"], reference, 1),
            _row("ray-2", runs["ray-2"], cold["ray-2"], reference, 2)]
    # Ray's overhead per chunk: ray-1 minus the local run it alternated with, time outside the games
    pairs = zip(rows[1]["outside_play_ms"], rows[0]["outside_play_ms"][:args.reps])
    over = mean_ci([a - b for a, b in pairs])
    loc = rows[0]
    for r in rows:
        r["speedup_vs_local"] = ratio_ci(loc["wall_s"], r["wall_s"])
        r["play_s_per_chunk"] = float(np.mean(r["play_s"])) / args.chunks
    extra = {"ray_overhead_per_chunk_ms": over, "ray_null_task_ms": null, "chunks": args.chunks, "batch": args.batch,
             "overrides": args.overrides, "load_average": os.getloadavg(), "cpus": os.cpu_count(),
             "torch": torch.__version__, "ray": ray.__version__}
    for r in rows:
        print(json.dumps({**r, **extra}))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, **extra}, indent=2) + "\n")
    print()
    print("| setting | reps | episodes/s | decisions/s | speed-up vs local | play s/chunk | outside play ms/chunk |"
          " first run (s) | identical to local |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['setting']} | {r['reps']} | {fmt((r['episodes_per_s'], *r['episodes_per_s_ci']))} | "
              f"{fmt((r['decisions_per_s'], *r['decisions_per_s_ci']))} | {fmt(r['speedup_vs_local'])} | "
              f"{r['play_s_per_chunk']:.3g} | {fmt(r['outside_play_ms_per_chunk'])} | {r['cold_s']:.1f} | "
              f"{r['identical_to_local'] if r['identical_to_local'] is not None else '(reference)'} |")
    print(f"\nRay overhead per chunk (ray-1 vs local): {fmt(over)} ms; bare no-op task round trip: "
          f"{fmt(null) if null else 'n/a'} ms; {args.chunks} chunks x {args.batch} episodes, {args.overrides}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
