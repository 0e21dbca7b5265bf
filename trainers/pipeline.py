"""Entry script for the ``pipeline`` job: ``python trainers/pipeline.py ARGS`` is ``learngame pipeline ARGS``.

The recipe itself is :mod:`learngame.jobs.pipeline` (generate -> distill -> fine-tune -> evaluate from one config);
this file only keeps the design card's top-level ``trainers/`` folder as the place a researcher looks for the jobs.
"""

import sys

from learngame.cli import main

if __name__ == "__main__":
    sys.exit(main(["pipeline", *sys.argv[1:]]))
