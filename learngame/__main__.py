"""``python -m learngame``: the command line (:mod:`learngame.cli`)."""

import sys

from learngame.cli import main

sys.exit(main())
