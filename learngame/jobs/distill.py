"""Distil a neural feedback policy from an RHC expert: behaviour cloning, then DAgger.

Run it with ``learngame distill --config configs/distill/pursuer.yaml [--set key=value ...] [--out DIR]``.
Everything the run does is in :class:`DistillConfig` and this file reads top to bottom:

1. Sample training scenarios from the distribution; play the expert against the opponent (batched
   closed loop under the referee) and record every visited state of the trained player with the
   expert's heading as label -> the behaviour-cloning (BC) dataset (round 0).
2. Fit the MLP heading policy with an angular / cosine loss on a train split; early-stop on the
   validation split (split by episode, never by step).
3. DAgger rounds ``i = 0, 1, ...``: roll out the mixture "expert with probability beta_i, learner
   otherwise" (per step and episode) against the opponent; relabel EVERY visited state with the
   batched expert; aggregate (capped by ``dagger.max_samples`` / ``dagger.window_rounds``); refit.
4. After every round, closed-loop paired evaluation on held-out scenarios of the same distribution, played
   by the evaluation harness (:mod:`learngame.evaluation.distillation`): outcome agreement,
   capture-time difference, heading error on expert-visited states, paired differences with intervals.

The library does the rest: :mod:`learngame.training.dagger` (rollouts, relabelling, the aggregate),
:mod:`learngame.training.samples` (stored datasets in and out), :mod:`learngame.training.fit` (the fit /
early-stopping loop), :class:`~learngame.training.losses.BCLoss`, :mod:`learngame.training.bookkeeping` (the run
directory, resume state) and :mod:`learngame.evaluation.distillation` (the held-out games); this file is the recipe.

The run directory holds ``config.yaml`` (resolved), ``meta.json``, ``metrics.csv`` (one row per epoch),
``rounds.csv`` (one row per round, closed-loop metrics), ``learning_curves.png``, ``closed_loop.png``
and ``checkpoints/round_<i>.pt`` (``policy_bc.pt`` = round 0, ``policy.pt`` = last round), saved with
:func:`learngame.policies.checkpoint.save_policy`. Same seed -> identical metric files. ``resume/`` holds
the state after the last completed epoch and round: ``learngame distill ... --out DIR --resume`` continues a
killed run from there and ends with the same files as an uninterrupted run.
"""

from __future__ import annotations

import copy
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torch import Tensor

from learngame.evaluation import imitation
from learngame.evaluation.distillation import evaluate_learned, expert_reference
from learngame.game.config import DistributionConfig, ScenarioConfig, StrategySpec
from learngame.game.info import PLAYERS
from learngame.infra.config import ConfigError, at_least, load_config, to_dict
from learngame.infra.runs import seed_everything
from learngame.plotting.training import Panel, plot_curves
from learngame.policies.features import policy_input_dim
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy, normalization_stats
from learngame.policies.schedules import BetaScheduleConfig
from learngame.training import HEADING_LOSSES, BCLoss, OptimSettings, TrainingRun, evaluate_split
from learngame.training.bookkeeping import RunSettings, expert_source_digest, make_logger, restore_rng, rng_state
from learngame.training.dagger import Aggregate, collect
from learngame.training.fit import fit
from learngame.training.samples import dataset_samples, mirrored, save_samples

# ======================================================================================================
# Settings
# ======================================================================================================


@dataclass
class DaggerConfig:
    """DAgger rounds that follow the behaviour-cloning round (``rounds = 0``: plain BC)."""

    rounds: int = 4
    """Number of DAgger rounds after BC."""
    episodes: int = 64
    """Episodes rolled out (and relabelled) per round."""
    beta: BetaScheduleConfig = field(default_factory=BetaScheduleConfig)
    """Probability of executing the expert's command in round ``i`` (see learngame.policies.schedules)."""
    epochs: int = 20
    """Maximum training epochs per DAgger round (the network is fine-tuned, not re-initialised)."""
    max_samples: int | None = None
    """Cap on the aggregated dataset (oldest samples dropped first); ``None``: keep everything."""
    window_rounds: int | None = None
    """Keep only the data of the last ``window_rounds`` rounds (the BC round counts); ``None``: all."""

    def validate(self, prefix: str = "dagger") -> None:
        at_least(self.rounds, 0, f"{prefix}.rounds")
        at_least(self.episodes, 1, f"{prefix}.episodes")
        at_least(self.epochs, 1, f"{prefix}.epochs")
        if self.max_samples is not None:
            at_least(self.max_samples, 1, f"{prefix}.max_samples")
        if self.window_rounds is not None:
            at_least(self.window_rounds, 1, f"{prefix}.window_rounds")
        self.beta.validate(f"{prefix}.beta")


@dataclass
class EvalConfig:
    """Closed-loop paired evaluation on held-out scenarios of the training distribution."""

    episodes: int = 64
    """Held-out scenarios (each played by the expert and by the learner against the same opponent)."""
    seed: int = 1_000_003
    """Seed of the held-out scenarios (independent of the training draws)."""
    every_round: bool = True
    """Evaluate after every round (else only after BC and after the last round)."""

    def validate(self, prefix: str = "eval") -> None:
        at_least(self.episodes, 0, f"{prefix}.episodes")


@dataclass
class DistillConfig(RunSettings):
    """One distillation run: which player, from which expert, against which opponent, and how (the run's name,
    seed, device, dtype, logger, plots and progress: :class:`~learngame.training.bookkeeping.RunSettings`)."""

    name: str = "distill"
    player: str = "pursuer"
    """The player whose policy is trained: ``pursuer`` or ``evader``."""
    expert: StrategySpec = field(default_factory=lambda: StrategySpec("rhc"))
    """The trained player's expert (a registry spec: ``rhc``, ``deceptive``, ``pure_pursuit`` ...)."""
    opponent: StrategySpec = field(default_factory=lambda: StrategySpec("rhc"))
    """The other player during rollouts and evaluation: an expert spec or ``checkpoint:PATH`` (learned)."""
    scenario: ScenarioConfig = field(default_factory=ScenarioConfig)
    """Base scenario: speeds, radii, dt, t_max, relevance and event mode (the rest is sampled)."""
    distribution: DistributionConfig = field(default_factory=DistributionConfig)
    """Training (and held-out evaluation) scenario distribution."""
    dataset: str | None = None
    """BC round's data instead of in-process rollouts: a ``learngame generate`` folder (learngame/jobs/generate.py)
    or a previous run's ``dataset.pt`` (all its rounds become round 0); its player and expert must match.
    ``None``: collect ``bc_episodes``."""
    bc_episodes: int = 256
    """Expert-vs-opponent episodes of the behaviour-cloning round (when ``dataset`` is not given)."""
    rollout_batch: int = 64
    """Episodes simulated at once (one batched expert call per step)."""
    val_fraction: float = 0.2
    """Fraction of episodes held out for validation / early stopping (split by episode)."""
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    """Network architecture (hidden widths, activation)."""
    augment_mirror: bool = False
    """Add every training sample reflected across the line of sight (a symmetry of the game; needs
    ``policy.features: los``). Validation samples are not reflected."""
    loss: str = "cosine"
    """Heading loss: ``cosine`` (``1 - cos`` of the angle error) or ``angular`` (squared angle, rad^2)."""
    batch_size: int = 512
    """Minibatch size."""
    lr: float = 3e-3
    """Adam learning rate at the start of each round."""
    lr_schedule: str = "cosine"
    """Per-round learning-rate schedule: ``constant``, ``cosine`` (to ``lr * lr_min_factor``) or ``step``."""
    lr_min_factor: float = 0.05
    """``cosine``: final LR as a fraction of ``lr``; ``step``: factor applied every ``lr_step_epochs``."""
    lr_step_epochs: int = 10
    """``step``: epochs between LR drops."""
    weight_decay: float = 0.0
    """Adam weight decay."""
    epochs: int = 60
    """Maximum training epochs of the BC round."""
    patience: int = 8
    """Early stopping: stop a round after this many epochs without validation improvement (best kept)."""
    min_delta: float = 1e-5
    """Early stopping: improvement smaller than this does not count."""
    train_eval_samples: int = 65536
    """The per-epoch ``train_eval_*`` metrics are measured on an evenly strided subset of at most this many
    training samples (0: all of them). It changes no weight: early stopping watches the validation split."""
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    """DAgger rounds."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Closed-loop evaluation."""
    save_dataset: bool = True
    """Write the aggregated, relabelled dataset (``dataset.pt``: obs, target, episode, round, val) after every
    round, so the expensive expert labels can be reused (``dataset: <run dir>/dataset.pt``)."""

    def validate(self) -> None:
        if self.player not in PLAYERS:
            raise ConfigError(f"player: must be 'pursuer' or 'evader', got {self.player!r}")
        self.validate_run()
        if self.loss not in HEADING_LOSSES:
            raise ConfigError(f"loss: unknown {self.loss!r}; choose from {sorted(HEADING_LOSSES)}")
        if self.lr_schedule not in ("constant", "cosine", "step"):
            raise ConfigError(f"lr_schedule: must be constant, cosine or step, got {self.lr_schedule!r}")
        at_least(self.bc_episodes, 2, "bc_episodes")
        at_least(self.rollout_batch, 1, "rollout_batch")
        at_least(self.batch_size, 1, "batch_size")
        at_least(self.epochs, 1, "epochs")
        at_least(self.patience, 1, "patience")
        at_least(self.train_eval_samples, 0, "train_eval_samples")
        at_least(self.lr_step_epochs, 1, "lr_step_epochs")
        if not 0.0 < self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction: must lie in (0, 1), got {self.val_fraction}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ConfigError(f"lr: must be > 0, got {self.lr}")
        if not 0.0 < self.lr_min_factor <= 1.0:
            raise ConfigError(f"lr_min_factor: must lie in (0, 1], got {self.lr_min_factor}")
        if self.weight_decay < 0:
            raise ConfigError(f"weight_decay: must be >= 0, got {self.weight_decay}")
        if self.augment_mirror and self.policy.features != "los":
            raise ConfigError(f"augment_mirror: reflection needs policy.features=los, got {self.policy.features!r}")
        self.scenario.validate("scenario")
        self.distribution.validate("distribution")
        if hasattr(self.policy, "validate"):
            self.policy.validate()
        self.dagger.validate("dagger")
        self.eval.validate("eval")


def load_distill_config(path: str | Path | None, overrides: list[str] | None = None) -> DistillConfig:
    """:class:`DistillConfig` from YAML (``inherit:`` supported) plus ``key=value`` overrides."""
    return load_config(DistillConfig, path, overrides)


# ======================================================================================================
# The recipe
# ======================================================================================================


def make_net(cfg: DistillConfig, train_obs: Tensor) -> HeadingPolicy:
    """A fresh policy with input normalisation from the BC training split."""
    net = HeadingPolicy(policy_input_dim(cfg.player, cfg.policy.features, cfg.policy.memory), cfg.policy).to(cfg.device)
    net.set_normalization(*normalization_stats(train_obs))
    return net


def optim_settings(cfg: DistillConfig) -> OptimSettings:
    """The config's optimiser fields as the training library's :class:`OptimSettings`."""
    return OptimSettings(lr=cfg.lr, schedule=cfg.lr_schedule, min_factor=cfg.lr_min_factor,
                         step_every=cfg.lr_step_epochs, weight_decay=cfg.weight_decay)


def plot_distill_curves(run: TrainingRun, epoch_rows: list[dict], round_rows: list[dict]) -> None:
    """``learning_curves.png`` (losses, validation heading error) and ``closed_loop.png`` (per round)."""
    starts = [i for i, r in enumerate(epoch_rows) if r["epoch"] == 0][1:]
    plot_curves(run.path("learning_curves.png"), epoch_rows, [
        Panel("loss", [("train_eval_loss", "train"), ("val_loss", "validation")], log=True),
        Panel("mean heading error (deg)", [("train_heading_err_deg", "train"), ("val_heading_err_deg", "validation")]),
    ], xlabel="epoch (all rounds)", breaks=starts, break_label="dotted = new DAgger round")
    rr = [r for r in round_rows if "outcome_agreement" in r]
    plot_curves(run.path("closed_loop.png"), rr, [
        Panel(key, [(key, key)], target=target, title=key, marker="o")
        for key, target in (("outcome_agreement", 0.9), ("capture_time_rel_diff_median", 0.1),
                            ("heading_error_deg_mean", 5.0))
    ], x="round", xlabel="round (0 = BC)")


def distill(
    cfg: DistillConfig, out: str | Path | None = None, root: str | Path = "runs", resume: bool = False,
    backend: Any = None, allow_partial: bool = False,
) -> dict[str, Any]:
    """Run BC + DAgger as configured; returns a summary (paths, per-round metrics).

    ``backend`` (:class:`learngame.infra.scale.Backend`) runs the rollout-and-relabel batches locally or as Ray
    tasks; the run's files are the same either way. ``allow_partial`` trains on a generated dataset with
    chunks missing (refused otherwise).

    ``resume=True`` continues the run in ``out`` from its last completed epoch (or round): the metric files
    and checkpoints end up the same as those of an uninterrupted run.
    """
    cfg.validate()
    run = TrainingRun(cfg.name, cfg, out=out, root=root, seed=cfg.seed, device=cfg.device, resume=resume)
    generator = seed_everything(cfg.seed)
    logger = make_logger(cfg.logger, cfg.name, run, tensorboard=cfg.tensorboard)
    t0 = time.perf_counter()

    pre_loaded = dataset_samples(cfg, allow_partial) if cfg.dataset is not None else None  # fail fast on a wrong dataset
    digest = expert_source_digest()  # now: the experts are imported (first build below) from these sources

    # Held-out reference: the expert's closed-loop episodes, computed once (deterministic, so also on resume).
    reference: imitation.Reference | None = None
    if cfg.eval.episodes > 0:
        reference = expert_reference(cfg, cfg.eval.episodes, cfg.eval.seed, cfg.progress)

    data = Aggregate(cfg.val_fraction, generator)
    net: HeadingPolicy | None = None
    epoch_rows: list[dict] = []
    round_rows: list[dict] = []
    paths: dict[str, str] = {}
    timings: list[float] = []  # wall clock goes to meta.json only, so metric files are reproducible
    first, fit_resume, have_data = 0, None, False
    if run.resumed:  # continue after the last completed epoch or round
        state = run.load_state(device=cfg.device)
        book = json.loads(state["book"])
        epoch_rows, round_rows, paths, timings = book["epoch_rows"], book["round_rows"], book["paths"], book["timings"]
        net = HeadingPolicy(policy_input_dim(cfg.player, cfg.policy.features, cfg.policy.memory), cfg.policy).to(cfg.device)
        net.load_state_dict(state["net"])
        blob = run.load_state(f"data_{int(state['round'])}.pt", cfg.device)
        data.restore(blob, cfg.device)
        round_info = json.loads(blob["info"])
        restore_rng(generator, state["rng"])
        if state["phase"] == "done":
            first = int(state["round"]) + 1
        else:
            first, fit_resume, have_data = int(state["round"]), state["fit"], True
        where = f"round {first}" + (f", after epoch {fit_resume['epoch']}" if fit_resume else "")
        print(f"[{cfg.name}] resuming {run.root} at {where}", file=sys.stderr, flush=True)
    schedule = cfg.dagger.beta.build()

    def save_progress(r: int, phase: str, fit_state: dict | None = None) -> None:
        book = json.dumps({"epoch_rows": epoch_rows, "round_rows": round_rows, "paths": paths, "timings": timings})
        assert net is not None
        run.save_state({"round": r, "phase": phase, "net": net.state_dict(), "fit": fit_state, "book": book,
                        "rng": rng_state(generator)})

    for r in range(first, cfg.dagger.rounds + 1):
        # 1. This round's data: BC episodes (round 0) or learner-driven episodes relabelled by the expert.
        if have_data:
            have_data = False
        else:
            beta = 1.0
            if r == 0:
                if pre_loaded is None:
                    samples, outcomes = collect(cfg, cfg.bc_episodes, generator, backend=backend)
                    n_eps = cfg.bc_episodes
                else:
                    samples, n_eps, outcomes = pre_loaded
            else:
                beta = schedule(r - 1)
                assert net is not None
                learner = PolicyStrategy(copy.deepcopy(net).eval(), cfg.player)
                samples, outcomes = collect(cfg, cfg.dagger.episodes, generator, learner, beta, backend)
                n_eps = cfg.dagger.episodes
            data.add(samples, n_eps, r)
            if r > 0:
                data.trim(cfg.dagger.max_samples, cfg.dagger.window_rounds, r)
            round_info = {"beta": beta, "outcomes": outcomes, "n_bc": n_eps if r == 0 else round_info["n_bc"]}
            run.save_state({**data.state(), "info": json.dumps(round_info), "rng": rng_state(generator)}, f"data_{r}.pt")
        train, val = data.split()
        train = mirrored(cfg, train)
        if net is None:
            net = make_net(cfg, train["obs"])
        # 2. Fit (early stopping on the validation split; resumable after every epoch).
        rows = fit(
            BCLoss(net, cfg.loss), train, val, epochs=cfg.epochs if r == 0 else cfg.dagger.epochs,
            batch_size=cfg.batch_size, optim=optim_settings(cfg), patience=cfg.patience, min_delta=cfg.min_delta,
            generator=generator, round_idx=r, resume=fit_resume, train_eval_samples=cfg.train_eval_samples,
            on_epoch=lambda s, r=r: save_progress(r, "fit", s),
        )
        fit_resume = None
        epoch_rows += rows
        # 3. Closed-loop evaluation against the held-out expert reference, checkpoints, metrics.
        row: dict[str, Any] = {
            "round": r, "beta": round_info["beta"], "n_train": train.batch_size[0], "n_val": val.batch_size[0],
            "episodes_total": data.episodes, "epochs_run": rows[-1]["epoch"],
            "val_loss": rows[-1]["best_monitor_loss"],
            "val_heading_err_deg": evaluate_split(BCLoss(net, cfg.loss), val)["heading_err_deg"],
        }
        row.update({f"rollout_{k}": v for k, v in round_info["outcomes"].items()})
        last = r == cfg.dagger.rounds
        if reference is not None and (cfg.eval.every_round or r == 0 or last):
            learned = PolicyStrategy(copy.deepcopy(net).eval(), cfg.player)
            row.update(evaluate_learned(cfg, {"learned": learned}, reference, cfg.eval.episodes, cfg.eval.seed,
                                        cfg.progress)["learned"])
        timings.append(round(time.perf_counter() - t0, 2))
        round_rows.append(row)
        if cfg.progress:
            keys = ("beta", "n_train", "val_heading_err_deg", "outcome_agreement", "capture_time_rel_diff_median",
                    "heading_error_deg_mean")
            text = ", ".join(f"{k}={row[k]:.4g}" for k in keys if k in row)
            print(f"[{cfg.name}] round {r} ({timings[-1]:.0f} s): {text}", file=sys.stderr, flush=True)
        dataset = {
            "source": cfg.dataset or "in-process rollouts (trainers/distill.py)", "bc_episodes": round_info["n_bc"],
            "dagger_episodes_per_round": cfg.dagger.episodes, "rounds_done": r, "samples_train": row["n_train"],
            "samples_val": row["n_val"], "eval_episodes": cfg.eval.episodes, "eval_seed": cfg.eval.seed,
            "expert": to_dict(cfg.expert), "opponent": to_dict(cfg.opponent), "experts_sha256": digest,
            "git_commit_at_start": run.git_commit_at_start,  # the code that ran (provenance is read at save)
        }
        save = dict(player=cfg.player, policy_cfg=cfg.policy, train_config=to_dict(cfg), dataset=dataset,
                    metrics=dict(row))
        paths[f"round_{r}"] = str(run.save_policy(f"round_{r}.pt", net, **save))
        if r == 0:
            paths["bc"] = str(run.save_policy("policy_bc.pt", net, **save))
        if last:
            paths["final"] = str(run.save_policy("policy.pt", net, **save))
        if logger is not None:
            for rr in rows:
                step = len(epoch_rows) - len(rows) + rr["epoch"]
                for k in ("train_eval_loss", "val_loss", "val_heading_err_deg", "lr"):
                    logger.log_scalar(f"epoch/{k}", float(rr[k]), step=step)
            for k, v in row.items():
                if isinstance(v, (int, float)) and not isinstance(v, bool):
                    logger.log_scalar(f"round/{k}", float(v), step=r)
        run.write_metrics(epoch_rows, "metrics")
        run.write_metrics(round_rows, "rounds")
        if cfg.save_dataset:
            save_samples(run.path("dataset.pt"), data.data, cfg)
        save_progress(r, "done")
    if cfg.plots:
        plot_distill_curves(run, epoch_rows, round_rows)
    run.finish(status="ok", wall_s_after_round=timings)
    return {"run_dir": str(run.root), "checkpoints": paths, "rounds": round_rows, "epochs": epoch_rows}
