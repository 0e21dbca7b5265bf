"""Entry script for the ``distill`` job: ``python trainers/distill.py ARGS`` is ``learngame distill ARGS``.

The recipe itself is :mod:`learngame.jobs.distill` (its config schema and the job function); this file only keeps the
design card's top-level ``trainers/`` folder as the place a researcher looks for the training jobs.
"""

import sys

from learngame.cli import main

if __name__ == "__main__":
    sys.exit(main(["distill", *sys.argv[1:]]))
