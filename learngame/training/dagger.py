"""DAgger's data: closed-loop rollouts of the expert/learner mixture with every visited state relabelled by the
expert, in seed-fixed batches, aggregated over rounds (Ross et al. 2011, Alg. 3.1).

The distillation recipe (:mod:`learngame.jobs.distill`) calls :func:`collect` once per round and keeps the
rounds in an :class:`Aggregate`. The functions taking ``cfg`` read a distillation config's fields (``player``,
``expert``, ``opponent``, ``scenario``, ``distribution``, ``policy``, ``device``, ``dtype``, ``rollout_batch``,
``progress``): any object with them will do (a :class:`~learngame.jobs.distill.DistillConfig` in practice;
the layer rule keeps the job's schema above this module).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import torch
from tensordict import TensorDict
from torch import Tensor

from learngame.data.seeds import chunk_seed
from learngame.evaluation.metrics import outcome_counts
from learngame.game.info import OTHER
from learngame.game.scenario import dtype_of, sample_params
from learngame.infra.scale import run_chunks
from learngame.policies.features import policy_frame, policy_inputs, to_frame
from learngame.rollout import ExpertMixture, Record, rollout
from learngame.strategies.base import Strategy
from learngame.strategies.registry import make_strategy


def build_strategies(cfg: Any) -> tuple[Strategy, Strategy]:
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

    def state(self) -> dict[str, Any]:
        """The aggregate as plain tensors and numbers (``resume/data_<r>.pt``)."""
        assert self.data is not None
        return {"tensors": {k: v.cpu() for k, v in self.data.items()}, "episodes": self.episodes}

    def restore(self, blob: dict[str, Any], device: str) -> None:
        """Undo :meth:`state`."""
        t = blob["tensors"]
        self.data = TensorDict({k: v.to(device) for k, v in t.items()}, batch_size=[t["obs"].shape[0]])
        self.episodes = int(blob["episodes"])

    def split(self) -> tuple[TensorDict, TensorDict]:
        assert self.data is not None
        val = self.data["val"]
        return self.data[~val], self.data[val]


def policy_targets(player: str, info: TensorDict, action: Tensor, kind: str) -> Tensor:
    """The expert's unit heading in the frame a ``kind`` policy predicts in (world axes or line of sight)."""
    h = unit(action)
    frame = policy_frame(player, info, kind)
    return (h if frame is None else to_frame(h, frame.to(h))).float()


def _sample(cfg: Any, n: int, generator: torch.Generator) -> TensorDict:
    return sample_params(cfg.distribution, cfg.scenario, n, generator, cfg.device, dtype_of(cfg.dtype))


def relabel_batch(
    cfg: Any, round_seed: int, learner: Strategy | None, beta: float, batch: tuple[int, int]
) -> tuple[TensorDict, Tensor]:
    """Batch ``j`` of ``n`` relabelled episodes (``batch = (j, n)``), fixed by ``(round_seed, j)`` alone.

    Its scenarios, the mixture's coin flips and torch's global RNG (inside ``fork_rng``) are seeded from
    :func:`learngame.data.seeds.chunk_seed` of ``(round_seed, j)``, with fresh expert instances, so any process
    (this one or a Ray worker) returns the same samples. The one function every backend calls per batch.
    """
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
    cfg: Any,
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
    return torch.cat(chunks), outcome_counts(outcome)


