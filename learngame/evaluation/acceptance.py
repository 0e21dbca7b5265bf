"""``learngame finetune --evaluate``: paired games of fine-tuned checkpoints against an opponent, beside the
expert and the expert with the trained player's clearance margin (the matched baseline), played and analysed
by the harness (:func:`learngame.evaluation.harness.evaluate`).

``cfg`` is a fine-tuning config: its ``acceptance`` block (opponent, expert, K, Q, episodes, seed), ``true_rho``,
``pursuer_loss`` / ``evader_loss`` (their ``barrier_margin``), ``scenario`` / ``distribution`` (``None``: those the
first checkpoint was trained on), ``name``, ``device``, ``dtype``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from learngame.evaluation.config import ComparisonConfig, EntryConfig, EvalSuiteConfig, sampled_suite
from learngame.evaluation.harness import EvaluationResult, evaluate
from learngame.evaluation.report import comparisons_table, rate_lines
from learngame.game.config import StrategySpec
from learngame.game.events import EVENTS
from learngame.infra.config import ConfigError, at_least
from learngame.policies.checkpoint import CHECKPOINT, read_header, resolve_checkpoint, training_scenario
from learngame.strategies.registry import reads_belief


@dataclass
class AcceptanceConfig:
    """``learngame finetune --evaluate``: paired games of checkpoints against an opponent (and an expert)."""

    opponent: str = "rhc"
    """The other player's strategy spec (default: the RHC expert of that player)."""
    opponent_settings: dict[str, Any] = field(default_factory=dict)
    """Its settings."""
    expert: str | None = "rhc"
    """The evaluated player's expert, played on the same scenarios (``None``: skip; pursuer ``rhc`` = P_r,
    evader ``rhc`` = E_o, ``deceptive`` = E_d)."""
    expert_settings: dict[str, Any] = field(default_factory=dict)
    """Its settings."""
    matched_margin: bool = True
    """Also play the expert with the trained player's clearance margin (``pursuer_loss.barrier_margin`` /
    ``evader_loss.barrier_margin`` as the RHC expert's ``margin``): the matched baseline."""
    K: int = 1
    """True-rho draws per scenario (draw 0: the scenario's own; the others from ``true_rho``)."""
    Q: list[float] | None = None
    """Pursuer's risk weights to evaluate at (each scenario keeps its uncertainty mask, Q = q diag(mask));
    ``None``: Q sampled from the distribution."""
    episodes: int = 128
    """Scenarios per Q value."""
    seed: int = 3_000_017
    """Seed of the scenarios and their true rho (independent of training and of ``eval.seed``)."""

    @property
    def opponent_spec(self) -> StrategySpec:
        """``opponent`` with ``opponent_settings`` (the YAML keeps the two flat keys)."""
        return StrategySpec(self.opponent, dict(self.opponent_settings))

    @property
    def expert_spec(self) -> StrategySpec | None:
        """``expert`` with ``expert_settings`` (``None``: no expert)."""
        return None if self.expert is None else StrategySpec(self.expert, dict(self.expert_settings))

    def validate(self, prefix: str = "acceptance") -> None:
        at_least(self.episodes, 1, f"{prefix}.episodes")
        at_least(self.K, 1, f"{prefix}.K")
        for q in self.Q or []:
            if not (math.isfinite(q) and q >= 0):
                raise ConfigError(f"{prefix}.Q: every value must be a finite number >= 0, got {q}")


def eval_suite(cfg: Any, checkpoints: dict[str, str | Path], player: str) -> EvalSuiteConfig:
    """The harness suite of ``--evaluate``: ``acceptance.episodes`` scenarios of the distribution (seed
    ``acceptance.seed``) with ``acceptance.K`` true-rho draws (``true_rho``), the checkpoints, the expert and,
    with ``acceptance.matched_margin``, the expert with the trained player's clearance margin (the barrier
    margin of his loss as the expert's ``margin``), each at every ``acceptance.Q`` (pursuer), against the
    opponent. Comparisons: every checkpoint against the first one, against the expert and the matched expert."""
    a = cfg.acceptance
    qs = list(a.Q) if (a.Q is not None and player == "pursuer") else [None]

    def variants(label: str, spec: str, settings: dict) -> list[EntryConfig]:
        if not (spec.startswith(CHECKPOINT) or reads_belief(player, spec)):
            return [EntryConfig(label, spec, dict(settings))]  # Q would change nothing: one entry for every Q
        return [EntryConfig(label if q is None else f"{label} (Q={q:g})", spec, dict(settings), Q=q) for q in qs]

    own: list = []
    for name, path in checkpoints.items():
        own += variants(name, f"{CHECKPOINT}{resolve_checkpoint(path)}", {})
    experts = []
    if a.expert is not None:
        experts.append(f"expert {a.expert}")
        own += variants(experts[-1], a.expert, a.expert_settings)
        margin = (cfg.pursuer_loss.barrier_margin if player == "pursuer" else cfg.evader_loss.barrier_margin)
        if a.matched_margin and margin > 0 and a.expert in ("rhc", "deceptive"):
            experts.append(f"expert {a.expert} (margin {margin:g})")
            own += variants(experts[-1], a.expert, {**a.expert_settings, "margin": margin})
    belief_free = {x.name for x in own if x.Q is None and x.name in experts and qs != [None]}
    opp = a.opponent_spec
    if opp.strategy.startswith(CHECKPOINT):
        opp.strategy = f"{CHECKPOINT}{resolve_checkpoint(opp.strategy)}"
    other = [EntryConfig.of("opponent", opp)]
    names = list(checkpoints)
    comps = []
    for q in qs:
        def lab(x: str, q: float | None = q) -> str:
            return x if q is None else f"{x} (Q={q:g})"

        for name in names[1:]:
            comps.append(ComparisonConfig(player, lab(name), lab(names[0]), outcomes=list(EVENTS)))
        for name in names:
            for e in experts:
                ref = e if e in belief_free else lab(e)
                comps.append(ComparisonConfig(player, lab(name), ref, outcomes=list(EVENTS)))
    pursuers, evaders = (own, other) if player == "pursuer" else (other, own)
    suite = sampled_suite(f"{cfg.name}-eval", scenario=cfg.scenario, distribution=cfg.distribution, seed=a.seed,  # type: ignore[arg-type]
                          episodes=a.episodes, pursuers=pursuers, evaders=evaders, comparisons=comps, K=a.K,
                          true_rho=cfg.true_rho, device=cfg.device, dtype=cfg.dtype)
    suite.figures = True
    return suite


def evaluate_checkpoints(cfg: Any, checkpoints: dict[str, str | Path], progress: bool = False) -> EvaluationResult:
    """Paired games of the checkpoints (and the expert, and the margin-matched expert) against
    ``acceptance.opponent``, played and analysed by the evaluation harness (:func:`eval_suite`).

    All checkpoints must hold the same player. Returns the harness's :class:`EvaluationResult`.
    """
    if not checkpoints:
        raise ConfigError("--evaluate: give at least one NAME=CHECKPOINT")
    headers = {name: read_header(resolve_checkpoint(p)) for name, p in checkpoints.items()}
    who = {h.get("player") for h in headers.values()}
    if len(who) != 1:
        raise ConfigError(f"--evaluate: the checkpoints hold different players ({sorted(map(str, who))})")
    player = who.pop()
    if cfg.scenario is None or cfg.distribution is None:  # the games the first checkpoint was trained on
        scenario, distribution = training_scenario(resolve_checkpoint(next(iter(checkpoints.values()))), player)
        cfg = replace(cfg, scenario=cfg.scenario or scenario, distribution=cfg.distribution or distribution)
    return evaluate(eval_suite(cfg, checkpoints, player), progress=progress)


def evaluation_markdown(result: EvaluationResult) -> str:
    """Rates of every pairing, then the paired comparisons (every outcome, Tango intervals, exact McNemar p)."""
    cfg = result.config
    head = (f"{result.scenarios.S} scenarios x K = {result.scenarios.K} true-rho draws ({cfg.monte_carlo.kind}), "
            f"seed {cfg.seed}; 95% intervals (docs/evaluation.md#statistics)")
    return "\n".join([head, "", "```", *rate_lines(result), "```", "", comparisons_table(result.comparisons)])
