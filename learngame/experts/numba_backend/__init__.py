"""The experts compiled for the CPU with numba: the inner solver (:mod:`.kernels`) and Algorithm 1 (:mod:`.games`).

Same algorithm, constants and options (:mod:`learngame.experts.spec`) as :mod:`learngame.experts.torch_backend`;
compiled on first use and cached next to the sources (:mod:`learngame.strategies.warmup` announces it).
"""
