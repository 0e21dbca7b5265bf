"""Table cells of the evaluation reports: a number, and a rate with its 95% interval (``n/a`` where undefined).

Shared by :mod:`learngame.evaluation.report` and :mod:`learngame.evaluation.shield_report`.
"""

from __future__ import annotations

import math
from typing import Any


def num(x: Any, digits: int = 2) -> str:
    """``x`` with ``digits`` decimals; ``n/a`` for ``None`` and non-finite values."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    return f"{x:.{digits}f}"


def rate_ci(m: dict, prefix: str, digits: int = 2) -> str:
    """``rate [lo, hi]`` of the ``<prefix>_rate`` / ``_lo`` / ``_hi`` entries of ``m``."""
    return f"{num(m[prefix + '_rate'], digits)} [{num(m[prefix + '_lo'], digits)}, {num(m[prefix + '_hi'], digits)}]"
