"""Entry script for the ``finetune`` job: ``python trainers/finetune.py ARGS`` is ``learngame finetune ARGS``.

The recipe itself is :mod:`learngame.jobs.finetune` (its config schema and the job function); this file only keeps the
design card's top-level ``trainers/`` folder as the place a researcher looks for the training jobs.
"""

import sys

from learngame.cli import main

if __name__ == "__main__":
    sys.exit(main(["finetune", *sys.argv[1:]]))
