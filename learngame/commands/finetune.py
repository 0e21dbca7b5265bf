"""``learngame finetune --config FILE [--set key=value ...] [--out DIR]``: RCS fine-tuning (learngame/jobs/finetune.py).

With ``--evaluate NAME=CKPT ...`` it trains nothing: the evaluation harness plays the checkpoints, the
config's expert and the expert with the trained player's clearance margin on the same held-out scenarios
(``acceptance``: seed, episodes, K true-rho draws, Q values) against the acceptance opponent, and prints the
rates (the same lines as ``learngame evaluate``) and the paired comparisons (Tango intervals, exact McNemar p);
with ``--out`` the harness's run directory (``report.md``, ``figures/tradeoff.png`` for a Q sweep).
"""

from __future__ import annotations

import argparse
import dataclasses
import json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="fine-tuning YAML (see configs/finetune/)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set iterations=200 (repeatable)")
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(parser)
    parser.add_argument("--evaluate", nargs="+", default=None, metavar="NAME=CKPT",
                        help="only evaluate these checkpoints (paired, against acceptance.opponent); the first is the baseline")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="tqdm progress bar on stderr (default: the config's `progress`, on a terminal)")


def run(args: argparse.Namespace) -> int:
    from learngame.commands.distill import named_paths
    from learngame.evaluation.acceptance import evaluate_checkpoints, evaluation_markdown
    from learngame.jobs.finetune import finetune, load_finetune_config

    cfg = load_finetune_config(args.config, args.overrides)
    from learngame.infra.progress import resolve_progress

    progress = resolve_progress(args.progress, cfg.progress)
    if progress != cfg.progress:
        cfg = dataclasses.replace(cfg, progress=bool(progress))
    from learngame.infra.runs import claim_from_args

    out = claim_from_args(args, "finetune")  # before any work: another run in --out needs --overwrite
    if args.evaluate:
        result = evaluate_checkpoints(cfg, named_paths(args.evaluate), progress=cfg.progress)
        text = evaluation_markdown(result)
        if out is not None:
            from learngame.evaluation.report import write_run

            write_run(result, out)
        if args.json:
            print(json.dumps({"metrics": result.metrics, "comparisons": result.comparisons, "seed": result.config.seed,
                              "episodes": result.scenarios.E}, default=str))
        else:
            print(text)
        return 0
    summary = finetune(cfg, out=out)
    if args.json:
        print(json.dumps({"run_dir": summary["run_dir"], "checkpoints": summary["checkpoints"],
                          "evals": summary["evals"]}, indent=2, default=str))
    else:
        for k, v in summary["checkpoints"].items():
            print(f"{k}: {v}")
        print(f"run directory: {summary['run_dir']}")
    return 0
