"""The paper's eight simulations (Sec. 5) replayed against the shared referee (``learngame reproduce-paper``).

- :mod:`~learngame.paper.cases`: the case table (config, stated outcome, caption times), the paper's wording
  of the outcomes, loading a case's config (no torch);
- :mod:`~learngame.paper.variants`: the investigation variants, data in ``configs/paper/variants/`` (no torch);
- :mod:`~learngame.paper.tables`: the markdown tables (cases, parameters, variants) and their ``--doc`` blocks;
- :mod:`~learngame.paper.run`: playing a case or a variant, :class:`~learngame.paper.run.CaseResult`, the
  stall ratio, a run of several cases into a run folder.

Figures: :mod:`learngame.plotting.paper`. Results and their analysis: ``docs/paper_reproduction.md``.
"""
