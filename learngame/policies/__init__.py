"""Learned feedback policies distilled from the RHC experts (issue 4).

- :mod:`~learngame.policies.features`: observations built only from a player's information set.
- :mod:`~learngame.policies.mlp`: :class:`HeadingPolicy` (MLP -> unit heading) and :class:`PolicyStrategy`.
- :mod:`~learngame.policies.checkpoint`: safe atomic checkpoints (``weights_only=True`` loading).
- :mod:`~learngame.policies.schedules`: DAgger beta schedules.
"""

from learngame.policies.checkpoint import CheckpointError, load_policy, read_header, save_policy
from learngame.policies.features import FEATURES, evader_features, feature_dim, feature_names, pursuer_features
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy, normalization_stats

__all__ = [
    "FEATURES",
    "CheckpointError",
    "HeadingPolicy",
    "PolicyConfig",
    "PolicyStrategy",
    "evader_features",
    "feature_dim",
    "feature_names",
    "load_policy",
    "normalization_stats",
    "pursuer_features",
    "read_header",
    "save_policy",
]
