"""Optimisers, learning-rate schedules, early stopping and the supervised fit loop shared by the trainers.

:func:`fit` is distillation's minibatch loop (one :class:`~learngame.training.losses.BCLoss`, early stopping
on a validation split, best weights kept). Its whole state after an epoch (weights, optimiser, scheduler,
early-stopping counters, the generator) can be handed to a callback and given back to resume the loop
exactly where it stopped: ``fit(..., resume=state)`` continues as if it had never been interrupted.
:class:`EarlyStopping` is also the model selection of fine-tuning.

Both training loops (this one and fine-tuning's) stop at the first non-finite loss or gradient with
:class:`NonFiniteError` (:func:`check_finite`), before the optimiser step: no NaN reaches the weights, and the
trainer writes no checkpoint of that round.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict
from torch import nn

from learngame.infra.config import ConfigError, at_least

SCHEDULES = ("constant", "cosine", "step")


class NonFiniteError(ValueError):
    """A loss or gradient became NaN/inf; the message says where (round, epoch/iteration, batch) and which."""


def check_finite(loss: torch.Tensor, params, where: str, hint: str | Callable[[], str] = "") -> torch.Tensor:
    """The gradient norm of ``params`` after ``loss.backward()``; :class:`NonFiniteError` if it or ``loss`` is
    NaN/inf. One host sync for both (the loop reads the loss anyway); ``hint`` (or its call) ends the message."""
    grads = [p.grad for p in params if p.grad is not None]
    norm = torch.nn.utils.get_total_norm(grads) if grads else torch.zeros((), device=loss.device)
    lv, nv = (float(x) for x in torch.stack([loss.detach().float().reshape(()), norm.float().reshape(())]).cpu())
    if not math.isfinite(lv) or not math.isfinite(nv):
        what = f"the loss is {lv}" if not math.isfinite(lv) else f"the gradient norm is {nv} (loss {lv:.4g})"
        raise NonFiniteError(f"{where}: {what}; training stopped before the update, no checkpoint of this round"
                             f" was written{hint() if callable(hint) else hint}")
    return norm


@dataclass
class OptimSettings:
    """Adam and its per-run learning-rate schedule."""

    lr: float = 3e-3
    """Adam learning rate at the start."""
    schedule: str = "cosine"
    """``constant``, ``cosine`` (to ``lr * min_factor``) or ``step`` (times ``min_factor`` every ``step_every``)."""
    min_factor: float = 0.05
    """``cosine``: final LR as a fraction of ``lr``; ``step``: factor applied every ``step_every`` steps."""
    step_every: int = 10
    """``step``: scheduler steps (epochs, iterations) between LR drops."""
    weight_decay: float = 0.0
    """Adam weight decay."""

    def validate(self, prefix: str = "optim") -> None:
        if not (isinstance(self.lr, (int, float)) and math.isfinite(self.lr) and self.lr > 0):
            raise ConfigError(f"{prefix}.lr: must be > 0, got {self.lr}")
        if self.schedule not in SCHEDULES:
            raise ConfigError(f"{prefix}.schedule: must be constant, cosine or step, got {self.schedule!r}")
        if not 0.0 < self.min_factor <= 1.0:
            raise ConfigError(f"{prefix}.min_factor: must lie in (0, 1], got {self.min_factor}")
        at_least(self.step_every, 1, f"{prefix}.step_every")
        if not (math.isfinite(self.weight_decay) and self.weight_decay >= 0):
            raise ConfigError(f"{prefix}.weight_decay: must be >= 0, got {self.weight_decay}")


def make_optimizer(params, s: OptimSettings) -> torch.optim.Optimizer:
    return torch.optim.Adam(params, lr=s.lr, weight_decay=s.weight_decay)


def make_scheduler(opt: torch.optim.Optimizer, s: OptimSettings, total: int) -> torch.optim.lr_scheduler.LRScheduler:
    """The schedule of ``s`` over ``total`` scheduler steps."""
    if s.schedule == "cosine":
        return torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(total, 1), eta_min=s.lr * s.min_factor)
    if s.schedule == "step":
        return torch.optim.lr_scheduler.StepLR(opt, step_size=s.step_every, gamma=s.min_factor)
    return torch.optim.lr_scheduler.LambdaLR(opt, lambda _: 1.0)


class EarlyStopping:
    """Keep the best weights of ``module`` by a score (lower is better); stop after ``patience`` bad checks.

    A score is a float, or a tuple compared lexicographically (e.g. ``(-win rate, loss)``: the loss breaks ties
    of a rate counted on few games; ``min_delta`` applies to floats only)."""

    def __init__(self, module: nn.Module, patience: int | None, min_delta: float = 0.0) -> None:
        self.module = module
        self.patience = patience
        self.min_delta = min_delta
        self.best: float | tuple[float, ...] = math.inf
        self.best_state = copy.deepcopy(module.state_dict())
        self.bad = 0
        self.best_step: int | None = None

    def _better(self, score: float | tuple[float, ...]) -> bool:
        if isinstance(score, tuple):
            return not isinstance(self.best, tuple) or score < self.best
        return score < self.best - self.min_delta  # type: ignore[operator]

    def update(self, score: float | tuple[float, ...], step: int | None = None) -> bool:
        """Record ``score`` of the current weights; returns True when the run should stop."""
        if self._better(score):
            self.best, self.best_state, self.bad, self.best_step = score, copy.deepcopy(self.module.state_dict()), 0, step
            return False
        self.bad += 1
        return self.patience is not None and self.bad >= self.patience

    def restore(self) -> None:
        """Load the best weights seen into the module."""
        self.module.load_state_dict(self.best_state)

    def state_dict(self) -> dict[str, Any]:
        return {"best": self.best, "best_state": self.best_state, "bad": self.bad, "best_step": self.best_step}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        best = state["best"]
        self.best = tuple(float(b) for b in best) if isinstance(best, (list, tuple)) else float(best)
        self.best_state, self.bad = state["best_state"], int(state["bad"])
        self.best_step = state.get("best_step")


@torch.no_grad()
def evaluate_split(loss_module, data: TensorDict, batch: int = 65536) -> dict[str, float]:
    """Loss and mean heading error (degrees) of ``loss_module``'s network on a split."""
    loss_module.net.eval()
    n = data.batch_size[0]
    if n == 0:
        return {"loss": float("nan"), "heading_err_deg": float("nan")}
    loss, err = 0.0, []
    for s in range(0, n, batch):
        d = data[s : s + batch]
        value, e = loss_module.evaluate(d)
        loss += value * d.batch_size[0]
        err.append(e)
    return {"loss": loss / n, "heading_err_deg": float(torch.cat(err).mean())}


def _data_hint(d: TensorDict) -> str:
    """What in a minibatch is non-finite (for :class:`NonFiniteError`'s message)."""
    bad = [f"{int((~torch.isfinite(d[k])).any(-1).sum())} of {d.batch_size[0]} {k} rows"
           for k in ("target", "obs") if k in d.keys() and not bool(torch.isfinite(d[k]).all())]
    return f" ({', '.join(bad)} in this batch are not finite: check the dataset)" if bad else ""


def fit(
    loss_module,
    train: TensorDict,
    val: TensorDict,
    *,
    epochs: int,
    batch_size: int,
    optim: OptimSettings,
    patience: int,
    min_delta: float,
    generator: torch.Generator,
    round_idx: int = 0,
    on_epoch: Callable[[dict[str, Any]], None] | None = None,
    resume: dict[str, Any] | None = None,
    train_eval_samples: int = 0,
) -> list[dict[str, Any]]:
    """Train ``loss_module.net`` in place; early-stop on the validation loss and keep the best weights.

    Returns one metrics row per epoch; epoch 0 is measured before any update. After every epoch
    ``on_epoch(state)`` receives the loop's complete state (plain tensors and numbers); ``resume=state``
    continues from it (same weights, optimiser moments, schedule, counters and generator state).
    ``train_eval_samples > 0`` measures the ``train_eval_*`` columns on an evenly strided subset of at most that
    many training samples (the whole split costs a third of a large fit, and the subset draws nothing from
    ``generator``): the weights are the same, because early stopping monitors the validation split. Without a
    validation split the monitor is the whole training split.
    """
    net = loss_module.net
    opt = make_optimizer(net.parameters(), optim)
    sched = make_scheduler(opt, optim, epochs)
    monitor = val if val.batch_size[0] > 0 else train
    stopper = EarlyStopping(net, patience, min_delta)
    rows: list[dict[str, Any]] = []
    n_tr = train.batch_size[0]
    train_eval = train
    if train_eval_samples > 0 and monitor is val and n_tr > train_eval_samples:
        train_eval = train[torch.arange(0, n_tr, -(-n_tr // train_eval_samples), device=train.device)]

    def record(epoch: int, train_loss: float) -> dict[str, Any]:
        tr = evaluate_split(loss_module, train_eval)
        va = evaluate_split(loss_module, val)
        row = {
            "round": round_idx, "epoch": epoch, "lr": opt.param_groups[0]["lr"],
            "train_loss": train_loss if epoch > 0 else tr["loss"], "train_eval_loss": tr["loss"],
            "train_heading_err_deg": tr["heading_err_deg"], "val_loss": va["loss"],
            "val_heading_err_deg": va["heading_err_deg"], "n_train": n_tr, "n_val": val.batch_size[0],
            "n_train_eval": train_eval.batch_size[0],
        }
        rows.append(row)
        return row

    if resume is None:
        record(0, float("nan"))
        stopper.best = evaluate_split(loss_module, monitor)["loss"]
        start, stopped = 1, False
    else:
        net.load_state_dict(resume["net"])
        opt.load_state_dict(resume["optimizer"])
        sched.load_state_dict(resume["scheduler"])
        stopper.load_state_dict(resume["stopper"])
        generator.set_state(resume["generator"])
        rows = [dict(r) for r in resume["rows"]]
        start, stopped = int(resume["epoch"]) + 1, bool(resume["stopped"])
    n = train.batch_size[0]
    for epoch in range(start, epochs + 1):
        if stopped:
            break
        net.train()
        perm = torch.randperm(n, generator=generator).to(train.device)
        total = 0.0
        for b, s in enumerate(range(0, n, batch_size)):
            d = train[perm[s : s + batch_size]]
            loss = loss_module(d)["loss_heading"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            check_finite(loss, net.parameters(), f"round {round_idx}, epoch {epoch}, batch {b + 1}",
                         lambda d=d: _data_hint(d))
            opt.step()
            total += float(loss.detach()) * d.batch_size[0]
        row = record(epoch, total / max(n, 1))
        sched.step()
        score = row["val_loss"] if monitor is val else row["train_eval_loss"]
        stopped = stopper.update(score, epoch)
        if on_epoch is not None:
            on_epoch({
                "epoch": epoch, "stopped": stopped, "rows": [dict(r) for r in rows], "net": net.state_dict(),
                "optimizer": opt.state_dict(), "scheduler": sched.state_dict(), "stopper": stopper.state_dict(),
                "generator": generator.get_state(),
            })
    stopper.restore()
    rows[-1]["best_monitor_loss"] = stopper.best
    return rows
