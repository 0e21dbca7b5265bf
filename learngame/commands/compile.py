"""``learngame compile``: compile the RHC experts' numba solvers now (once per install), with progress.

Without it the first command that uses an RHC expert compiles them (minutes on a fresh clone, announced
and with progress lines); afterwards every process loads them from numba's cache in about a second.
"""

from __future__ import annotations

import argparse


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="print nothing when the solvers are already compiled")


def run(args: argparse.Namespace) -> int:
    import sys

    if not args.quiet:
        print("learngame: loading torch and the RHC experts ...", file=sys.stderr, flush=True)
    from learngame.infra.progress import quiet_guard
    from learngame.strategies.warmup import ensure_compiled

    with quiet_guard("loading torch and the experts"):
        ensure_compiled(verbose=not args.quiet)
    return 0
