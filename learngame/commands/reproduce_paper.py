"""``learngame reproduce-paper``: run the paper's eight simulations (Sec. 5) and write the comparison table.

Examples::

    learngame reproduce-paper --out runs/paper                       # all eight cases, discrete referee
    learngame reproduce-paper --cases DOC_colli,Decept_colli --mode continuous
    learngame reproduce-paper --set pursuer.settings.N=15 --cases Desensi_Decept_LM   # a variant
    learngame reproduce-paper --doc docs/paper_reproduction.md      # also refresh the tables in the doc
    learngame reproduce-paper --mode continuous --doc docs/paper_reproduction.md --doc-tag continuous
    learngame reproduce-paper --from-run runs/paper --doc docs/paper_reproduction.md   # re-render only

Each case logs a line when it starts and ends (with its wall time; ``metrics.json`` holds the experts' time
per decision), and on a terminal a progress bar shows its steps (``--no-progress``).
Outcomes are the referee's names (``capture``, ``pursuer_collision``, ``evader_collision``, ``timeout``);
:data:`learngame.paper.cases.PAPER_WORDING` maps the paper's wording onto them.

The run folder gets ``table.md``, ``metrics.{csv,json}``, ``configs/<case>.yaml`` (resolved) and
``figures/<case>.png`` (snapshots at the caption times).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

# learngame.paper.run (torch, the experts) is imported inside run(); the case table is cheap (no torch).
from learngame.paper.cases import CASE_NAMES, select_cases


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from learngame.infra.runs import add_output_arguments

    add_output_arguments(parser, what="run folder", default="runs/reproduce-paper-<timestamp>")
    parser.add_argument("--cases", default=None, help=f"comma-separated subset of: {', '.join(CASE_NAMES)}")
    parser.add_argument(
        "--mode", choices=("discrete", "continuous"), default=None,
        help="referee event mode (default: each config's scenario.event_mode, discrete as in the paper)",
    )
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override applied to every case, e.g. scenario.t_max=2 or pursuer.settings.N=15 (repeatable)",
    )
    parser.add_argument("--device", default=None, help="torch device (default: each config's device)")
    parser.add_argument("--no-figures", action="store_true", help="skip the snapshot figures")
    parser.add_argument("--doc", default=None, help="also write the tables between the markers of this markdown file")
    parser.add_argument(
        "--doc-tag", default="main",
        help="name of the marked block in --doc to replace (several tables can live in one file)",
    )
    parser.add_argument("--from-run", default=None, help="do not simulate: re-render the table of this run folder")
    parser.add_argument(
        "--variants", default=None, metavar="LABELS",
        help="run the investigation variants of configs/paper/variants/investigation.yaml instead of the cases ('all' or labels); "
        "with --doc they go to the block 'variants'",
    )
    parser.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                        help="a progress bar per case on stderr (default: on a terminal)")


def _progress(flag: bool | None) -> bool:
    from learngame.infra.progress import resolve_progress

    return resolve_progress(flag)


def _source_hashes() -> dict[str, str]:
    """SHA-256 of the expert, game, simulation and paper sources that produced a run (``meta.json``)."""
    from learngame.infra.digest import package_sources, source_hashes

    return source_hashes(package_sources("experts/**/*.py", "game/*.py", "paper/*.py", "simulate.py", "rollout.py"))


def parse_cases(text: str | None) -> list[str] | None:
    """``--cases`` as a list of case names (``None``: all eight); an empty list, an unknown name or a name given
    twice is one ConfigError line (before torch and the experts are imported)."""
    from learngame.infra.config import ConfigError

    if text is None:
        return None
    names = [c.strip() for c in text.split(",")]
    if not any(names):
        raise ConfigError(f"--cases: no case named in {text!r}; leave --cases out for all eight, or name some of: "
                          f"{', '.join(CASE_NAMES)}")
    names = [c.name for c in select_cases([n for n in names if n])]  # an unknown name: get_case's error
    dup = next((n for i, n in enumerate(names) if n in names[:i]), None)
    if dup is not None:
        raise ConfigError(f"--cases: {dup} is given twice (each case runs once and has one figure)")
    return names


def _doc_tags(args: argparse.Namespace) -> list[str]:
    return ["variants"] if args.variants else [args.doc_tag, "parameters"]


def run(args: argparse.Namespace) -> int:
    names = parse_cases(args.cases)  # before torch and the experts are imported
    if args.doc:
        from learngame.infra.docblocks import marked_blocks_problem
        from learngame.paper.tables import DOC_TOOL

        why = marked_blocks_problem(args.doc, DOC_TOOL, _doc_tags(args))
        if why is not None:
            raise ValueError(f"--doc: {why}")
    if not args.from_run:
        from learngame.infra.runs import claim_from_args

        out = claim_from_args(args, "reproduce-paper")  # refused now, not after minutes of simulation
        what = "the investigation variants" if args.variants else (
            f"{len(names)} case{'s' if len(names) != 1 else ''} ({', '.join(names)})" if names else "all eight cases")
        print(f"reproduce-paper: {what} -> {out or 'runs/reproduce-paper-<timestamp>'}; loading torch and the "
              "experts ...", file=sys.stderr, flush=True)  # a first line within a second, before the imports
    from learngame.infra.progress import quiet_guard

    with quiet_guard("loading torch and the experts"):  # a line at least every 5 s until the first case starts
        from learngame.infra.docblocks import write_marked_blocks
        from learngame.infra.runs import RunDir
        from learngame.paper.cases import select_cases
        from learngame.paper.run import run_cases
        from learngame.paper.tables import DOC_TOOL, case_block, markdown_table, parameter_table

        if args.from_run:
            path = Path(args.from_run) / "metrics.json"
            if not path.is_file():
                raise FileNotFoundError(f"--from-run: {path} not found")
            rows = json.loads(path.read_text())
            overrides = rows[0]["overrides"] if rows else []
            print(markdown_table(rows))
            if args.doc:
                write_marked_blocks(args.doc, DOC_TOOL, {args.doc_tag: case_block(rows, overrides),
                                                         "parameters": parameter_table()})
            return 0
        if not args.variants:
            cases = select_cases(names)
            _check_cases(cases, args)
    if args.variants:
        return _run_variants(args, out)
    with RunDir("reproduce-paper", out=out, device=args.device) as rd:
        rd.meta["source_sha256"] = _source_hashes()
        rd.write_json("request.json", {"cases": [c.name for c in cases], "mode": args.mode, "overrides": args.overrides})
        results = run_cases(
            cases, rd, overrides=args.overrides, mode=args.mode, device=args.device,
            figures=not args.no_figures, progress=_progress(args.progress), log=lambda s: print(s, file=sys.stderr, flush=True),
        )
        rows = [r.row() for r in results]
        print(markdown_table(rows))
        if args.doc:
            write_marked_blocks(args.doc, DOC_TOOL, {args.doc_tag: case_block(rows, args.overrides),
                                                     "parameters": parameter_table()})
        print(f"wrote {rd.root}", file=sys.stderr)
    return 0


def _check_cases(cases: list, args: argparse.Namespace) -> None:
    """Every case's config with the overrides, its devices and its work bound, before the first case runs."""
    from learngame.infra.config import check_device
    from learngame.limits import check_simulate
    from learngame.paper.cases import load_case_config
    from learngame.strategies.registry import NUMBA_EXPERTS

    check_device(args.device, "--device")
    experts = False
    for c in cases:
        cfg = load_case_config(c, args.overrides, args.mode)
        check_device(cfg.device, "device")
        check_simulate(cfg, 1)
        experts |= cfg.pursuer.strategy in NUMBA_EXPERTS or cfg.evader.strategy in NUMBA_EXPERTS
    if experts and str(args.device or "cpu").startswith("cpu"):
        from learngame.strategies.warmup import ensure_compiled

        ensure_compiled()  # the experts' numba solvers: compiled with progress lines the first time per install


def _run_variants(args: argparse.Namespace, out: Path | None) -> int:
    from learngame.infra.docblocks import doc_markers, write_marked_block
    from learngame.infra.runs import RunDir
    from learngame.paper.run import plot_case, run_variant
    from learngame.paper.tables import DOC_TOOL, variant_block, variant_table
    from learngame.paper.variants import select_variants

    variants = select_variants(args.variants)
    with RunDir("reproduce-paper-variants", out=out, device=args.device) as rd:
        rd.meta["source_sha256"] = _source_hashes()
        pairs, rows = [], []
        for v in variants:
            res = run_variant(v, args.mode, args.device, progress=_progress(args.progress))
            if not args.no_figures:
                plot_case(res, rd.path(f"figures/{v.label}.png"))
            pairs.append((v, res))
            rows.append({"label": v.label, "relative_time": v.relative_time, **res.row()})
            rd.write_metrics(rows)
            print(f"{v.label}: {v.case} -> {res.outcome} at t = {res.t_end:.2f} s", file=sys.stderr)
        table = variant_table(pairs)
        rd.write_text("variants.md", table)
        print(table)
        if args.doc:
            mode = pairs[0][1].mode if pairs else "discrete"
            write_marked_block(args.doc, *doc_markers(DOC_TOOL, "variants"), variant_block(table, mode))
    return 0
