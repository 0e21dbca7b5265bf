"""Entry script for the ``generate`` job: ``python trainers/generate.py ARGS`` is ``learngame generate ARGS``.

The recipe itself is :mod:`learngame.jobs.generate` (its config schema and the job function); this file only keeps the
design card's top-level ``trainers/`` folder as the place a researcher looks for the training jobs.
"""

import sys

from learngame.cli import main

if __name__ == "__main__":
    sys.exit(main(["generate", *sys.argv[1:]]))
