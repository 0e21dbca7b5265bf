"""The training library behind ``learngame/jobs/distill.py`` and ``learngame/jobs/finetune.py`` (each a recipe on top of it).

- :mod:`~learngame.training.losses`: loss objects (torchrl ``LossModule``): :class:`BCLoss` for distillation,
  :class:`PursuerLoss` / :class:`EvaderLoss` for fine-tuning on differentiable rollouts.
- :mod:`~learngame.training.diff_rollout`: batched differentiable rollouts through the referee and the
  policies, in truncated SHAC-style windows; the pursuer's world (``rho := rho_bar``).
- :mod:`~learngame.training.fit`: optimiser, LR schedules, early stopping, the resumable supervised fit loop.
- :mod:`~learngame.training.bookkeeping`: the shared run settings (:class:`RunSettings`), run directory, checkpoints
  with provenance, atomic resume state.
- :mod:`~learngame.training.dagger`: DAgger's relabelled closed-loop rollouts and the aggregated dataset.
- :mod:`~learngame.training.samples`: distillation samples from / to stored datasets (mirroring, memory inputs).
- :mod:`~learngame.training.shac`: a fine-tuning round's world, loss object and held-out evaluation.
- learning-curve figures: :mod:`learngame.plotting.training`.
- the true obstacle velocity drawn around ``rho_bar`` is :mod:`learngame.game.uncertainty` (re-exported here), the
  one sampler that the evaluation harness uses too; evaluation games and their statistics are
  :mod:`learngame.evaluation` (the trainers' ``--evaluate`` modes call it).
"""

from learngame.game.uncertainty import TrueRhoConfig, sample_true_rho, with_true_rho
from learngame.training.bookkeeping import (
    LOGGERS,
    TrainingRun,
    atomic_save,
    expert_source_digest,
    make_logger,
    validate_logger,
)
from learngame.training.diff_rollout import GameBatch, Side, pursuer_world, rollout_episodes, rollout_window
from learngame.training.fit import EarlyStopping, OptimSettings, evaluate_split, fit, make_optimizer, make_scheduler
from learngame.training.losses import (
    HEADING_LOSSES,
    BCLoss,
    EvaderLoss,
    EvaderObjective,
    PursuerLoss,
    PursuerObjective,
    angular_loss,
    cosine_loss,
    total_loss,
)

__all__ = [
    "HEADING_LOSSES",
    "BCLoss",
    "EarlyStopping",
    "EvaderLoss",
    "EvaderObjective",
    "GameBatch",
    "OptimSettings",
    "PursuerLoss",
    "PursuerObjective",
    "Side",
    "TrainingRun",
    "TrueRhoConfig",
    "angular_loss",
    "atomic_save",
    "cosine_loss",
    "evaluate_split",
    "expert_source_digest",
    "fit",
    "make_logger",
    "validate_logger",
    "LOGGERS",
    "make_optimizer",
    "make_scheduler",
    "pursuer_world",
    "rollout_episodes",
    "rollout_window",
    "sample_true_rho",
    "total_loss",
    "with_true_rho",
]
