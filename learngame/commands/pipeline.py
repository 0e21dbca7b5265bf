"""``learngame pipeline --config FILE [--set key=value ...] [--out DIR] [--resume] [--stages A,B] [--dry-run]``.

Runs the chain of :mod:`learngame.jobs.pipeline` (generate -> distill -> fine-tune -> evaluate) into ``--out``
(default: the config's ``out``), prints ``pipeline.json``'s per-stage wall / CPU seconds as a table and the
published checkpoints. ``--dry-run`` loads every stage's config (a bad key fails now, in one line) and prints
the stages with the ``learngame`` command each one amounts to, running nothing. ``--resume`` skips the stages
that finished and continues the interrupted one; ``--stages`` runs a subset (their inputs must be done or
selected too). ``--doc FILE`` writes the run's model card and evaluation report (:mod:`learngame.jobs.pipeline.card`) into
FILE's marked blocks and ``--claims FILE`` copies its claims table (a finished run with ``--resume`` runs nothing
and only rewrites them).
"""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", required=True, help="pipeline YAML, e.g. configs/pipeline/small.yaml")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a pipeline value, e.g. --set seed=1 --set 'stages.pursuer.overrides=[epochs=5]'")
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(p, resumable=True, default="the config's out")
    p.add_argument("--stages", metavar="A,B", help="run only these stages (comma-separated names, config order)")
    p.add_argument("--dry-run", action="store_true", help="print the resolved stages and their commands; run nothing")
    p.add_argument("--json", action="store_true", help="print pipeline.json instead of the table")
    p.add_argument("--doc", metavar="FILE", action="append", default=[],
                   help="write the run's blocks into FILE (repeatable): the model card (checkpoints' validation, "
                   "fine-tuning runs, stage times) between its '<!-- BEGIN pipeline: TAG -->' lines, e.g. "
                   "checkpoints/README.md, and the evaluation report between its evaluate markers, e.g. docs/evaluation.md")
    p.add_argument("--claims", metavar="FILE", help="copy the evaluation's claims table to FILE, e.g. docs/claims.md")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="the stages' progress bars on stderr (default: on a terminal)")


def run(args: argparse.Namespace) -> int:
    from learngame.jobs.pipeline import describe, load_pipeline_config, run_pipeline

    cfg = load_pipeline_config(args.config, list(args.overrides))
    out = args.out if args.out is not None else cfg.out
    only = [s.strip() for s in args.stages.split(",") if s.strip()] if args.stages else None
    if args.stages is not None and not only:
        raise ValueError("--stages: name at least one stage")
    if args.dry_run:
        print(describe(cfg, out))
        return 0
    from learngame.infra.progress import resolve_progress
    from learngame.infra.runs import claim_from_args
    from learngame.jobs.pipeline.card import doc_problem, publish_docs

    for doc in args.doc:
        why = doc_problem(doc)
        if why is not None:
            raise ValueError(f"--doc: {why}")
    claim_from_args(args, "pipeline", resumable=True, out=out)  # before any work: another run needs a flag
    record = run_pipeline(cfg, out=out, resume=args.resume, only=only, progress=resolve_progress(args.progress))
    if args.doc or args.claims:
        publish_docs(out, args.doc, args.claims)
    if args.json:
        print(json.dumps(record, default=str))
        return 0
    print("| stage | job | wall (s) | CPU (s) | load before -> after |")
    print("|---|---|---:|---:|---|")
    for name, m in record["stages"].items():
        a = m["attempts"]
        print(f"| {name} | {m['job']} | {m['wall_s']:.1f} | {m['cpu_s']:.1f} | "
              f"{a[0]['load_before'][0]:.2f} -> {a[-1]['load_after'][0]:.2f} |")
    t = record["total"]
    print(f"| total ({t['stages_done']}/{t['stages']} stages) | | {t['wall_s']:.1f} | {t['cpu_s']:.1f} | |")
    for c in record["checkpoints"].values():
        print(f"{c['path']}  <- {c['from']}  sha256 {c['sha256'][:16]}")
    print(f"pipeline.json: {out}/pipeline.json" + ("" if record["complete"] else " (not every stage has run yet)"))
    return 0
