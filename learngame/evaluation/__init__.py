"""The policy evaluation harness: learned vs optimisation-based strategies, cross-play, Monte Carlo over
the true obstacle, paired statistics with intervals, and a report. The only code that plays evaluation
games and computes their statistics: ``learngame evaluate``, ``distill --evaluate``, ``finetune --evaluate``
and ``simulate --episodes`` all call it.

    import learngame
    res = learngame.evaluate("quick", out="runs/eval-quick")      # or a YAML suite / EvalSuiteConfig
    res.metrics[0]["capture_rate"], res.episodes["outcome"]         # metrics table, [P, E] TensorDict

Modules: :mod:`~learngame.evaluation.stats` (the statistics, numpy/scipy/statsmodels only),
:mod:`~learngame.evaluation.metrics` (episode metrics), :mod:`~learngame.evaluation.imitation` (distillation
metrics; ``heading_error_deg`` is pure tensor math), :mod:`~learngame.evaluation.config` (suites),
:mod:`~learngame.evaluation.suite` (scenarios, entries, batched play), :mod:`~learngame.evaluation.harness`
(``evaluate``), :mod:`~learngame.evaluation.report` (report, claims table; figures: :mod:`learngame.plotting.evaluation`),
:mod:`~learngame.evaluation.cells` (table cells),
:mod:`~learngame.evaluation.shield_report` (the safety shield's section: intervention rates, collision causes).
The names below load lazily, so ``from learngame.evaluation.stats import rate`` imports no harness.

CLI: ``learngame evaluate --config configs/eval/default.yaml [--pursuers SPEC,...] [--evaders SPEC,...]``.
Statistics and suite design: ``docs/evaluation.md``.
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "EntryConfig": "learngame.evaluation.config", "EvalSuiteConfig": "learngame.evaluation.config",
    "load_suite": "learngame.evaluation.config", "parse_entry": "learngame.evaluation.config",
    "sampled_suite": "learngame.evaluation.config",
    "EvaluationResult": "learngame.evaluation.harness", "evaluate": "learngame.evaluation.harness",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'learngame.evaluation' has no attribute {name!r}")
