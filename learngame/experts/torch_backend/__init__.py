"""The experts' batched torch backend: the inner solver (:mod:`.solver`) and Algorithm 1 (:mod:`.gauss_seidel`).

On a CPU both dispatch their batches to :mod:`learngame.experts.numba_backend` (``backend: auto``); on CUDA, or
with ``backend: torch``, they run here. Decisions agree with the numba backend on the parity fixture set
(tests/fixtures/parity.py).
"""
