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
   by the evaluation harness (:func:`eval_suite`, :mod:`learngame.evaluation.imitation`): outcome agreement,
   capture-time difference, heading error on expert-visited states, paired differences with intervals.

The loss object (:class:`~learngame.training.losses.BCLoss`), the fit / early-stopping loop, the curve
plots and the run bookkeeping come from :mod:`learngame.training`; this file is the recipe.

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

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.evaluation import imitation
from learngame.evaluation.config import ComparisonConfig, EntryConfig, EvalSuiteConfig, sampled_suite
from learngame.game.config import DistributionConfig, ScenarioConfig, StrategySpec
from learngame.game.info import OTHER, PLAYERS
from learngame.game.scenario import dtype_of, sample_params
from learngame.infra.config import ConfigError, load_config, to_dict
from learngame.infra.runs import seed_everything
from learngame.plotting.training import Panel, plot_curves
from learngame.policies.features import (
    mirror_signs,
    policy_frame,
    policy_input_dim,
    policy_input_names,
    policy_inputs,
    to_frame,
)
from learngame.policies.mlp import HeadingPolicy, PolicyConfig, PolicyStrategy, normalization_stats
from learngame.policies.schedules import BetaScheduleConfig
from learngame.rollout import ExpertMixture, Record, rollout
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy
from learngame.training import (
    HEADING_LOSSES,
    BCLoss,
    OptimSettings,
    TrainingRun,
    angular_loss,  # noqa: F401 - part of this module's API (tests, notebooks)
    cosine_loss,  # noqa: F401
    evaluate_split,
    expert_source_digest,
    make_logger,
    validate_logger,
)
from learngame.training.fit import at_least, fit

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
class DistillConfig:
    """One distillation run: which player, from which expert, against which opponent, and how."""

    name: str = "distill"
    """Run name (the run folder is ``runs/<name>-<timestamp>`` unless ``--out`` is given)."""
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
    dagger: DaggerConfig = field(default_factory=DaggerConfig)
    """DAgger rounds."""
    eval: EvalConfig = field(default_factory=EvalConfig)
    """Closed-loop evaluation."""
    seed: int = 0
    """Seed of every random draw (scenarios, splits, mixture, initialisation, minibatches)."""
    device: str = "cpu"
    """Torch device of the simulation and the training."""
    dtype: str = "float64"
    """Simulation dtype (the network trains in float32)."""
    logger: str = "csv"
    """Scalar logger through torchrl's interface: csv (``<run>/logs``), tensorboard (``<run>/tensorboard``), mlflow, wandb or none
    (:func:`learngame.training.bookkeeping.make_logger`)."""
    tensorboard: bool = False
    """Legacy switch: ``true`` selects ``logger: tensorboard``."""
    plots: bool = True
    """Write the learning-curve figures."""
    save_dataset: bool = True
    """Write the aggregated, relabelled dataset (``dataset.pt``: obs, target, episode, round, val) after every
    round, so the expensive expert labels can be reused (``dataset: <run dir>/dataset.pt``)."""
    progress: bool = False
    """Show progress bars while rolling out."""

    def validate(self) -> None:
        if self.player not in PLAYERS:
            raise ConfigError(f"player: must be 'pursuer' or 'evader', got {self.player!r}")
        validate_logger(self.logger)
        if self.loss not in LOSSES:
            raise ConfigError(f"loss: unknown {self.loss!r}; choose from {sorted(LOSSES)}")
        if self.lr_schedule not in ("constant", "cosine", "step"):
            raise ConfigError(f"lr_schedule: must be constant, cosine or step, got {self.lr_schedule!r}")
        if self.dtype not in ("float32", "float64"):
            raise ConfigError(f"dtype: must be float32 or float64, got {self.dtype!r}")
        at_least(self.bc_episodes, 2, "bc_episodes")
        at_least(self.rollout_batch, 1, "rollout_batch")
        at_least(self.batch_size, 1, "batch_size")
        at_least(self.epochs, 1, "epochs")
        at_least(self.patience, 1, "patience")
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
# Data: closed-loop rollouts with expert relabelling
# ======================================================================================================


def build_strategies(cfg: DistillConfig) -> tuple[Strategy, Strategy]:
    """Fresh (expert, opponent) instances (fresh = no warm-start memory from earlier rollouts)."""
    expert = make_strategy(cfg.player, cfg.expert.strategy, cfg.expert.settings, cfg.scenario, cfg.device)
    other = OTHER[cfg.player]
    opponent = make_strategy(other, cfg.opponent.strategy, cfg.opponent.settings, cfg.scenario, cfg.device)
    return expert, opponent


def unit(x: Tensor) -> Tensor:
    return x / torch.linalg.vector_norm(x, dim=-1, keepdim=True).clamp_min(1e-12)


@torch.no_grad()
def rollout_relabel(
    params: TensorDict,
    player: str,
    expert: Strategy,
    opponent: Strategy,
    learner: Strategy | None = None,
    beta: float = 1.0,
    generator: torch.Generator | None = None,
    mode: str = "discrete",
    kind: str = "world",
    memory: bool = False,
) -> tuple[TensorDict, Tensor]:
    """Play ``B`` episodes of the mixture policy against ``opponent``; label every visited state.

    At each step the trained player's information set goes to the expert (always: it is the label) and,
    when ``learner`` is given, to the learner; the expert's command is executed with probability
    ``beta`` per row (DAgger's mixture ``beta pi* + (1 - beta) pi_hat``), the learner's otherwise.
    The expert is reset at the start, so its warm starts follow the visited states. Only the rows still
    running are handed to the strategies (see :func:`learngame.rollout.rollout`).

    With ``memory`` the samples also hold the player's previous EXECUTED command (the mixture's, not the
    expert's plan), and a learner with memory is handed that same command (:meth:`PolicyStrategy.act_given`).

    Returns ``(samples [M], outcome [B])``: ``samples`` holds ``obs`` (the policy's input, float32),
    ``target`` (unit expert heading in the policy's frame, :func:`policy_targets`, float32), ``row``
    (episode row) and ``step`` of every running step.
    """
    mixture = ExpertMixture(expert, learner, beta, generator)
    pursuer, evader = (mixture, opponent) if player == "pursuer" else (opponent, mixture)
    keep = Record(info=(player,), outputs=(player,), prev_action=(player,) if memory else ())
    res = rollout(params, pursuer, evader, mode=mode, record=keep)
    dec = res.decisions  # step-major
    info = dec[player, "info"]
    samples = TensorDict(
        {"obs": policy_inputs(player, info, kind, dec[player, "prev_action"] if memory else None).float(),
         "target": policy_targets(player, info, dec[player, "out", "expert_action"], kind),
         "row": dec["row"], "step": dec["step"]},
        batch_size=dec.batch_size,
    )
    return samples, res.outcome


def policy_targets(player: str, info: TensorDict, action: Tensor, kind: str) -> Tensor:
    """The expert's unit heading in the frame a ``kind`` policy predicts in (world axes or line of sight)."""
    h = unit(action)
    frame = policy_frame(player, info, kind)
    return (h if frame is None else to_frame(h, frame.to(h))).float()


class Aggregate:
    """The aggregated DAgger dataset: samples with their episode id, round and split flag.

    Episodes are assigned to validation with probability ``val_fraction`` when they are added, so a
    split never cuts an episode. ``max_samples`` / ``window_rounds`` drop the oldest data.
    """

    def __init__(self, val_fraction: float, generator: torch.Generator) -> None:
        self.val_fraction = val_fraction
        self.generator = generator
        self.data: TensorDict | None = None
        self.episodes = 0

    def add(self, samples: TensorDict, n_episodes: int, round_idx: int) -> None:
        is_val = torch.rand(n_episodes, generator=self.generator) < self.val_fraction
        if n_episodes >= 2:  # never leave a split empty
            is_val[0], is_val[1] = False, True
        rows = samples["row"].cpu()
        samples = samples.clone()
        samples["episode"] = rows + self.episodes
        samples["round"] = torch.full_like(rows, round_idx)
        samples["val"] = is_val[rows].to(samples["obs"].device)
        self.episodes += n_episodes
        self.data = samples if self.data is None else torch.cat([self.data, samples])

    def trim(self, max_samples: int | None, window_rounds: int | None, current_round: int) -> None:
        assert self.data is not None
        if window_rounds is not None:
            self.data = self.data[self.data["round"] > current_round - window_rounds]
        if max_samples is not None and self.data.batch_size[0] > max_samples:
            self.data = self.data[-max_samples:]

    def split(self) -> tuple[TensorDict, TensorDict]:
        assert self.data is not None
        val = self.data["val"]
        return self.data[~val], self.data[val]



# ======================================================================================================
# Training: the loss object, fit loop, schedules and early stopping live in learngame.training
# ======================================================================================================

LOSSES = HEADING_LOSSES


# ======================================================================================================
# The run
# ======================================================================================================


def _sample(cfg: DistillConfig, n: int, generator: torch.Generator) -> TensorDict:
    return sample_params(cfg.distribution, cfg.scenario, n, generator, cfg.device, dtype_of(cfg.dtype))


def relabel_batch(
    cfg: DistillConfig, round_seed: int, learner: Strategy | None, beta: float, batch: tuple[int, int]
) -> tuple[TensorDict, Tensor]:
    """Batch ``j`` of ``n`` relabelled episodes (``batch = (j, n)``), fixed by ``(round_seed, j)`` alone.

    Its scenarios, the mixture's coin flips and torch's global RNG (inside ``fork_rng``) are seeded from
    :func:`learngame.data.seeds.chunk_seed` of ``(round_seed, j)``, with fresh expert instances, so any process
    (this one or a Ray worker) returns the same samples. The one function every backend calls per batch.
    """
    from learngame.data.seeds import chunk_seed

    j, n = batch
    seed = chunk_seed(round_seed, j)
    gen = torch.Generator().manual_seed(seed)
    with torch.random.fork_rng(devices=[torch.device(cfg.device).index or 0] if "cuda" in cfg.device else []):
        torch.manual_seed(seed)
        params = _sample(cfg, n, gen)
        expert, opponent = build_strategies(cfg)
        return rollout_relabel(
            params, cfg.player, expert, opponent, learner, beta, gen, cfg.scenario.event_mode,
            cfg.policy.features, cfg.policy.memory,
        )


def collect(
    cfg: DistillConfig,
    n_episodes: int,
    generator: torch.Generator,
    learner: Strategy | None = None,
    beta: float = 1.0,
    backend: Any = None,
) -> tuple[TensorDict, dict[str, int]]:
    """``n_episodes`` relabelled episodes in batches of ``rollout_batch`` (fresh expert instances).

    One number drawn from ``generator`` seeds the round; batch ``j`` depends on it and ``j`` alone
    (:func:`relabel_batch`), so ``backend`` (:class:`learngame.infra.scale.Backend`: local, or one Ray task per
    batch) changes where the batches run, never the samples.
    """
    from functools import partial

    from learngame.infra.scale import run_chunks

    round_seed = int(torch.randint(0, 2**62, (1,), generator=generator))
    batches = [(j, min(cfg.rollout_batch, n_episodes - s)) for j, s in enumerate(range(0, n_episodes, cfg.rollout_batch))]
    bar = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(total=len(batches), desc=f"rollouts beta={beta:.2f}", unit="batch")
    try:
        results = run_chunks(partial(relabel_batch, cfg, round_seed, learner, beta), batches, backend,
                             on_result=(lambda *_: bar.update(1)) if bar is not None else None,
                             label=lambda b: f"relabel batch {b[0]} (beta={beta:.2f})")
    finally:
        if bar is not None:
            bar.close()
    chunks, outcomes = [], []
    done = 0
    for (_, b), (samples, outcome) in zip(batches, results):
        samples["row"] = samples["row"] + done
        chunks.append(samples)
        outcomes.append(outcome)
        done += b
    outcome = torch.cat(outcomes)
    from learngame.evaluation.metrics import outcome_counts

    return torch.cat(chunks), outcome_counts(outcome)


SAMPLE_KEYS = ("obs", "target", "episode", "round", "val", "step")


def save_samples(path: Path, data: TensorDict, cfg: DistillConfig) -> Path:
    """Write relabelled samples as plain tensors plus the player/expert they belong to (atomic; a full disk is
    an ``OSError`` naming the file and leaves no temporary file)."""
    from learngame.infra.fsutil import torch_save_atomic

    blob = {k: data[k].cpu() for k in SAMPLE_KEYS}
    blob["meta"] = {"format": "learngame-distill-samples", "player": cfg.player, "expert": to_dict(cfg.expert),
                    "feature_names": list(_input_names(cfg))}
    return torch_save_atomic(blob, path)


def _input_names(cfg: DistillConfig) -> tuple[str, ...]:
    return policy_input_names(cfg.player, cfg.policy.features, cfg.policy.memory)


def previous_actions(action: Tensor, episode: Tensor, step: Tensor) -> Tensor:
    """Each record's previous command in the same episode (NaN at its first decision); any record order."""
    order = torch.argsort(episode * (int(step.max()) + 2) + step)
    a, ep, st = action[order], episode[order], step[order]
    prev = torch.full_like(a, torch.nan)
    cont = (ep[1:] == ep[:-1]) & (st[1:] == st[:-1] + 1)
    prev[1:] = torch.where(cont.unsqueeze(-1), a[:-1], prev[1:])
    out = torch.empty_like(prev)
    out[order] = prev
    return out


def _saved_samples(cfg: DistillConfig, path: Path) -> tuple[TensorDict, int, dict[str, int]]:
    try:
        blob = torch.load(path, map_location=cfg.device, weights_only=True)
    except Exception as e:  # truncated, corrupt or pickled: one clear line, never a partial load
        raise ConfigError(f"dataset: cannot read {path} ({e.__class__.__name__}: {str(e).splitlines()[0][:120]})") from None
    meta = blob.get("meta", {}) if isinstance(blob, dict) else {}
    if meta.get("format") != "learngame-distill-samples":
        raise ConfigError(f"dataset: {path} is neither a generated dataset folder nor a distill dataset.pt")
    want = {"player": cfg.player, "expert": to_dict(cfg.expert),
            "feature_names": list(_input_names(cfg))}
    for k, v in want.items():
        if meta.get(k) != v:
            raise ConfigError(f"dataset: {path} holds {k}={meta.get(k)}, the config needs {v}")
    episode_ids, row = torch.unique(blob["episode"], return_inverse=True)
    samples = TensorDict({"obs": blob["obs"], "target": blob["target"], "row": row, "step": blob["step"]},
                         batch_size=[row.numel()])
    return samples, int(episode_ids.numel()), {}


def dataset_samples(cfg: DistillConfig, allow_partial: bool = False) -> tuple[TensorDict, int, dict[str, int]]:
    """The BC round's samples from a generated expert dataset (a ``learngame generate`` folder) or from a
    previous run's ``dataset.pt``: ``(samples, n_episodes, outcome counts)``. A generated dataset with chunks
    missing (or marked incomplete) is refused unless ``allow_partial``."""
    from learngame.data.records import load_dataset, load_episodes, read_manifest
    from learngame.evaluation.metrics import outcome_counts

    path = Path(cfg.dataset)  # type: ignore[arg-type]
    if path.is_file():
        return _saved_samples(cfg, path)
    manifest = read_manifest(path)
    if list(manifest[f"{cfg.player}_features"]) != list(policy_input_names(cfg.player)):
        raise ConfigError(f"dataset: {path} was generated with other {cfg.player} features than this learngame's")
    used = manifest["config"].get("game", {}).get(cfg.player, {})
    want = {"strategy": cfg.expert.strategy, "settings": dict(cfg.expert.settings)}
    if used and (used.get("strategy"), dict(used.get("settings") or {})) != (want["strategy"], want["settings"]):
        raise ConfigError(f"dataset: {path} holds a {cfg.player} expert {used}, the config's expert is {want}")
    steps = load_dataset(path, require_complete=not allow_partial, device=cfg.device)
    episode_ids, row = torch.unique(steps["episode"], return_inverse=True)
    kind = cfg.policy.features
    info = steps[(cfg.player, "info")]
    # world features are stored as they were computed; other kinds are computed from the stored info sets
    if kind == "world" and not cfg.policy.memory:
        obs = steps[(cfg.player, "obs")].float()
    else:
        prev = previous_actions(steps[(cfg.player, "action")], steps["episode"], steps["step"]) if cfg.policy.memory else None
        obs = policy_inputs(cfg.player, info, kind, prev).float()
    samples = TensorDict(
        {"obs": obs, "target": policy_targets(cfg.player, info, steps[(cfg.player, "heading")], kind),
         "row": row, "step": steps["step"]},
        batch_size=steps.batch_size,
    )
    return samples, int(episode_ids.numel()), outcome_counts(load_episodes(path, require_complete=not allow_partial)["outcome"])


def mirrored(cfg: DistillConfig, train: TensorDict) -> TensorDict:
    """``train`` plus its reflection across the line of sight when ``cfg.augment_mirror`` (else ``train``)."""
    if not cfg.augment_mirror:
        return train
    ref = train.clone()
    ref["obs"] = train["obs"] * mirror_signs(cfg.player, "los", cfg.policy.memory).to(train["obs"])
    ref["target"] = train["target"] * torch.tensor([1.0, -1.0]).to(train["target"])
    return torch.cat([train, ref])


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


# ------------------------------------------------------------------------------------------ resume state
# resume/state.pt: where the run stands ("phase" fit of round r, with the fit loop's state after its last
# epoch, or round r "done"); resume/data_<r>.pt: the aggregate after round r's rollouts. Both hold only
# tensors, numbers and JSON text, and are written atomically after every epoch / round.


def _rng_state(generator: torch.Generator) -> dict[str, Tensor]:
    return {"generator": generator.get_state(), "torch": torch.get_rng_state()}


def _set_rng(generator: torch.Generator, rng: dict[str, Tensor]) -> None:
    generator.set_state(rng["generator"])
    torch.set_rng_state(rng["torch"])


def _save_round_data(run: TrainingRun, r: int, data: Aggregate, generator: torch.Generator, info: dict) -> None:
    assert data.data is not None
    run.save_state({"tensors": {k: v.cpu() for k, v in data.data.items()}, "episodes": data.episodes,
                    "info": json.dumps(info), "rng": _rng_state(generator)}, f"data_{r}.pt")


def _load_round_data(run: TrainingRun, r: int, data: Aggregate, device: str) -> tuple[dict, dict[str, Tensor]]:
    blob = run.load_state(f"data_{r}.pt", device)
    t = blob["tensors"]
    data.data = TensorDict({k: v.to(device) for k, v in t.items()}, batch_size=[t["obs"].shape[0]])
    data.episodes = int(blob["episodes"])
    return json.loads(blob["info"]), blob["rng"]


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
        round_info, _ = _load_round_data(run, int(state["round"]), data, cfg.device)
        _set_rng(generator, state["rng"])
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
                        "rng": _rng_state(generator)})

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
            _save_round_data(run, r, data, generator, round_info)
        train, val = data.split()
        train = mirrored(cfg, train)
        if net is None:
            net = make_net(cfg, train["obs"])
        # 2. Fit (early stopping on the validation split; resumable after every epoch).
        rows = fit(
            BCLoss(net, cfg.loss), train, val, epochs=cfg.epochs if r == 0 else cfg.dagger.epochs,
            batch_size=cfg.batch_size, optim=optim_settings(cfg), patience=cfg.patience, min_delta=cfg.min_delta,
            generator=generator, round_idx=r, resume=fit_resume,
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


def eval_suite(cfg: DistillConfig, episodes: int, seed: int, learned: dict[str, str], expert: bool = True) -> EvalSuiteConfig:
    """The held-out suite of a distillation: ``episodes`` scenarios of the training distribution (seed ``seed``,
    each with its own true rho), the expert (``expert``) and the ``learned`` entries (label -> strategy spec,
    ``instance`` for an in-memory network) against the opponent (``opponent``). ``learngame evaluate`` on the
    same values plays the same episodes."""
    own = ([EntryConfig("expert", cfg.expert.strategy, dict(cfg.expert.settings))] if expert else []) + [
        EntryConfig(name, spec) for name, spec in learned.items()]
    other = [EntryConfig("opponent", cfg.opponent.strategy, dict(cfg.opponent.settings))]
    pursuers, evaders = (own, other) if cfg.player == "pursuer" else (other, own)
    comps = [ComparisonConfig(cfg.player, name, "expert", outcomes=["capture"]) for name in learned] if expert else []
    return sampled_suite(f"{cfg.name}-eval", scenario=cfg.scenario, distribution=cfg.distribution, seed=seed,
                         episodes=episodes, pursuers=pursuers, evaders=evaders, comparisons=comps, device=cfg.device,
                         dtype=cfg.dtype)


def _pair(cfg: DistillConfig, label: str) -> tuple[str, str]:
    return (label, "opponent") if cfg.player == "pursuer" else ("opponent", label)


def expert_reference(cfg: DistillConfig, episodes: int, seed: int, progress: bool = False) -> imitation.Reference:
    """The expert's episodes on the held-out suite, with the states it visited (one harness run)."""
    from learngame.evaluation import evaluate

    res = evaluate(eval_suite(cfg, episodes, seed, {}), record=[(*_pair(cfg, "expert"), cfg.player)], progress=progress)
    return imitation.reference(res, "expert", "opponent", cfg.player)


def evaluate_learned(
    cfg: DistillConfig, learned: dict[str, Strategy], reference: imitation.Reference, episodes: int, seed: int,
    progress: bool = False,
) -> dict[str, dict]:
    """Imitation metrics of in-memory policies against the expert ``reference`` (same suite, same episodes)."""
    from learngame.evaluation import evaluate

    suite = eval_suite(cfg, episodes, seed, {name: "instance" for name in learned}, expert=False)
    res = evaluate(suite, instances={cfg.player: dict(learned)}, progress=progress)
    return {name: imitation.imitation_metrics(s, reference, res.episodes_of(*_pair(cfg, name)))
            for name, s in learned.items()}


def evaluate_checkpoints(
    cfg: DistillConfig, checkpoints: dict[str, str | Path], episodes: int | None = None, seed: int | None = None,
    progress: bool | None = None,
) -> tuple[dict[str, dict], Any]:
    """Paired closed-loop evaluation of several checkpoints and the expert on the same held-out episodes.

    Returns ``(imitation metrics per checkpoint, the harness's EvaluationResult)``; ``progress`` (default: the
    config's) shows the harness's bar.
    """
    from learngame.evaluation import evaluate
    from learngame.policies.checkpoint import load_policy

    progress = cfg.progress if progress is None else progress
    episodes = episodes or cfg.eval.episodes
    seed = cfg.eval.seed if seed is None else seed
    suite = eval_suite(cfg, episodes, seed, {name: f"checkpoint:{path}" for name, path in checkpoints.items()})
    res = evaluate(suite, record=[(*_pair(cfg, "expert"), cfg.player)], progress=progress)
    ref = imitation.reference(res, "expert", "opponent", cfg.player)
    results = {}
    for name, path in checkpoints.items():
        learned = load_policy(path, device=cfg.device, player=cfg.player)
        results[name] = imitation.imitation_metrics(learned, ref, res.episodes_of(*_pair(cfg, name)))
    return results, res
