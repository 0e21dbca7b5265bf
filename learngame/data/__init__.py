"""Expert datasets below the jobs: how they live on disk (:mod:`~learngame.data.store`), how they are read
(:mod:`~learngame.data.records`) and the seed of every independent stream (:mod:`~learngame.data.seeds`).

The ``generate`` job writes datasets, the ``distill`` job reads them; both stand on this layer, so a reader
never imports a job (``tests/test_layout.py``).
"""
