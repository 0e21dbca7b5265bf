"""Strategy specs (``pure_pursuit``, ``rhc``, ``deceptive``, ``checkpoint:PATH``, ``shielded:SPEC`` ...) -> Strategy objects.

``checkpoint:PATH`` takes a policy checkpoint, a program written by ``learngame export`` (ONNX, TorchScript,
``torch.export``) or the name of a shipped checkpoint (``checkpoint:pursuer_risk_finetuned``).

Each entry names a factory ``f(player, settings, scenario) -> Strategy`` by module path, imported
lazily so the registry stays cheap and the experts/policies modules own their code. Settings are a
plain mapping validated by the factory (unknown keys fail naming ``<player>.settings.<key>``).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from learngame.game.config import ScenarioConfig
from learngame.infra.config import ConfigError, check_device, quote
from learngame.strategies.base import Flee, PurePursuit, Strategy, settings_from  # noqa: F401 (re-exported)

Factory = Callable[[str, dict[str, Any], ScenarioConfig], Strategy]

_REGISTRY: dict[tuple[str, str], Factory | str] = {}
NUMBA_EXPERTS = ("rhc", "deceptive")
BELIEF_FREE = {("pursuer", "pure_pursuit"), ("evader", "flee")}
"""Strategies that read neither the pursuer's risk weight Q, his uncertainty model nor the nominal ``rho_bar``:
a ``Q`` / ``uncertainty`` override or the ``informed:`` oracle of one would change nothing, so it is refused."""


def reads_belief(player: str, spec: str) -> bool:
    """Whether ``spec`` can react to Q, the uncertainty model or ``rho_bar`` (see :data:`BELIEF_FREE`)."""
    return (player, spec) not in BELIEF_FREE
"""Specs served by the numba-compiled CPU solvers (compiled once per install, :mod:`learngame.strategies.warmup`)."""


def register(player: str, name: str, factory: Factory | str) -> None:
    """Register ``factory`` (or a lazy ``"module:function"`` path) under ``(player, name)``."""
    _REGISTRY[(player, name)] = factory


def strategy_names(player: str) -> list[str]:
    return sorted(n for p, n in _REGISTRY if p == player) + ["checkpoint:PATH", "shielded:SPEC"]


def _no_settings(cls: type[Strategy]) -> Factory:
    def make(player: str, settings: dict[str, Any], scenario: ScenarioConfig) -> Strategy:
        if settings:
            raise ConfigError(f"{player}.settings.{next(iter(settings))}: {cls.__name__} takes no settings")
        return cls()

    return make


register("pursuer", "pure_pursuit", _no_settings(PurePursuit))
register("evader", "flee", _no_settings(Flee))
register("pursuer", "rhc", "learngame.experts.strategies:make_rhc_pursuer")
register("evader", "rhc", "learngame.experts.strategies:make_rhc_evader")
register("evader", "deceptive", "learngame.experts.strategies:make_deceptive_evader")
register("pursuer", "respond", "learngame.exploit.planned:make_planned_responder")  # best responses (issue 21)
register("evader", "respond", "learngame.exploit.planned:make_planned_responder")


def make_strategy(
    player: str, spec: str, settings: dict[str, Any] | None = None, scenario: ScenarioConfig | None = None,
    device: str = "cpu",
) -> Strategy:
    """Build the ``player``'s strategy from a spec string; raises ConfigError naming what is wrong."""
    settings = dict(settings or {})
    scenario = scenario or ScenarioConfig()
    if not isinstance(spec, str):
        raise ConfigError(f"{player}.strategy: expected a strategy name, got {quote(spec)}")
    if spec.startswith("checkpoint:"):
        from learngame.policies.checkpoint import load_policy, resolve_checkpoint
        from learngame.policies.export import detect_format, load_exported

        if settings:
            raise ConfigError(f"{player}.settings.{next(iter(settings))}: a checkpoint policy takes no settings")
        path = resolve_checkpoint(spec)  # a path, or a shipped checkpoint's name
        # an exported program (learngame export: ONNX, TorchScript, torch.export) or a policy checkpoint
        strat = load_exported(path, device=device) if detect_format(path) else load_policy(path, device=device)
        if strat.player != player:
            raise ConfigError(f"{player}.strategy: checkpoint holds a {strat.player} policy, not a {player} one")
    elif spec.startswith("shielded:"):  # any spec behind the safety shield (learngame.shield, docs/shield.md)
        from learngame.shield.strategy import make_shielded

        strat = make_shielded(player, spec.split(":", 1)[1], settings, scenario, device, build=make_strategy)
    else:
        entry = _REGISTRY.get((player, spec))
        if entry is not None and "device" in settings:  # the game's device rule, before the strategy exists
            check_device(settings["device"], f"{player}.settings.device")
        if entry is None:
            raise ConfigError(
                f"{player}.strategy: unknown strategy {quote(spec)} for the {player}; choose from {strategy_names(player)}"
            )
        if isinstance(entry, str):
            mod, fn = entry.split(":")
            entry = getattr(importlib.import_module(mod), fn)
        strat = entry(player, settings, scenario)
        if spec in NUMBA_EXPERTS and settings.get("backend", "auto") != "torch" and str(device).startswith("cpu"):
            from learngame.strategies.warmup import ensure_compiled

            ensure_compiled()  # first numba expert of this process: compile (with progress) or load the cache
        if getattr(strat, "player", player) != player:
            raise ConfigError(f"{player}.strategy: {quote(spec)} is a {strat.player} strategy")
    strat.spec = spec  # named in errors about its actions (learngame.game.referee.check_strategy_action)
    return strat
