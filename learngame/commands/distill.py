"""``learngame distill --config FILE [--set key=value ...] [--out DIR [--resume]]``: BC + DAgger (learngame/jobs/distill.py).

With ``--evaluate NAME=CKPT ...`` it trains nothing: the evaluation harness plays the checkpoints and the
config's expert against its opponent on held-out scenarios (``--episodes``, ``--seed``), and it prints the
outcome rates (the same lines as ``learngame evaluate``) and the imitation metrics (a markdown table, or JSON).

Progress bars go to stderr on a terminal when the config's ``progress`` is on (``--progress`` / ``--no-progress``
force them: :func:`learngame.infra.progress.resolve_progress`). ``--out`` follows the
one rule of :func:`learngame.infra.runs.claim_output` (another run there needs ``--resume`` or ``--overwrite``). A run
that fails before it wrote anything but its config (a wrong dataset) removes the folder it created; otherwise
``meta.json`` records ``status: failed: <error>`` (or ``interrupted``) next to what finished, and ``--resume``
continues an interrupted one. A dataset with missing chunks is refused unless ``--allow-partial``; a
non-finite loss or gradient stops the training with one line and no checkpoint of that round.
``configs/distill/tiny.yaml`` runs the whole pipeline (BC, two DAgger rounds, evaluation) in about 15 s.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="distillation YAML (see configs/distill/)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set dagger.rounds=2 (repeatable)")
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(parser, resumable=True)
    parser.add_argument("--allow-partial", action="store_true",
                        help="train on a generated dataset even if chunks are missing or it is marked incomplete")
    parser.add_argument("--evaluate", nargs="+", default=None, metavar="NAME=CKPT",
                        help="only evaluate these checkpoints (closed loop, paired with the expert)")
    parser.add_argument("--episodes", type=int, default=None, help="held-out scenarios for --evaluate")
    parser.add_argument("--seed", type=int, default=None, help="seed of the held-out scenarios for --evaluate")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bars and per-round lines on stderr (default: the config's progress, on a terminal)")
    from learngame.infra.scale import add_backend_arguments

    add_backend_arguments(parser, "BC/DAgger rollout batches (expert relabelling)")


def _fresh_run_path(name: str, root: str | Path = "runs") -> Path:
    """A ``runs/<name>-<UTC timestamp>`` folder that does not exist yet (the name RunDir would pick)."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
    base = Path(root) / f"{name}-{stamp}"
    cand, i = base, 1
    while cand.exists():
        i += 1
        cand = base.with_name(f"{base.name}-{i}")
    return cand


def run(args: argparse.Namespace) -> int:
    from learngame.evaluation.distillation import evaluate_checkpoints
    from learngame.evaluation.imitation import markdown_table
    from learngame.evaluation.report import rate_lines
    from learngame.infra.runs import claim_from_args
    from learngame.infra.scale import backend_from_args
    from learngame.jobs.distill import distill, load_distill_config

    cfg = load_distill_config(args.config, args.overrides)
    backend = backend_from_args(args)
    from learngame.infra.progress import resolve_progress

    cfg.progress = resolve_progress(args.progress, cfg.progress)
    if args.evaluate:
        out = claim_from_args(args, "distill")  # before the games: refused now, not after minutes of work
        ckpts = named_paths(args.evaluate)
        results, res = evaluate_checkpoints(cfg, ckpts, episodes=args.episodes, seed=args.seed, progress=cfg.progress)
        lines = rate_lines(res)
        if out is not None:
            from learngame.evaluation.report import write_run
            from learngame.infra.fsutil import write_json_atomic, write_text_atomic

            write_run(res, out)
            write_json_atomic(Path(out, "imitation.json"), results, default=str)
            write_text_atomic(Path(out, "imitation.md"), markdown_table(results) + "\n")
        if args.json:
            print(json.dumps({"imitation": results, "metrics": res.metrics, "seed": res.config.seed,
                              "episodes": res.scenarios.E}, default=str))
        else:
            print("\n".join(lines) + "\n\n" + markdown_table(results))
        return 0
    from learngame.limits import check_distill

    check_distill(cfg)
    out = claim_from_args(args, "distill", resumable=True) or _fresh_run_path(cfg.name)
    summary = distill(cfg, out=out, resume=args.resume, backend=backend, allow_partial=args.allow_partial)
    if args.json:
        print(json.dumps({"run_dir": summary["run_dir"], "checkpoints": summary["checkpoints"],
                          "rounds": summary["rounds"]}, indent=2, default=str))
    else:
        keys = ("round", "beta", "n_train", "val_heading_err_deg", "outcome_agreement",
                "capture_time_rel_diff_median", "heading_error_deg_mean")
        print(" | ".join(keys))
        for r in summary["rounds"]:
            print(" | ".join(_fmt(r.get(k)) for k in keys))
        print(f"run directory: {summary['run_dir']}")
    return 0


def named_paths(items: list[str]) -> dict[str, str]:
    """``["bc=a.pt", "b.pt"]`` -> ``{"bc": "a.pt", "b.pt": "b.pt"}`` (the ``--evaluate NAME=CKPT`` arguments)."""
    out = {}
    for item in items:
        name, sep, path = item.partition("=")
        out[name if sep else path] = path if sep else name
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)
