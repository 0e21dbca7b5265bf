"""learngame: learned strategies for differential games with asymmetric information.

The pursuit-evasion game with an uncertain moving obstacle of Comandur, Vechalapu, Makkapati et al. (desensitized pursuer,
deceptive evader), its receding-horizon experts, batched environments, and neural policies distilled
from the experts. See README.md for the equation-to-module map.

``import learngame`` is cheap: it registers the gymnasium ids (``learngame/Pursuer-v0``, ``learngame/Evader-v0``)
and nothing else; torch and the rest load on first use of an attribute below (PEP 562 ``__getattr__``).
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

from learngame import envs as envs  # noqa: E402  (registers the gymnasium ids; torch stays unloaded)

_LAZY = {
    "load_game_config": "learngame.config",
    "make_strategy": "learngame.strategies.registry",
    "small_tensor_threads": "learngame.threads",
    "set_loop_threads": "learngame.threads",
    "PursuitEvasionEnv": "learngame.envs.game_env",
    "evaluate": "learngame.evaluation",
}
"""Attribute -> module it is imported from on first access."""


def load_policy(path, device="cpu", player=None):
    """Load a learned policy checkpoint as a Strategy (see :mod:`learngame.policies.checkpoint`).

    ``player`` (``"pursuer"`` or ``"evader"``), if given, must be the checkpoint's; every problem with the
    file raises ``CheckpointError`` with one line naming it.
    """
    from learngame.policies.checkpoint import load_policy as _load

    return _load(path, device=device, player=player)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value  # later lookups skip __getattr__
        return value
    raise AttributeError(f"module 'learngame' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*(k for k in globals() if not k.startswith("_") and k not in ("Any", "importlib", "annotations")),
                   *_LAZY})


__all__ = ["__version__", "envs", "load_policy", *_LAZY]
