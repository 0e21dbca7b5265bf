"""Every matplotlib figure of learngame (Agg canvas, pyplot never imported), one style and save helper.

Plotting sits low in the import order (just above the game's math, ``tests/test_layout.py``): it draws the
arrays, trajectories and result objects it is handed and never plays a game or trains anything.

- :mod:`~learngame.plotting.style`: :func:`~learngame.plotting.style.new_figure`, :func:`~learngame.plotting.style.save`
  (atomic PNG write), shared by every figure;
- :mod:`~learngame.plotting.scene`: paper-style episode figures (snapshots, whole episode, GIF, an RGB frame),
  the risk-rate underlay and :func:`~learngame.plotting.scene.game_label`;
- :mod:`~learngame.plotting.rcs`: the RCS-norm field of Fig. RCS_norm;
- :mod:`~learngame.plotting.paper`: a paper case's snapshot figure;
- :mod:`~learngame.plotting.evaluation`: the evaluation report's figures (rates, cross-play, trade-off,
  latency, shield, gallery);
- :mod:`~learngame.plotting.training`: learning curves of the training jobs;
- :mod:`~learngame.plotting.exploit`: the exploitability bars (target x responder kind).
"""
