"""What every layer stands on and that knows nothing of the game: the typed-YAML engine (``config``), atomic
writes (``fsutil``), generated blocks in hand-written markdown (``docblocks``), run directories (``runs``),
source digests (``digest``), progress bars (``progress``), the shipped resources (``resources``), the thread
policy (``threads``) and the execution backends (``scale/``).

Nothing here imports the game, the experts or anything above them (``tests/test_layout.py``).
"""
