"""The recipes: each job is its config plus a ``run``-style entry that reads top to bottom on the library.

- :mod:`~learngame.jobs.generate`: expert-vs-expert datasets (``learngame generate``);
- :mod:`~learngame.jobs.distill`: behaviour cloning + DAgger (``learngame distill``);
- :mod:`~learngame.jobs.finetune`: RCS fine-tuning through differentiable rollouts (``learngame finetune``);
- :mod:`~learngame.jobs.pipeline`: the chain of the three and the evaluation from one config (``learngame pipeline``).

Only the CLI (:mod:`learngame.commands`) imports a job; a job imports the library below it and never another
job (``tests/test_layout.py``), except the pipeline, a layer of its own above the jobs it composes.
"""
