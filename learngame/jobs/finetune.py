"""Fine-tune distilled policies on the game itself: analytic gradients through batched differentiable rollouts.

Run it with ``learngame finetune --config configs/finetune/pursuer.yaml [--set key=value ...] [--out DIR]``.
Everything the run does is in :class:`FinetuneConfig`; the losses, rollouts, fit helpers, plots and run
bookkeeping come from :mod:`learngame.training` (a round's loss, world and held-out games:
:mod:`learngame.training.shac`), ``--evaluate`` is :mod:`learngame.evaluation.acceptance`. The recipe, for each round (``rounds: [pursuer]``,
``[evader]`` or alternating ``[pursuer, evader, ...]``; the other player is frozen at its current policy):

1. Keep ``episodes`` games in flight, drawn from the scenario distribution the start checkpoint was
   distilled on (its header's ``train_config``: the same mixture of Q and uncertainty masks), with the
   true obstacle velocity drawn around ``rho_bar`` (``true_rho``, from a generator of its own).
2. Each iteration plays one window of ``window`` steps through the referee with both policies in the
   graph (:func:`learngame.training.diff_rollout.rollout_window`; an RHC opponent's commands are
   constants), computes the loss object's terms on it, back-propagates through the dynamics and both
   networks (the opponent's weights frozen), clips the gradient norm and takes an Adam step. The games
   go on in the next window from the detached state (SHAC's truncated windows); finished games are
   replaced by fresh scenarios.
3. Every ``eval.every`` iterations: the full-episode loss on held-out scenarios selects the best weights
   (early stopping with ``eval.patience``), and the held-out games are also played in the true world for
   the learning curves (capture / collision rates). The pursuer's selection never sees the true world.

The pursuer plays in HIS world (:func:`~learngame.training.diff_rollout.pursuer_world`: obstacle and
evader at ``rho_bar``), so no term of his loss, and no choice of his weights, depends on the true ``rho``.

A window plays the part of the RHC horizon (``window = N = 10`` by default) and the pursuer's window loss is
the RHC expert's objective ``J + R`` evaluated along the closed loop. The window's terminal value is the
distance-to-go (:func:`~learngame.training.losses.distance_to_go`: ``min(gap, (u_c - v_c) T_left)``), not a
learned critic: it is the value of the obstacle-free pursuit game and the expert's own payoff ``J`` at the
horizon's end, it needs no second network kept in step with the policy (SHAC's critic needs many more
samples than a 15-minute CPU run has, and a critic of the pursuer would have to be kept off the true
obstacle too), it is computable from the pursuer's information set, and it is deterministic. What it
misses (the detour around the obstacle past the window) the next windows see: the games go on.

The run directory holds ``config.yaml`` (resolved: the scenario and distribution read from the start
checkpoint are written out), ``meta.json``, ``metrics.csv`` (one row per iteration), ``evals.csv`` (one row
per held-out evaluation), ``learning_curves.png`` and ``checkpoints/<player>_round<r>.pt`` and
``checkpoints/<player>.pt`` (the last round of each player). Each header records the start checkpoint
(path, SHA-256, its own provenance), the opponent, the true-rho distribution and the commit the run started from.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.evaluation.acceptance import AcceptanceConfig
from learngame.game.config import DistributionConfig, ScenarioConfig, StrategySpec
from learngame.game.events import EVENTS
from learngame.game.info import OTHER, PLAYERS, info_for
from learngame.game.scenario import dtype_of, sample_params
from learngame.infra.config import ConfigError, at_least, load_config, to_dict
from learngame.infra.runs import seed_everything
from learngame.plotting.training import Panel, plot_curves
from learngame.policies.checkpoint import (
    CHECKPOINT,
    checkpoint_provenance,
    load_policy,
    resolve_checkpoint,
    training_scenario,
)
from learngame.policies.mlp import PolicyStrategy
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy
from learngame.training import (
    EarlyStopping,
    EvaderObjective,
    GameBatch,
    OptimSettings,
    PursuerObjective,
    Side,
    TrainingRun,
    TrueRhoConfig,
    make_logger,
    make_optimizer,
    make_scheduler,
    rollout_window,
    total_loss,
    with_true_rho,
)
from learngame.training.bookkeeping import RunSettings
from learngame.training.fit import check_finite
from learngame.training.shac import SELECT, best_evaluation, held_out, make_loss, selection_score, world

# ======================================================================================================
# Settings
# ======================================================================================================


@dataclass
class SideConfig(StrategySpec):
    """One player of the fine-tuning games: a strategy spec plus whether the gradient flows through it.

    ``strategy``: ``checkpoint:PATH`` (a learned policy: trainable, differentiable) or an expert spec (``rhc``,
    ``deceptive`` ...: its commands enter the rollout as constants); PATH is resolved by
    :func:`learngame.policies.checkpoint.resolve_checkpoint`. ``settings``: those of an expert strategy."""

    strategy: str = "checkpoint:checkpoints/pursuer_risk_dagger.pt"
    gradient: bool = True
    """When this player is the frozen opponent: differentiate through its policy (its weights get no
    gradient, but the trained player's gradient sees how it reacts). Learned policies only."""


@dataclass
class FinetuneEvalConfig:
    """Held-out evaluation during the run (model selection and learning curves)."""

    episodes: int = 128
    """Held-out scenarios (fixed seed; true rho drawn as in training)."""
    seed: int = 2_000_003
    """Seed of the held-out scenarios and their true rho."""
    every: int = 25
    """Iterations between evaluations."""
    patience: int | None = None
    """Stop a round after this many evaluations without a better held-out loss (``None``: run all iterations)."""
    outcomes: bool = True
    """Also play the held-out games in the true world against the training opponent (rates for the curves)."""
    select: str = "loss"
    """Which held-out weights a round keeps: ``loss`` (the lowest held-out loss: the trained player's own
    objective) or ``win`` (the highest true-world win rate of the trained player, ties broken by the loss: the
    score of a best response, :mod:`learngame.exploit`; needs ``outcomes``). Iteration 0, the start, competes."""

    def validate(self, prefix: str = "eval") -> None:
        at_least(self.episodes, 1, f"{prefix}.episodes")
        at_least(self.every, 1, f"{prefix}.every")
        if self.patience is not None:
            at_least(self.patience, 1, f"{prefix}.patience")
        if self.select not in SELECT:
            raise ConfigError(f"{prefix}.select: must be one of {', '.join(SELECT)}, got {self.select!r}")
        if self.select == "win" and not self.outcomes:
            raise ConfigError(f"{prefix}.select: 'win' needs the held-out outcomes ({prefix}.outcomes: true)")


@dataclass
class FinetuneConfig(RunSettings):
    """One fine-tuning run: who is trained, from which checkpoints, against whom, with which loss (the run's name,
    seed, device, dtype, logger, plots and progress: :class:`~learngame.training.bookkeeping.RunSettings`)."""

    name: str = "finetune"
    rounds: list[str] = field(default_factory=lambda: ["pursuer"])
    """Who is trained in each round, in order (the other player frozen): e.g. ``[pursuer]``, ``[pursuer, evader]``."""
    pursuer: SideConfig = field(default_factory=SideConfig)
    """The pursuer: start checkpoint when trained, opponent otherwise."""
    evader: SideConfig = field(default_factory=lambda: SideConfig("checkpoint:checkpoints/evader_eo_dagger.pt"))
    """The evader: start checkpoint when trained, opponent otherwise."""
    pursuer_loss: PursuerObjective = field(default_factory=PursuerObjective)
    """The pursuer's loss (pursuit surrogate, RCS risk, nominal barrier, trust region)."""
    evader_loss: EvaderObjective = field(default_factory=EvaderObjective)
    """The evader's loss (E_o or E_d payoff, true barrier, trust region)."""
    scenario: ScenarioConfig | None = None
    """Base scenario; ``None``: the start checkpoint's training scenario (its header's ``train_config``)."""
    distribution: DistributionConfig | None = None
    """Scenario distribution; ``None``: the start checkpoint's (the mixture of Q and masks it was trained on)."""
    true_rho: TrueRhoConfig = field(default_factory=TrueRhoConfig)
    """The true obstacle velocity around ``rho_bar`` (never seen by the pursuer)."""
    iterations: int = 1500
    """Optimiser steps per round (one window each)."""
    episodes: int = 128
    """Games in flight (the batch of every window)."""
    window: int = 10
    """Steps per window (gradient truncation length; 10 = the RHC horizon N)."""
    optim: OptimSettings = field(default_factory=lambda: OptimSettings(lr=1e-4, schedule="cosine", min_factor=0.1))
    """Adam and its per-round schedule over the iterations."""
    grad_clip: float = 1.0
    """Clip the global gradient norm to this (``0``: no clipping); non-finite gradients skip the step."""
    state_grad_clip: float | None = 20.0
    """Clip each game's gradient w.r.t. its positions after every step to this norm (per game; ``None``: off).
    Typical per-game gradients are below 10; a few states of a distilled policy make them explode."""
    eval: FinetuneEvalConfig = field(default_factory=FinetuneEvalConfig)
    """Held-out evaluation during training."""
    acceptance: AcceptanceConfig = field(default_factory=AcceptanceConfig)
    """Paired evaluation of ``--evaluate``."""
    progress: bool = True

    def validate(self) -> None:
        if not self.rounds or any(r not in PLAYERS for r in self.rounds):
            raise ConfigError(f"rounds: a non-empty list of 'pursuer' / 'evader', got {self.rounds!r}")
        for who in set(self.rounds):
            if not getattr(self, who).strategy.startswith(CHECKPOINT):
                raise ConfigError(f"{who}.strategy: the trained {who} must be a learned policy (checkpoint:PATH)")
        self.validate_run()
        at_least(self.iterations, 1, "iterations")
        at_least(self.episodes, 1, "episodes")
        at_least(self.window, 1, "window")
        if not (math.isfinite(self.grad_clip) and self.grad_clip >= 0):
            raise ConfigError(f"grad_clip: must be >= 0, got {self.grad_clip}")
        if self.state_grad_clip is not None and not (math.isfinite(self.state_grad_clip) and self.state_grad_clip > 0):
            raise ConfigError(f"state_grad_clip: must be > 0 or null, got {self.state_grad_clip}")
        self.pursuer_loss.validate("pursuer_loss")
        self.evader_loss.validate("evader_loss")
        self.true_rho.validate("true_rho")
        self.optim.validate("optim")
        self.eval.validate("eval")
        self.acceptance.validate("acceptance")
        if self.scenario is not None:
            self.scenario.validate("scenario")
        if self.distribution is not None:
            self.distribution.validate("distribution")


def load_finetune_config(path: str | Path | None, overrides: list[str] | None = None) -> FinetuneConfig:
    """:class:`FinetuneConfig` from YAML (``inherit:`` supported) plus ``key=value`` overrides."""
    return load_config(FinetuneConfig, path, overrides)


# ======================================================================================================
# Players and scenarios
# ======================================================================================================


def make_player(who: str, side: SideConfig, scenario: ScenarioConfig, device: str) -> Strategy:
    """The player's strategy: a loaded checkpoint (on ``device``) or an expert from the registry."""
    if side.strategy.startswith(CHECKPOINT):
        if side.settings:
            raise ConfigError(f"{who}.settings: a checkpoint policy takes no settings")
        return load_policy(resolve_checkpoint(side.strategy), device=device, player=who)
    return make_strategy(who, side.strategy, side.settings, scenario, device)


def resolve(cfg: FinetuneConfig) -> FinetuneConfig:
    """``cfg`` with the scenario and the distribution filled in from the first trained player's checkpoint."""
    if cfg.scenario is not None and cfg.distribution is not None:
        return cfg
    who = cfg.rounds[0]
    scenario, distribution = training_scenario(resolve_checkpoint(getattr(cfg, who).strategy), who)
    return replace(cfg, scenario=cfg.scenario or scenario, distribution=cfg.distribution or distribution)


def draw(cfg: FinetuneConfig, n: int, gen: torch.Generator, rho_gen: torch.Generator) -> TensorDict:
    """``n`` scenarios of the distribution with their true ``rho`` (``rho_gen``: the true draw's own stream,
    so every other draw, and the pursuer's whole run, is the same whatever ``true_rho`` says)."""
    params = sample_params(cfg.distribution, cfg.scenario, n, gen, cfg.device, dtype_of(cfg.dtype))  # type: ignore[arg-type]
    return with_true_rho(params, cfg.true_rho, rho_gen)


# ======================================================================================================
# One round
# ======================================================================================================


def train_round(
    cfg: FinetuneConfig, r: int, who: str, players: dict[str, Strategy], reference, gen: torch.Generator,
    rho_gen: torch.Generator, held: TensorDict, logger=None, on_eval=None,
) -> tuple[list[dict], list[dict]]:
    """Fine-tune ``players[who]`` for one round; keeps the best held-out weights. Returns (iteration rows, evals).

    ``on_eval(rows, evals)`` is called after every held-out evaluation (the run writes its metrics then)."""
    policy: PolicyStrategy = players[who]  # type: ignore[assignment]
    opponent = players[OTHER[who]]
    for q in policy.net.parameters():
        q.requires_grad_(True)
    if isinstance(opponent, PolicyStrategy):
        for q in opponent.net.parameters():
            q.requires_grad_(False)
    side_cfg = getattr(cfg, OTHER[who])
    sides = {who: Side(policy, True), OTHER[who]: Side(opponent, side_cfg.gradient)}
    loss_module = make_loss(who, policy.net, reference, cfg.pursuer_loss, cfg.evader_loss, cfg.scenario.relevance)  # type: ignore[union-attr]
    params_trained = [q for q in policy.net.parameters()]
    opt = make_optimizer(params_trained, cfg.optim)
    sched = make_scheduler(opt, cfg.optim, cfg.iterations)
    stopper = EarlyStopping(policy.net, cfg.eval.patience)
    mode = cfg.scenario.event_mode  # type: ignore[union-attr]
    rows, evals = [], []

    def evaluate(it: int) -> bool:
        policy.net.eval()
        ev = {"round": r, "player": who, "iteration": it,
              **held_out(loss_module, sides, held, who, mode, cfg.eval.outcomes)}
        stop = stopper.update(selection_score(ev, who, cfg.eval.select), it)
        ev["best_iteration"] = stopper.best_step
        evals.append(ev)
        if on_eval is not None:
            on_eval(rows, evals)
        if logger is not None:
            for k, v in ev.items():
                if isinstance(v, float):
                    logger.log_scalar(f"eval/{who}/{k}", v, step=it)
        return stop

    evaluate(0)
    batch = GameBatch.start(world(who, draw(cfg, cfg.episodes, gen, rho_gen)))
    for name, side in sides.items():  # fresh warm-start memory for the training games
        side.strategy.reset(info_for(name, batch.state, batch.params))
    it_range = range(1, cfg.iterations + 1)
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(it_range, desc=f"round {r}: {who}", unit="it", file=sys.stderr)
        it_range = bar
    for it in it_range:
        policy.net.train()
        batch = batch.reset_done(world(who, draw(cfg, cfg.episodes, gen, rho_gen)))  # experts cold-start t = 0 rows
        running = float(batch.running.double().mean())
        window, batch = rollout_window(batch, sides["pursuer"], sides["evader"], cfg.window, trained=who, mode=mode,
                                       state_grad_clip=cfg.state_grad_clip)
        terms = loss_module(window)
        loss = total_loss(terms)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        check_finite(loss, params_trained, f"round {r} ({who}), iteration {it}")  # stops at NaN/inf, no step
        norm = torch.nn.utils.clip_grad_norm_(params_trained, cfg.grad_clip if cfg.grad_clip > 0 else math.inf)
        opt.step()
        row = {"round": r, "player": who, "iteration": it, "lr": opt.param_groups[0]["lr"], "loss": float(loss.detach()),
               "grad_norm": float(norm), "running_at_start": running}
        row.update({k: float(v.detach()) for k, v in terms.items()})
        rows.append(row)
        sched.step()
        if logger is not None:
            for k in ("loss", "grad_norm", *terms.keys()):
                logger.log_scalar(f"train/{who}/{k}", float(row[k]), step=it)
        if bar is not None:
            bar.set_postfix(loss=f"{row['loss']:.4g}", best=f"{stopper.best_step}")
        if it % cfg.eval.every == 0 or it == cfg.iterations:
            if evaluate(it):
                break
    if bar is not None:
        bar.close()
    stopper.restore()
    policy.net.eval()
    for q in policy.net.parameters():
        q.requires_grad_(False)
    return rows, evals


# ======================================================================================================
# The run
# ======================================================================================================


def plot_finetune_curves(run: TrainingRun, rows: list[dict], evals: list[dict]) -> None:
    """``learning_curves.png``: loss terms per iteration, held-out loss and true-world rates per evaluation."""
    keys = [k for k in rows[0] if k.startswith("loss_")] if rows else []
    glob = [dict(r, step=i) for i, r in enumerate(rows)]  # global iteration index across rounds
    offsets: dict[int, int] = {}
    for g in glob:
        offsets.setdefault(g["round"], g["step"] - g["iteration"] + 1)
    ev = [dict(e, step=offsets.get(e["round"], 0) + e["iteration"] - 1) for e in evals]
    breaks = [offsets[r] for r in sorted(offsets)][1:]
    plot_curves(run.path("learning_curves.png"), glob, [
        Panel("training loss terms (window means)", [(k, k.removeprefix("loss_")) for k in keys] + [("loss", "total")],
              log=True),
    ], x="step", xlabel="iteration", breaks=breaks, break_label="dotted = new round")
    rates = [(f"true_{e}_rate", e.replace("_", " ")) for e in EVENTS]
    plot_curves(run.path("held_out.png"), ev, [
        Panel("held-out loss (full episodes, own world)", [("val_loss", "total")], marker="o"),
        Panel("held-out true-world outcome rate", rates, marker="o"),
        Panel("held-out median capture time (s)", [("true_capture_time_median", "median")], marker="o"),
    ], x="step", xlabel="iteration", breaks=breaks, break_label="dotted = new round")


def _write_metrics(run: TrainingRun, done_rows: list[dict], done_evals: list[dict], rows: list[dict],
                   evals: list[dict]) -> None:
    run.write_metrics(done_rows + rows, "metrics")
    run.write_metrics(done_evals + evals, "evals")


def finetune(cfg: FinetuneConfig, out: str | Path | None = None, root: str | Path = "runs") -> dict[str, Any]:
    """Run the configured rounds; returns a summary (run directory, checkpoints, evaluation rows)."""
    cfg.validate()
    cfg = resolve(cfg)
    cfg.validate()
    run = TrainingRun(cfg.name, cfg, out=out, root=root, seed=cfg.seed, device=cfg.device)
    gen = seed_everything(cfg.seed)
    rho_gen = torch.Generator().manual_seed(cfg.seed + 7_919)
    eval_gen = torch.Generator().manual_seed(cfg.eval.seed)
    eval_rho_gen = torch.Generator().manual_seed(cfg.eval.seed + 7_919)
    logger = make_logger(cfg.logger, cfg.name, run, tensorboard=cfg.tensorboard)
    t0 = time.perf_counter()
    players = {who: make_player(who, getattr(cfg, who), cfg.scenario, cfg.device) for who in PLAYERS}  # type: ignore[arg-type]
    starts = {who: checkpoint_provenance(resolve_checkpoint(getattr(cfg, who).strategy)) for who in set(cfg.rounds)}
    # The trust region pulls toward the DISTILLED policy (the start), in every round of that player.
    references = {who: copy.deepcopy(players[who].net).eval() for who in set(cfg.rounds)}  # type: ignore[attr-defined]
    held = draw(cfg, cfg.eval.episodes, eval_gen, eval_rho_gen)
    rows: list[dict] = []
    evals: list[dict] = []
    paths: dict[str, str] = {}
    timings: list[float] = []
    for r, who in enumerate(cfg.rounds):
        write = partial(_write_metrics, run, list(rows), list(evals))
        r_rows, r_evals = train_round(cfg, r, who, players, references[who], gen, rho_gen, held, logger, write)
        rows += r_rows
        evals += r_evals
        timings.append(round(time.perf_counter() - t0, 2))
        best = best_evaluation(r_evals, who, cfg.eval.select)
        opp = getattr(cfg, OTHER[who])
        dataset = {
            "source": "differentiable rollouts (learngame finetune: learngame/jobs/finetune.py)", "started_from": starts[who],
            "round": r, "rounds": list(cfg.rounds), "iterations_run": r_rows[-1]["iteration"] if r_rows else 0,
            "best_iteration": best["iteration"], "opponent": to_dict(opp),
            "opponent_state": "fine-tuned in an earlier round of this run" if OTHER[who] in cfg.rounds[:r] else "as given",
            "true_rho": to_dict(cfg.true_rho), "world": "pursuer's belief (rho = rho_bar)" if who == "pursuer" else "true",
            "episodes_in_flight": cfg.episodes, "window": cfg.window, "eval_episodes": cfg.eval.episodes,
            "eval_seed": cfg.eval.seed, "git_commit_at_start": run.git_commit_at_start,
        }
        net = players[who].net  # type: ignore[attr-defined]
        save = dict(player=who, policy_cfg=net.cfg, train_config=to_dict(cfg), dataset=dataset, metrics=best)
        paths[f"{who}_round{r}"] = str(run.save_policy(f"{who}_round{r}.pt", net, **save))
        paths[who] = str(run.save_policy(f"{who}.pt", net, **save))
        run.write_metrics(rows, "metrics")
        run.write_metrics(evals, "evals")
        if cfg.progress:
            text = ", ".join(f"{k}={best[k]:.4g}" for k in best if isinstance(best[k], float))
            print(f"[{cfg.name}] round {r} ({who}, {timings[-1]:.0f} s): best iteration {best['iteration']}: {text}",
                  file=sys.stderr, flush=True)
    if cfg.plots:
        plot_finetune_curves(run, rows, evals)
    run.finish(status="ok", wall_s_after_round=timings)
    return {"run_dir": str(run.root), "checkpoints": paths, "evals": evals, "iterations": rows}
