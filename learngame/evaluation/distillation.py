"""The distillation's closed-loop evaluation: held-out episodes of the training distribution, played by the
harness (:func:`learngame.evaluation.harness.evaluate`) with the expert and the learned policies against the
same opponent, scored by :mod:`learngame.evaluation.imitation`.

Used after every round of ``learngame distill`` and by ``learngame distill --evaluate``. ``cfg`` is a
distillation config (``player``, ``expert``, ``opponent``, ``scenario``, ``distribution``, ``name``, ``eval``,
``device``, ``dtype``, ``progress``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from learngame.evaluation import imitation
from learngame.evaluation.config import ComparisonConfig, EntryConfig, EvalSuiteConfig, sampled_suite
from learngame.evaluation.harness import EvaluationResult, evaluate
from learngame.policies.checkpoint import CHECKPOINT, load_policy, resolve_checkpoint
from learngame.strategies.base import Strategy


def eval_suite(cfg: Any, episodes: int, seed: int, learned: dict[str, str], expert: bool = True) -> EvalSuiteConfig:
    """The held-out suite of a distillation: ``episodes`` scenarios of the training distribution (seed ``seed``,
    each with its own true rho), the expert (``expert``) and the ``learned`` entries (label -> strategy spec,
    ``instance`` for an in-memory network) against the opponent (``opponent``). ``learngame evaluate`` on the
    same values plays the same episodes."""
    own = ([EntryConfig.of("expert", cfg.expert)] if expert else []) + [
        EntryConfig(name, spec) for name, spec in learned.items()]
    other = [EntryConfig.of("opponent", cfg.opponent)]
    pursuers, evaders = (own, other) if cfg.player == "pursuer" else (other, own)
    comps = [ComparisonConfig(cfg.player, name, "expert", outcomes=["capture"]) for name in learned] if expert else []
    return sampled_suite(f"{cfg.name}-eval", scenario=cfg.scenario, distribution=cfg.distribution, seed=seed,
                         episodes=episodes, pursuers=pursuers, evaders=evaders, comparisons=comps, device=cfg.device,
                         dtype=cfg.dtype)


def _pair(cfg: Any, label: str) -> tuple[str, str]:
    return (label, "opponent") if cfg.player == "pursuer" else ("opponent", label)


def expert_reference(cfg: Any, episodes: int, seed: int, progress: bool = False) -> imitation.Reference:
    """The expert's episodes on the held-out suite, with the states it visited (one harness run)."""
    res = evaluate(eval_suite(cfg, episodes, seed, {}), record=[(*_pair(cfg, "expert"), cfg.player)], progress=progress)
    return imitation.reference(res, "expert", "opponent", cfg.player)


def evaluate_learned(
    cfg: Any, learned: dict[str, Strategy], reference: imitation.Reference, episodes: int, seed: int,
    progress: bool = False,
) -> dict[str, dict]:
    """Imitation metrics of in-memory policies against the expert ``reference`` (same suite, same episodes)."""
    suite = eval_suite(cfg, episodes, seed, {name: "instance" for name in learned}, expert=False)
    res = evaluate(suite, instances={cfg.player: dict(learned)}, progress=progress)
    return {name: imitation.imitation_metrics(s, reference, res.episodes_of(*_pair(cfg, name)))
            for name, s in learned.items()}


def evaluate_checkpoints(
    cfg: Any, checkpoints: dict[str, str | Path], episodes: int | None = None, seed: int | None = None,
    progress: bool | None = None,
) -> tuple[dict[str, dict], EvaluationResult]:
    """Paired closed-loop evaluation of several checkpoints and the expert on the same held-out episodes.

    Returns ``(imitation metrics per checkpoint, the harness's EvaluationResult)``; ``progress`` (default: the
    config's) shows the harness's bar.
    """
    progress = cfg.progress if progress is None else progress
    episodes = episodes or cfg.eval.episodes
    seed = cfg.eval.seed if seed is None else seed
    suite = eval_suite(cfg, episodes, seed, {name: f"{CHECKPOINT}{path}" for name, path in checkpoints.items()})
    res = evaluate(suite, record=[(*_pair(cfg, "expert"), cfg.player)], progress=progress)
    ref = imitation.reference(res, "expert", "opponent", cfg.player)
    results = {}
    for name, path in checkpoints.items():
        learned = load_policy(resolve_checkpoint(path), device=cfg.device, player=cfg.player)
        results[name] = imitation.imitation_metrics(learned, ref, res.episodes_of(*_pair(cfg, name)))
    return results, res
