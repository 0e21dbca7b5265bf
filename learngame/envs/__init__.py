"""Environments: the batched two-player torchrl env, the gymnasium single-agent views, a PettingZoo ParallelEnv.

Importing this package registers ``learngame/Pursuer-v0`` and ``learngame/Evader-v0`` with gymnasium
(gymnasium 1.x has no entry-point plugins); ``import learngame`` imports it. The env classes themselves
(and torchrl) are imported lazily on first attribute access, so registration stays cheap.
"""

from __future__ import annotations

import importlib
from typing import Any

import gymnasium

GYM_IDS = {
    "learngame/Pursuer-v0": "learngame.envs.gym_env:PursuerEnv",
    "learngame/Evader-v0": "learngame.envs.gym_env:EvaderEnv",
}

for _id, _entry in GYM_IDS.items():
    if _id not in gymnasium.registry:
        gymnasium.register(id=_id, entry_point=_entry)

_LAZY = {
    "PursuitEvasionEnv": "learngame.envs.game_env",
    "StrategyPolicy": "learngame.envs.game_env",
    "observation_from_info": "learngame.envs.game_env",
    "game_transition": "learngame.envs.game_env",
    "OBS_DIM": "learngame.envs.game_env",
    "OUTCOME_REWARD": "learngame.envs.game_env",
    "GameViewEnv": "learngame.envs.gym_env",
    "PursuerEnv": "learngame.envs.gym_env",
    "EvaderEnv": "learngame.envs.gym_env",
    "PursuitEvasionParallelEnv": "learngame.envs.pettingzoo_env",  # needs pettingzoo (the marl extra)
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'learngame.envs' has no attribute {name!r}")


__all__ = ["GYM_IDS", *_LAZY]
