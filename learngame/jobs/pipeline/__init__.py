"""The pipeline: expert data -> distilled policies -> fine-tuned policies -> evaluation, from one config.

Run it with ``learngame pipeline --config configs/pipeline/small.yaml [--set key=value ...] [--out DIR]``.
A :class:`PipelineConfig` names its stages in order; each stage is one of the jobs (``generate``, ``distill``,
``finetune``) or the evaluation harness (``evaluate``), given by its own YAML (``config``) plus ``key=value``
``overrides``, exactly what ``learngame <job> --config FILE --set ...`` would run (``--dry-run`` prints those
commands). This module composes the jobs through their public entries only (``generate``, ``distill``,
``finetune`` and :func:`learngame.evaluation.evaluate`); it is the one module that may import several jobs
(its own layer above them in ``tests/test_layout.py``), and nothing but the CLI imports it.

Wiring. Stage ``S`` runs in ``<out>/S/``. Later stages name earlier ones instead of paths:

- a ``distill`` stage's ``dataset: S`` reads a ``generate`` stage's folder or a ``distill`` stage's
  ``dataset.pt`` (the aggregate on which the shipped ``*_dagger.pt`` were refitted with ``dagger.rounds=0``);
- a ``finetune`` stage's ``pursuer: S`` / ``evader: S`` starts from (or plays against) stage ``S``'s final
  policy (``S.bc`` for a distill stage's BC round, ``S.pursuer`` / ``S.evader`` for a fine-tuning stage's);
- ``checkpoints: {pursuer_risk_bc.pt: S.bc, ...}`` publishes outputs under the shipped names in
  ``<out>/checkpoints/`` as soon as their stage is done (never into the repository's ``checkpoints/``), and an
  ``evaluate`` stage plays those files wherever its suite names ``checkpoint:checkpoints/<name>`` (an entry
  naming a relative checkpoint the pipeline does not make is refused: the report would mix in shipped files).

``seed`` replaces the seed of every training stage (generate, distill, finetune); an evaluation keeps its
suite's seed (the acceptance seed is never a training seed). ``device`` goes to every stage.

The run folder holds ``config.yaml`` (this config, resolved), ``stages.yaml`` (every stage's job config with the
pipeline's seed, device and wiring applied), ``meta.json`` (versions, commit, command) and ``pipeline.json``.

Resuming. A stage ends by writing ``<out>/stages/<S>.json`` atomically (its wall and CPU seconds, the load
average, its job config, its outputs with their SHA-256): ``--resume`` skips every stage with that marker (after
checking that its job config is the same and its outputs hash the same; otherwise one line names the stage and
the key) and continues the interrupted one where the job can (generate: its chunks; distill: its last epoch;
the job's own resume refuses a changed config); a fine-tuning or evaluation stage starts again. So a
pipeline whose later stages were edited resumes after its finished, unchanged stages. ``pipeline.json`` gathers the markers, the
published checkpoints and the totals; wall and CPU seconds are ``time.perf_counter`` and
``resource.getrusage`` (``RUSAGE_SELF`` + ``RUSAGE_CHILDREN``: the evaluation's worker processes count) around
each stage, summed over the attempts of an interrupted stage.
"""

from learngame.jobs.pipeline.plan import PipelineConfig, StageConfig, describe, load_pipeline_config, plan
from learngame.jobs.pipeline.run import run_pipeline

__all__ = ["PipelineConfig", "StageConfig", "describe", "load_pipeline_config", "plan", "run_pipeline"]
