"""``learngame configs``: the shipped configs and checkpoints, by the names the other commands accept.

``--config paper/DOC_colli`` and ``checkpoint:pursuer_risk_finetuned`` work from any folder, in a checkout
and in an installed wheel (:mod:`learngame.infra.resources`). ``--paths`` adds where each file lives, ``--json``
prints ``{"configs": {name: path}, "checkpoints": {name: path}}``.
"""

from __future__ import annotations

import argparse
import json


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("kind", nargs="?", choices=["configs", "checkpoints"],
                   help="list only configs or only checkpoints (default: both)")
    p.add_argument("--paths", action="store_true", help="also print each file's path")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from learngame.infra.resources import KINDS, data_dir, find, names

    kinds = [args.kind] if args.kind else list(KINDS)
    listing = {k: {n: str(find(k, n)) for n in names(k)} for k in kinds}
    if args.json:
        print(json.dumps(listing))
        return 0
    for k in kinds:
        print(f"{k} ({data_dir(k)}):")
        for n, path in listing[k].items():
            print(f"  {n}  {path}" if args.paths else f"  {n}")
    return 0
