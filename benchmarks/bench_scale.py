"""Expert generation, local vs Ray: episodes/s and decisions/s with 1 and 2 Ray workers, and Ray's overhead.

Each setting generates the same dataset (``configs/generate.yaml``: RHC pursuer vs RHC evader, ``--chunks``
chunks of ``--batch`` episodes, ``--set`` overrides) into a fresh folder, ``--reps`` times after one warm-up
run (which pays numba's cache load and, for Ray, the workers' start and imports; reported as ``cold_s``):

- ``local``: ``generate(cfg)`` in this process, one thread (what ``learngame generate`` does);
- ``ray-1`` / ``ray-2``: ``generate(cfg, backend=ray)`` on a local Ray instance started with ``num_cpus`` 1 /
  2, one task per chunk, one thread per task.

Rates are episodes (decisions = 2 x recorded steps) over the wall time of the ``generate`` call, with a 95%
t-interval of log time over the repetitions (``benchmarks/peers/stats.rate_ci``). Ray's per-chunk overhead
is ``(wall(ray-1) - wall(local)) / chunks`` (t-interval over the repetitions), and the bare task round trip is timed with
``--null-tasks`` no-op tasks. Every Ray dataset is checked equal (file hashes) to the local one.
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
from learngame.scale import Backend, run_chunks  # noqa: E402
from trainers.generate import completed_chunks, generate, load_generate_config  # noqa: E402


def _hashes(root: Path) -> dict[int, dict]:
    return {i: json.loads((root / "chunks" / f"chunk_{i:06d}" / "meta.json").read_text())["files"]
            for i in completed_chunks(root)}


def _run(cfg_args: list[str], out: Path, backend: Backend | None) -> tuple[float, int, int]:
    """One timed generate call: (wall s, episodes, decisions)."""
    if out.exists():
        shutil.rmtree(out)
    cfg = load_generate_config(REPO / "configs" / "generate.yaml", cfg_args + [f"out={out}"])
    t0 = time.perf_counter()
    generate(cfg, backend=backend)
    wall = time.perf_counter() - t0
    summary = json.loads((out / "summary.json").read_text())
    return wall, int(summary["episodes"]), 2 * int(summary["steps"])


def _setting(name: str, cfg_args: list[str], tmp: Path, reps: int, backend: Backend | None,
             reference: dict | None) -> dict:
    cold, _, _ = _run(cfg_args, tmp / f"{name}-warmup", backend)
    walls, eps, dec = [], 0, 0
    for r in range(reps):
        w, eps, dec = _run(cfg_args, tmp / f"{name}-{r}", backend)
        walls.append(w)
        print(f"  {name} rep {r}: {w:.2f} s", file=sys.stderr, flush=True)
    same = None if reference is None else _hashes(tmp / f"{name}-0") == reference
    ep_rate = rate_ci(walls, per=eps)
    dec_rate = rate_ci(walls, per=dec)
    return {"setting": name, "episodes": eps, "decisions": dec, "reps": reps, "wall_s": walls, "cold_s": cold,
            "episodes_per_s": ep_rate[0], "episodes_per_s_ci": ep_rate[1:], "decisions_per_s": dec_rate[0],
            "decisions_per_s_ci": dec_rate[1:], "identical_to_local": same}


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
    rows = []
    tmp = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    try:
        local = _setting("local", cfg_args, tmp, args.reps, None, None)
        rows.append(local)
        reference = _hashes(tmp / "local-0")
        null = None
        for n in (1, 2):
            ray.init(num_cpus=n, include_dashboard=False, logging_level="WARNING")
            try:
                backend = Backend("ray", num_cpus=n)
                rows.append(_setting(f"ray-{n}", cfg_args, tmp, args.reps, backend, reference))
                if n == 1:
                    null = _null_overhead(args.null_tasks, backend)
            finally:
                ray.shutdown()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    ray1 = rows[1]
    diff = np.asarray(ray1["wall_s"]) - np.mean(local["wall_s"])
    over = mean_ci(diff * 1e3 / args.chunks)  # (wall ray-1 - mean wall local) / chunks, ms
    for r in rows:
        r["speedup_vs_local"] = ratio_ci(local["wall_s"], r["wall_s"])
    extra = {"ray_overhead_per_chunk_ms": over, "ray_null_task_ms": null, "chunks": args.chunks, "batch": args.batch,
             "overrides": args.overrides, "load_average": os.getloadavg(), "cpus": os.cpu_count(),
             "torch": torch.__version__, "ray": ray.__version__}
    for r in rows:
        print(json.dumps({**r, **extra}))
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, **extra}, indent=2) + "\n")
    print()
    print("| setting | episodes/s | decisions/s | speed-up vs local | cold start (s) | identical to local |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['setting']} | {fmt((r['episodes_per_s'], *r['episodes_per_s_ci']))} | "
              f"{fmt((r['decisions_per_s'], *r['decisions_per_s_ci']))} | {fmt(r['speedup_vs_local'])} | "
              f"{r['cold_s']:.1f} | {r['identical_to_local'] if r['identical_to_local'] is not None else '(reference)'} |")
    print(f"\nRay overhead per chunk (ray-1 vs local): {fmt(over)} ms; bare no-op task round trip: "
          f"{fmt(null) if null else 'n/a'} ms; {args.chunks} chunks x {args.batch} episodes, {args.overrides}; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")


if __name__ == "__main__":
    main()
