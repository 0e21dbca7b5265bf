"""Seeds of independent streams: one rule, so a chunk, a DAgger batch or an evaluation group draws the same
numbers wherever (and in whichever process) it runs.
"""

from __future__ import annotations

import numpy as np


def chunk_seed(seed: int, chunk: int) -> int:
    """Independent 63-bit seed of chunk ``chunk`` (NumPy ``SeedSequence`` of ``(seed, chunk)``)."""
    return int(np.random.SeedSequence([int(seed) % 2**63, int(chunk)]).generate_state(1, np.uint64)[0] >> 1)
