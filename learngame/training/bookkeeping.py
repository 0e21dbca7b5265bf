"""Run bookkeeping shared by the trainers: run directory, checkpoints with provenance, resume state, loggers.

A :class:`TrainingRun` is a :class:`learngame.infra.runs.RunDir` (``config.yaml``, ``meta.json``, metrics CSV/JSON,
figures) plus

- ``checkpoints/``: policies written by :func:`learngame.policies.checkpoint.save_policy`, whose header
  carries the resolved training config, the data / start provenance (``git_commit_at_start``: the code
  that ran, read when the run started) and the metrics;
- ``resume/``: the trainer's state after each completed unit of work (an epoch, a round), written
  atomically with :func:`atomic_save` and read back with ``weights_only=True``. ``TrainingRun(...,
  resume=True)`` reopens an existing run directory, refuses a config that differs from the saved one
  (naming the first differing key), and records the restart in ``meta.json`` (``resumed``).
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import yaml

from learngame.infra.config import ConfigError, to_dict
from learngame.infra.digest import sources_sha256
from learngame.infra.runs import RunDir, _jsonable, git_commit

IGNORED_ON_RESUME = ("progress", "logger", "tensorboard")
"""Config keys a resumed run may change (they do not affect any number)."""
DTYPES = ("float32", "float64")


@dataclass
class RunSettings:
    """The settings every training job shares (the base of ``DistillConfig`` and ``FinetuneConfig``): how a run is
    named, seeded, placed and reported; none of them is the algorithm's."""

    name: str = "run"
    """Run name (the run folder is ``runs/<name>-<timestamp>`` unless ``--out`` is given)."""
    seed: int = 0
    """Seed of every random draw (scenarios, splits, initialisation, minibatches, true rho with its own stream)."""
    device: str = "cpu"
    """Torch device of the simulation and the training."""
    dtype: str = "float64"
    """Simulation dtype (the networks train in float32 / keep their checkpoint dtype)."""
    logger: str = "csv"
    """Scalar logger through torchrl's interface: csv (``<run>/logs``), tensorboard (``<run>/tensorboard``), mlflow,
    wandb or none (:func:`make_logger`)."""
    tensorboard: bool = False
    """Legacy switch: ``true`` selects ``logger: tensorboard``."""
    plots: bool = True
    """Write the learning-curve figures."""
    progress: bool = False
    """Show progress bars (and a line per round on stderr)."""

    def validate_run(self) -> None:
        """The shared fields' checks (one line naming the key)."""
        if self.dtype not in DTYPES:
            raise ConfigError(f"dtype: must be float32 or float64, got {self.dtype!r}")
        validate_logger(self.logger)


def rng_state(generator: torch.Generator) -> dict[str, torch.Tensor]:
    """The run's random state for ``resume/``: its generator and torch's global RNG."""
    return {"generator": generator.get_state(), "torch": torch.get_rng_state()}


def restore_rng(generator: torch.Generator, state: dict[str, torch.Tensor]) -> None:
    """Undo :func:`rng_state`: the resumed run draws what the uninterrupted one would have."""
    generator.set_state(state["generator"])
    torch.set_rng_state(state["torch"])


def expert_source_digest() -> str:
    """SHA-256 of the expert solvers' sources (``learngame/experts/**/*.py``): which expert version labelled the data."""
    return sources_sha256("experts")


def atomic_save(obj: Any, path: str | Path) -> Path:
    """``torch.save`` to ``path`` atomically and durably (:func:`learngame.infra.fsutil.torch_save_atomic`).

    A reader (or a resumed run) sees the previous complete file or the new one, never a partial one; a failed
    write (a full disk) is an ``OSError`` naming the file and leaves no temporary file behind.
    """
    from learngame.infra.fsutil import torch_save_atomic

    return torch_save_atomic(obj, path)


def _first_difference(a: Any, b: Any, prefix: str = "") -> str | None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in list(a) + [k for k in b if k not in a]:
            if prefix == "" and k in IGNORED_ON_RESUME:
                continue
            d = _first_difference(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else str(k))
            if d is not None:
                return d
        return None
    return None if a == b else (prefix or "<config>")


class TrainingRun(RunDir):
    """The run directory of one training run: a :class:`RunDir` plus ``checkpoints/`` and ``resume/`` (see the
    module docstring)."""

    def __init__(
        self, name: str, config: Any, *, out: str | Path | None = None, root: str | Path = "runs", seed: int | None = None,
        device: str | None = None, resume: bool = False,
    ) -> None:
        self.resumed = False
        previous_meta: dict[str, Any] | None = None
        if resume:
            if out is None:
                raise ConfigError("--resume: needs --out DIR, the run directory to continue")
            root_dir = Path(out)
            if not (root_dir / "config.yaml").is_file() or not (root_dir / "meta.json").is_file():
                raise ConfigError(f"--resume: {root_dir} is not a run directory (no config.yaml / meta.json)")
            saved = yaml.safe_load((root_dir / "config.yaml").read_text())
            now = _jsonable(to_dict(config))
            diff = _first_difference(now, saved)
            if diff is not None:
                raise ConfigError(f"--resume: {diff}: the config differs from the one {root_dir} was started with")
            previous_meta = json.loads((root_dir / "meta.json").read_text())
        super().__init__(name, out=out, root=root, config=config, seed=seed, device=device, resume=resume)
        if previous_meta is not None:
            restart = {
                "time": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                "git_commit": git_commit(), "command": list(sys.argv),
            }
            meta = dict(previous_meta)
            meta["resumed"] = list(previous_meta.get("resumed") or []) + [restart]
            meta["end_time"] = None
            meta["status"] = "running"
            self.meta = meta
            self._write_meta()
            self.resumed = self.has_state()
        self.ckpt_dir = self.path("checkpoints")
        self.ckpt_dir.mkdir(exist_ok=True)

    @property
    def git_commit_at_start(self) -> str | None:
        """The commit the run started from (``meta.json``), not the one at save time."""
        return self.meta.get("git_commit")

    # -------------------------------------------------------------------------------------------
    def save_policy(
        self, name: str, net, *, player: str, policy_cfg, train_config: Any, dataset: Any, metrics: Any
    ) -> Path:
        """``checkpoints/<name>`` with the full header (training config, data/start provenance, metrics)."""
        from learngame.policies.checkpoint import save_policy

        return save_policy(
            self.ckpt_dir / name, net, player=player, policy_cfg=policy_cfg, train_config=train_config,
            dataset=dataset, metrics=metrics,
        )

    # -------------------------------------------------------------------------------------------
    def state_path(self, name: str = "state.pt") -> Path:
        return self.path(Path("resume") / name)

    def has_state(self, name: str = "state.pt") -> bool:
        return (self.root / "resume" / name).is_file()

    def save_state(self, state: dict[str, Any], name: str = "state.pt") -> Path:
        """Write a resume state (tensors, numbers, strings, lists, dicts) atomically."""
        return atomic_save(state, self.state_path(name))

    def load_state(self, name: str = "state.pt", device: str | torch.device = "cpu") -> dict[str, Any]:
        path = self.root / "resume" / name
        try:
            return torch.load(path, map_location=device, weights_only=True)
        except FileNotFoundError:
            raise ConfigError(f"--resume: {path} is missing; the run cannot be continued") from None
        except Exception as e:  # noqa: BLE001 - a damaged state is one line, never a partial resume
            first = str(e).splitlines()[0][:120] if str(e) else e.__class__.__name__
            raise ConfigError(f"--resume: cannot read {path} ({first})") from None


LOGGERS = ("csv", "tensorboard", "mlflow", "wandb", "none")
"""Values of a training config's ``logger``: torchrl's loggers by ``torchrl.record.loggers.get_logger`` name."""
_LOGGER_PACKAGES = {"tensorboard": "tensorboard", "mlflow": "mlflow", "wandb": "wandb"}


def validate_logger(kind: str, prefix: str = "logger") -> None:
    """``kind`` must be one of :data:`LOGGERS` (one line naming the key otherwise)."""
    if kind not in LOGGERS:
        raise ConfigError(f"{prefix}: unknown logger {kind!r}; choose from {', '.join(LOGGERS)}")


def make_logger(kind: str | bool, name: str, run: TrainingRun, tensorboard: bool = False):
    """The run's scalar logger through torchrl's logger interface (``torchrl.record.loggers.get_logger``).

    ``kind``: ``"csv"`` (the default of the training configs; ``<run>/logs/<name>/scalars/*.csv``),
    ``"tensorboard"`` (``<run>/tensorboard``), ``"mlflow"`` (tracking URI ``<run>/mlruns`` unless
    ``MLFLOW_TRACKING_URI`` is set), ``"wandb"`` (offline, in ``<run>/logs``) or ``"none"``. The legacy
    ``tensorboard: true`` (or a bool ``kind``) selects TensorBoard. A logger whose package is missing is a
    one-line error naming the package, at the start of the run. Returns ``None`` for ``"none"``.
    """
    key = "logger"
    if isinstance(kind, bool):  # the former make_logger(enabled, ...) signature
        kind, key = ("tensorboard" if kind else "none"), "tensorboard"
    if tensorboard:
        kind, key = "tensorboard", "tensorboard"
    validate_logger(kind)
    if kind == "none":
        return None
    pkg = _LOGGER_PACKAGES.get(kind)
    if pkg is not None:
        import importlib.util

        if importlib.util.find_spec(pkg) is None:
            what = "needs" if key == kind else f"{kind} needs"
            raise ConfigError(f"{key}: {what} the {pkg} package (pip install {pkg})")
    from torchrl.record.loggers import get_logger

    log_dir = run.path("tensorboard" if kind == "tensorboard" else "logs")
    kwargs: dict[str, Any] = {}
    if kind == "mlflow":
        kwargs["mlflow_kwargs"] = {"tracking_uri": os.environ.get("MLFLOW_TRACKING_URI") or run.path("mlruns").as_uri()}
    elif kind == "wandb":
        kwargs["wandb_kwargs"] = {"offline": True, "save_dir": str(log_dir)}
    try:
        return get_logger(kind, str(log_dir), name, **kwargs)
    except ImportError as e:
        raise ConfigError(f"logger: {kind}: {e}") from None
