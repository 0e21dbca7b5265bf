"""``learngame evaluate``: play every pursuer against every evader of a suite, paired, and write the report.

Examples::

    learngame evaluate --config configs/eval/default.yaml --out runs/eval        # shipped checkpoints vs experts
    learngame evaluate --quick --out runs/eval-quick                              # seconds: cheap strategies
    learngame evaluate --config configs/eval/default.yaml --doc docs/evaluation.md --out runs/eval-default
    learngame evaluate --quick --pursuers "pure_pursuit,ckpt=checkpoint:checkpoints/pursuer_risk_dagger.pt@Q=1" \\
        --evaders flee,rhc --set monte_carlo.K=4

A strategy spec is ``[NAME=]SPEC[@key=value...]``: ``rhc@Q=0`` (P_o), ``rhc@Q=2.5@uncertainty=rho_1+rho_2``,
``informed:rhc@Q=0`` (the oracle told the true rho), ``deceptive@alpha_o=0.5@alpha_d=0.5``, ``checkpoint:PATH``.
The run folder gets ``results.json``, ``results.csv`` (one row per pairing), ``comparisons.csv``,
``episodes.csv`` / ``episodes.pt``, ``report.md`` and ``figures/``.
"""

from __future__ import annotations

import argparse
import json
import sys


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="suite YAML or a name in configs/eval (default: default)")
    p.add_argument("--quick", action="store_true", help="the small suite configs/eval/quick.yaml (seconds)")
    p.add_argument("--pursuers", metavar="SPEC,...", help="replace the suite's pursuers (comma-separated specs)")
    p.add_argument("--evaders", metavar="SPEC,...", help="replace the suite's evaders (comma-separated specs)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="overrides",
                   help="override a suite value, e.g. --set monte_carlo.K=4 (repeatable)")
    from learngame.runs import add_output_arguments

    add_output_arguments(p, default="runs/<suite name>-<timestamp>")
    p.add_argument("--workers", type=int, metavar="N", help="processes to spread the pairings over (default: the suite's)")
    p.add_argument("--doc", metavar="FILE", help="also write the report into this markdown page, between its "
                   "'<!-- BEGIN evaluate: report -->' / '<!-- END evaluate: report -->' lines (a new file is created; "
                   "figures are copied to <folder>/figures/<page name>/)")
    p.add_argument("--claims", metavar="FILE", help="also write the claims table (confirmatory hypotheses) to this file")
    p.add_argument("--json", action="store_true", help="print the per-pairing metrics as one JSON object on stdout")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="tqdm progress bar with ETA on stderr (default: on a terminal)")
    from learngame.scale import add_backend_arguments

    add_backend_arguments(p, "evaluation groups")


def _specs(text: str | None) -> list[str] | None:
    if text is None:
        return None
    specs = [s.strip() for s in text.split(",") if s.strip()]
    if not specs:
        raise ValueError("--pursuers/--evaders: give at least one strategy spec")
    return specs


def run(args: argparse.Namespace) -> int:
    from learngame.evaluation import evaluate, load_suite
    from learngame.runs import _jsonable
    from learngame.scale import backend_from_args

    backend = backend_from_args(args)
    if not backend.is_local and args.workers is not None:
        raise ValueError("--workers: with --backend ray the groups go to Ray's workers; drop --workers")

    if args.quick and args.config:
        raise ValueError("--quick: give either --quick or --config")
    suite = load_suite("quick" if args.quick else args.config, list(args.overrides))
    from learngame.limits import check_evaluate
    from learngame.runs import claim_from_args

    check_evaluate(suite, _specs(args.pursuers), _specs(args.evaders))  # memory / time before any game
    if args.doc:
        from learngame.evaluation.report import doc_problem

        why = doc_problem(args.doc)
        if why is not None:
            raise ValueError(f"--doc: {why}")
    out = claim_from_args(args, "evaluate")  # another run in --out: refused now unless --overwrite
    if out is None:
        import datetime as _dt

        out = f"runs/{suite.name}-{_dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%d-%H%M%S')}"
    progress = args.progress if args.progress is not None else (sys.stderr.isatty() or None)
    res = evaluate(suite, pursuers=_specs(args.pursuers), evaders=_specs(args.evaders), out=out,
                   progress=progress, workers=args.workers, doc=args.doc, backend=backend,
                   claims_doc=args.claims)
    if args.json:
        print(json.dumps(_jsonable(res.summary())))
        print(f"learngame evaluate: wrote {out}", file=sys.stderr)
        return 0
    from learngame.evaluation.report import rate_lines

    print("\n".join(rate_lines(res)))
    print(f"{len(res.metrics)} pairings x {res.scenarios.E} episodes in {res.wall_s:.1f} s; wrote {out}"
          + (f" and {args.doc}" if args.doc else "") + (f" and {args.claims}" if args.claims else ""))
    return 0
