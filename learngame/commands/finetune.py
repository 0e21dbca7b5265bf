"""``learngame finetune --config FILE [--set key=value ...] [--out DIR]``: RCS fine-tuning (trainers/finetune.py).

With ``--evaluate NAME=CKPT ...`` it trains nothing: the checkpoints (and the config's expert) play the same
held-out scenarios with sampled true ``rho`` against the config's acceptance opponent, and the paired
rates, differences (exact McNemar) and capture times are printed as markdown tables (or JSON). For a
pursuer evaluated at several Q values, ``q_sweep.png`` plots collision against capture rate.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", required=True, help="fine-tuning YAML (see configs/finetune/)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config value, e.g. --set iterations=200 (repeatable)")
    from learngame.runs import add_output_arguments

    add_output_arguments(parser)
    parser.add_argument("--evaluate", nargs="+", default=None, metavar="NAME=CKPT",
                        help="only evaluate these checkpoints (paired, against acceptance.opponent); the first is the baseline")
    parser.add_argument("--json", action="store_true", help="print JSON instead of text")
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="tqdm progress bar on stderr (default: the config's `progress`, on a terminal)")


def run(args: argparse.Namespace) -> int:
    from learngame.commands.distill import named_paths
    from trainers.finetune import (
        evaluate_checkpoints,
        evaluation_markdown,
        finetune,
        load_finetune_config,
        plot_q_sweep,
    )

    cfg = load_finetune_config(args.config, args.overrides)
    progress = args.progress if args.progress is not None else (cfg.progress and sys.stderr.isatty())
    if progress != cfg.progress:
        cfg = dataclasses.replace(cfg, progress=bool(progress))
    from learngame.runs import claim_from_args

    out = claim_from_args(args, "finetune")  # before any work: another run in --out needs --overwrite
    if args.evaluate:
        result = evaluate_checkpoints(cfg, named_paths(args.evaluate), progress=cfg.progress)
        text = evaluation_markdown(result)
        if out is not None:
            from learngame.runs import RunDir

            run_dir = RunDir(f"{cfg.name}-eval", out=out, config=cfg, seed=cfg.acceptance.seed, device=cfg.device)
            run_dir.write_json("evaluation.json", result)
            run_dir.write_text("evaluation.md", text + "\n")
            if result["player"] == "pursuer" and len(result["by_Q"]) > 1:
                plot_q_sweep(run_dir.path("q_sweep.png"), result)
            run_dir.finish(status="ok")
        print(json.dumps(result, indent=2, default=str) if args.json else text)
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
