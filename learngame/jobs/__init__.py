"""The recipes: each job is its config plus a ``run``-style entry that reads top to bottom on the library.

- :mod:`~learngame.jobs.generate`: expert-vs-expert datasets (``learngame generate``);
- :mod:`~learngame.jobs.distill`: behaviour cloning + DAgger (``learngame distill``);
- :mod:`~learngame.jobs.finetune`: RCS fine-tuning through differentiable rollouts (``learngame finetune``).

Only the CLI (:mod:`learngame.commands`) imports a job; a job imports the library below it and never another
job (``tests/test_layout.py``).
"""
