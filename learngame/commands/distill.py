"""``learngame distill --config FILE [--set key=value ...] [--out DIR [--resume]]``: BC + DAgger (trainers/distill.py).

With ``--evaluate NAME=CKPT ...`` it trains nothing: the evaluation harness plays the checkpoints and the
config's expert against its opponent on held-out scenarios (``--episodes``, ``--seed``), and it prints the
outcome rates (the same lines as ``learngame evaluate``) and the imitation metrics (a markdown table, or JSON).

Progress bars go to stderr by default on a terminal (``--no-progress`` turns them off). A run that fails
(a wrong dataset, an interrupt) removes the run directory it created when no checkpoint was written yet;
otherwise ``meta.json`` records ``status: failed: <error>`` next to the rounds that finished.
``configs/distill/tiny.yaml`` runs the whole pipeline (BC, two DAgger rounds, evaluation) in about 15 s.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import shutil
import sys
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="distillation YAML (see configs/distill/)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set dagger.rounds=2 (repeatable)")
    parser.add_argument("--out", default=None, help="run directory (default runs/<name>-<timestamp>)")
    parser.add_argument("--resume", action="store_true",
                        help="continue the killed run in --out from its last completed epoch (same config)")
    parser.add_argument("--evaluate", nargs="+", default=None, metavar="NAME=CKPT",
                        help="only evaluate these checkpoints (closed loop, paired with the expert)")
    parser.add_argument("--episodes", type=int, default=None, help="held-out scenarios for --evaluate")
    parser.add_argument("--seed", type=int, default=None, help="seed of the held-out scenarios for --evaluate")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="progress bars and per-round lines on stderr (default: the config's progress, "
                        "or on when stderr is a terminal)")
    from learngame.scale import add_backend_arguments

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


def _first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist yet (``None`` if ``path`` exists)."""
    missing = None
    for p in (path, *path.parents):
        if p.exists():
            break
        missing = p
    return missing


def _clean_up_failed(path: Path, top: Path, error: BaseException) -> None:
    """After a failed distill: drop what it created (``path`` up to ``top``) if no checkpoint was written yet,
    else mark the run as failed in its ``meta.json``."""
    if not path.is_dir():
        return
    if not any(path.glob("checkpoints/*.pt")):
        shutil.rmtree(path, ignore_errors=True)
        for p in path.parents:  # empty parent folders this run created (e.g. runs/)
            if not p.is_relative_to(top) or any(p.iterdir()):
                break
            p.rmdir()
        return
    meta = path / "meta.json"
    try:
        data = json.loads(meta.read_text())
    except (OSError, ValueError):
        return
    data.update(status=f"failed: {type(error).__name__}: {error}",
                end_time=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"))
    meta.write_text(json.dumps(data, indent=2) + "\n")
    print(f"learngame distill: run failed; finished rounds kept in {path}", file=sys.stderr)


def run(args: argparse.Namespace) -> int:
    from learngame.evaluation.imitation import markdown_table
    from learngame.evaluation.report import rate_lines
    from learngame.scale import backend_from_args
    from trainers.distill import distill, evaluate_checkpoints, load_distill_config

    cfg = load_distill_config(args.config, args.overrides)
    backend = backend_from_args(args)
    if args.progress is not None:
        cfg.progress = args.progress
    elif sys.stderr.isatty():
        cfg.progress = True
    if args.evaluate:
        ckpts = named_paths(args.evaluate)
        results, res = evaluate_checkpoints(cfg, ckpts, episodes=args.episodes, seed=args.seed, progress=cfg.progress)
        lines = rate_lines(res)
        if args.out:
            from learngame.evaluation.report import write_run

            write_run(res, args.out)
            Path(args.out, "imitation.json").write_text(json.dumps(results, indent=2, default=str) + "\n")
            Path(args.out, "imitation.md").write_text(markdown_table(results) + "\n")
        if args.json:
            print(json.dumps({"imitation": results, "metrics": res.metrics, "seed": res.config.seed,
                              "episodes": res.scenarios.E}, default=str))
        else:
            print("\n".join(lines) + "\n\n" + markdown_table(results))
        return 0
    out = Path(args.out) if args.out else _fresh_run_path(cfg.name)
    top = None if args.resume else _first_missing(out)
    try:
        summary = distill(cfg, out=out, resume=args.resume, backend=backend)
    except BaseException as e:
        if top is not None:  # only folders this run created are removed (a resumable run is kept)
            _clean_up_failed(out, top, e)
        raise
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
