"""Run directories and seeding shared by every command and trainer.

A run directory (``runs/<name>-<timestamp>`` or the ``--out`` folder) holds

- ``config.yaml``: the resolved configuration (:func:`learngame.infra.config.to_dict` of the dataclass),
- ``meta.json``: seed, command line, library versions, git commit, device, start and end time,
- metrics as CSV and JSON (:meth:`RunDir.write_metrics`), and figures / artefacts under :meth:`RunDir.path`.

Nothing in a run directory other than ``meta.json`` depends on the wall clock, so two runs with the
same seed write identical metric files.

Output folders follow one rule for every command (:func:`claim_output`, :func:`add_output_arguments`): a folder
that already holds a run or a dataset is refused unless ``--resume`` (the same run, where the command can
continue one) or ``--overwrite`` (its files are removed first) is given; a folder holding anything else is
never deleted. A run that fails or is interrupted says so in its ``meta.json`` (``status``), or, when it had
written nothing but its ``config.yaml`` / ``meta.json``, is removed again (:func:`fail_active`).

Size (~510 lines): the run directory, the one output-folder rule and the interruption bookkeeping are the
contract every command follows; they are kept in one module so that the rule is read in one place.
"""

from __future__ import annotations

import csv
import datetime as _dt
import io
import json
import math
import os
import platform
import random
import subprocess
import sys
from collections.abc import Iterable, Mapping, Sequence
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from learngame.infra.config import ConfigError
from learngame.infra.fsutil import torch_save_atomic, with_path, write_json_atomic, write_text_atomic

VERSIONED_PACKAGES = ("torch", "torchrl", "tensordict", "gymnasium", "numpy", "learngame")


def seed_everything(seed: int, device: str = "cpu") -> Any:
    """Seed Python's, NumPy's and torch's global generators; return a fresh ``torch.Generator``.

    The returned generator lives on ``device`` (CPU by default, so sampled scenarios are the same on
    every device, see :func:`learngame.game.scenario.sample_params`). Same seed -> same numbers.
    """
    import numpy as np
    import torch

    seed = int(seed)
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    gen = torch.Generator(device=device)
    gen.manual_seed(seed)
    return gen


def package_versions(names: Iterable[str] = VERSIONED_PACKAGES) -> dict[str, str | None]:
    """Installed versions of ``names`` (``None`` when a package is missing) plus Python's."""
    out: dict[str, str | None] = {"python": platform.python_version()}
    for n in names:
        try:
            out[n] = metadata.version(n)
        except metadata.PackageNotFoundError:
            out[n] = None
    return out


def git_commit(path: str | Path | None = None) -> str | None:
    """Commit hash of the checkout holding ``path`` (default: this package), ``+dirty`` if modified."""
    cwd = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=cwd, capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=cwd, capture_output=True, text=True,
            timeout=5, check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}+dirty" if dirty else head or None


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _jsonable(x: Any) -> Any:
    """Plain JSON data from tensors / numpy scalars / dataclasses; non-finite floats become strings."""
    import dataclasses

    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        from learngame.infra.config import to_dict

        return _jsonable(to_dict(x))
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if hasattr(x, "tolist") and callable(x.tolist):  # torch / numpy arrays and scalars
        return _jsonable(x.tolist())
    if isinstance(x, float) and not math.isfinite(x):
        return str(x)
    if isinstance(x, Path):
        return str(x)
    return x


class RunDir:
    """One run's output folder.

    Args:
        name: run name; the folder is ``<root>/<name>-<UTC timestamp>`` (a ``-2``, ``-3`` ... suffix
            avoids clashes) unless ``out`` is given.
        out: explicit folder (created if missing). A folder that already holds another run is refused
            (:class:`OutputExistsError`) unless ``resume`` (the caller continues that run) or it was emptied
            by :func:`claim_output` with ``overwrite``.
        root: parent of timestamped folders, relative to the working directory by default.
        config: a config dataclass (or mapping) written to ``config.yaml``.
        seed: recorded in ``meta.json``.
        device: recorded in ``meta.json``.
        argv: command line recorded in ``meta.json`` (default ``sys.argv``).
        resume: reopen the run in ``out`` (the trainers' ``--resume``).

    ``meta.json`` is written on creation and again by :meth:`finish` (adds ``end_time`` and any extra
    fields). Use as a context manager to call :meth:`finish` automatically. Until it finishes the run is
    *active*: a failure or Ctrl-C in the CLI marks it (:func:`fail_active`).
    """

    def __init__(
        self,
        name: str,
        out: str | Path | None = None,
        root: str | Path = "runs",
        config: Any = None,
        seed: int | None = None,
        device: str | None = None,
        argv: Sequence[str] | None = None,
        resume: bool = False,
    ) -> None:
        if out is not None:
            self.root = Path(out)
            if self.root.exists() and not self.root.is_dir():
                raise ValueError(f"--out: {self.root} exists and is not a directory")
            if not resume:
                kind, what = inspect_folder(self.root)
                if kind is not None:
                    raise OutputExistsError(
                        f"--out: {self.root} already holds {what}; pass --overwrite to replace it or choose another --out")
            self._created = _first_missing(self.root)
            try:
                self.root.mkdir(parents=True, exist_ok=True)
            except OSError as e:
                raise with_path(e, self.root) from None
        else:
            stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%d-%H%M%S")
            base = Path(root) / f"{name}-{stamp}"
            self._created = _first_missing(base)
            cand, i = base, 1
            while True:
                try:
                    cand.mkdir(parents=True, exist_ok=False)
                    break
                except FileExistsError:
                    i += 1
                    cand = base.with_name(f"{base.name}-{i}")
                except OSError as e:
                    raise with_path(e, cand) from None
            if cand != base:
                self._created = cand
            self.root = cand
        self.name = name
        self.meta: dict[str, Any] = {
            "name": name,
            "kind": _COMMAND[0],
            "seed": seed,
            "command": list(sys.argv if argv is None else argv),
            "cwd": os.getcwd(),
            "versions": package_versions(),
            "git_commit": git_commit(),
            "device": device,
            "start_time": _now(),
            "end_time": None,
            "status": "running",
        }
        _ACTIVE.append(self)
        if config is not None:
            self.write_config(config)
        self._write_meta()

    # ------------------------------------------------------------------------------------------
    def path(self, name: str | Path) -> Path:
        """``<run dir>/name`` (parent folders are created), for figures and other artefacts."""
        p = self.root / name
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise with_path(e, p.parent) from None
        return p

    def write_config(self, config: Any, name: str = "config.yaml") -> Path:
        """Write the resolved config (dataclass via :func:`learngame.infra.config.to_dict`, or a mapping) as YAML."""
        data = _jsonable(config)
        p = self.path(name)
        write_text_atomic(p, yaml.safe_dump(data, sort_keys=False))
        return p

    def write_text(self, name: str, text: str) -> Path:
        """Write ``text`` to ``<run dir>/name`` atomically (a full disk is an ``OSError`` naming the file)."""
        p = self.path(name)
        write_text_atomic(p, text)
        return p

    def write_json(self, name: str, obj: Any) -> Path:
        """Write ``obj`` as indented JSON to ``<run dir>/name``."""
        return write_json_atomic(self.path(name), _jsonable(obj))

    def write_metrics(self, rows: Sequence[Mapping[str, Any]], name: str = "metrics") -> tuple[Path, Path]:
        """Write a list of flat rows as ``name.csv`` and ``name.json`` (a JSON list); returns both paths.

        CSV columns are the union of the rows' keys in first-seen order; missing cells are empty.
        """
        rows = [_jsonable(dict(r)) for r in rows]
        cols: list[str] = []
        for r in rows:
            for k in r:
                if k not in cols:
                    cols.append(k)
        csv_path = self.path(f"{name}.csv")
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: (json.dumps(v) if isinstance(v, (list, dict)) else v) for k, v in r.items()})
        write_text_atomic(csv_path, buf.getvalue())
        json_path = self.write_json(f"{name}.json", rows)
        return csv_path, json_path

    def finish(self, **extra: Any) -> Path:
        """Record the end time (and ``extra`` fields, e.g. ``status``) in ``meta.json``; the run is no longer active."""
        self.meta.update(_jsonable(extra))
        self.meta["end_time"] = _now()
        if self.meta.get("status") == "running":
            self.meta["status"] = "ok"
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        return self._write_meta()

    def fail(self, status: str) -> str:
        """After a failure: remove the folder if the run wrote nothing but ``config.yaml`` / ``meta.json`` (and
        empty folders) into a folder it created, else record ``status`` in ``meta.json`` (best effort: on a full
        disk even that may fail). Returns what was done, for the one-line message."""
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        if self._created is not None and _only_bookkeeping(self.root):
            _remove_created(self.root, self._created)
            return "removed"
        self.meta.update(status=status, end_time=_now())
        try:
            self._write_meta()
        except OSError:
            return "unmarked"
        return "marked"

    def _write_meta(self) -> Path:
        return self.write_json("meta.json", self.meta)

    def __enter__(self) -> RunDir:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.finish(status="ok")
        elif self in _ACTIVE:
            self.fail(failure_status(exc))

    def __fspath__(self) -> str:
        return str(self.root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.root)!r})"


# ------------------------------------------------------------------------------------------------------
# Output folders: one rule for every command
# ------------------------------------------------------------------------------------------------------

RUN_FILES = ("meta.json", "config.yaml")
"""What every run directory holds from its first moment (a run that wrote nothing else can be removed)."""
DATASET_FORMAT = "learngame-expert-dataset"

_ACTIVE: list[RunDir] = []
"""Runs of this process that have not finished (newest last)."""
_COMMAND: list[str | None] = [None]
"""The CLI command running in this process (recorded as ``kind`` in ``meta.json``), ``None`` for library use."""


class OutputExistsError(ConfigError):
    """The output folder holds another run (or a dataset, or files that are not learngame's); the message says
    which and what to pass."""


def set_command(name: str | None) -> None:
    """Record which CLI command runs (``meta.json``'s ``kind``; checked by ``--resume``)."""
    _COMMAND[0] = name


def failure_status(e: BaseException | None) -> str:
    """``meta.json``'s ``status`` after ``e``: ``interrupted`` for Ctrl-C, else ``failed: <Type>: <message>``."""
    if isinstance(e, KeyboardInterrupt):
        return "interrupted"
    from learngame.infra.config import one_line

    return f"failed: {type(e).__name__}: {one_line(e, 300)}" if e is not None else "failed"


def fail_active(e: BaseException | None) -> list[tuple[Path, str]]:
    """Mark (or remove, see :meth:`RunDir.fail`) every active run after ``e``; returns ``[(folder, what)]``."""
    done = []
    for run in list(reversed(_ACTIVE)):
        done.append((run.root, run.fail(failure_status(e))))
    return done


def _first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist yet (``None`` if ``path`` exists)."""
    missing = None
    for p in (path, *path.parents):
        if p.exists():
            break
        missing = p
    return missing


def _only_bookkeeping(folder: Path) -> bool:
    """Whether ``folder`` holds nothing but :data:`RUN_FILES` and empty folders."""
    try:
        for dirpath, _, files in os.walk(folder):
            for f in files:
                if not (Path(dirpath) == folder and f in RUN_FILES):
                    return False
    except OSError:
        return False
    return True


def _remove_created(folder: Path, top: Path) -> None:
    """Remove ``folder`` and its parents up to ``top`` (the outermost folder this run created) while empty."""
    import shutil

    shutil.rmtree(folder, ignore_errors=True)
    for p in folder.parents:
        if not p.is_relative_to(top):
            break
        try:
            p.rmdir()
        except OSError:
            break


def inspect_folder(path: str | Path) -> tuple[str | None, str]:
    """What ``path`` holds: ``(kind, description)``.

    ``kind`` is ``None`` (missing or empty), ``"run:<command>"`` (a learngame run directory; ``<command>`` is
    the CLI command that made it, ``?`` when unknown), ``"dataset"`` (a ``learngame generate`` folder) or
    ``"other"`` (files that are not learngame's).
    """
    path = Path(path)
    try:
        entries = sorted(p.name for p in path.iterdir())
    except FileNotFoundError:
        return None, "nothing"
    except NotADirectoryError:
        return "other", "a file"
    except OSError as e:
        raise with_path(e, path) from None
    if not entries:
        return None, "nothing"
    manifest = path / "manifest.json"
    if manifest.is_file():
        try:
            if json.loads(manifest.read_text()).get("format") == DATASET_FORMAT:
                return "dataset", "a dataset of `generate` (manifest.json)"
        except (OSError, ValueError, AttributeError):
            pass
    meta = path / "meta.json"
    if meta.is_file():
        try:
            m = json.loads(meta.read_text())
        except (OSError, ValueError):
            m = None
        if isinstance(m, dict) and "start_time" in m:
            cmd = m.get("kind") or "?"
            status = m.get("status") or ("finished" if m.get("end_time") else "unfinished")
            what = "a learngame run" if cmd == "?" else f"a `{cmd}` run"
            return f"run:{cmd}", f"{what} ({m.get('name')!r}, started {m.get('start_time')}, {status})"
    shown = ", ".join(entries[:3]) + (", ..." if len(entries) > 3 else "")
    return "other", f"{len(entries)} entr{'y' if len(entries) == 1 else 'ies'} that are not a learngame run ({shown})"


def claim_output(
    out: str | Path | None, command: str, *, resume: bool = False, overwrite: bool = False,
    resumable: bool = False, dataset: bool = False,
) -> Path | None:
    """Check (and with ``overwrite`` empty) the output folder ``out`` of ``command`` BEFORE any work starts.

    - missing or empty: fine (``--resume`` of a run needs one, except for a dataset, whose ``--resume`` may
      start it: the 2nd..Nth ``--shard`` process);
    - another run or a dataset: refused, naming it, unless ``resume`` (the command must be ``resumable`` and the
      folder hold a run of the same command, or a dataset for ``dataset`` commands) or ``overwrite`` (its files
      are removed now);
    - anything else (a folder of one's own files): refused, also with ``overwrite``: it is never deleted.

    Returns ``out`` as a ``Path`` (``None`` stays ``None``: the run picks a fresh timestamped folder).
    """
    if resume and overwrite:
        raise ConfigError("--resume/--overwrite: give one of them (continue the run, or replace it)")
    if resume and not resumable:
        raise ConfigError(f"--resume: `{command}` cannot continue a run; pass --overwrite to start it again")
    if out is None:
        if resume:
            raise ConfigError("--resume: needs --out DIR, the run directory to continue")
        return None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out: {out} exists and is not a directory")
    kind, what = inspect_folder(out)
    mine = "dataset" if dataset else f"run:{command}"
    if resume:
        if kind is None and not dataset:
            raise ConfigError(f"--resume: {out} is not a run directory (it is empty or missing); drop --resume")
        if kind not in (None, mine) and not (kind == "run:?" and not dataset):
            raise OutputExistsError(f"--resume: {out} holds {what}, not a `{command}` "
                                    f"{'dataset' if dataset else 'run'}; choose its own --out")
        return out
    if kind is None:
        return out
    if kind == "other":
        raise OutputExistsError(f"--out: {out} holds {what}; learngame does not delete them (also not with "
                                "--overwrite): choose an empty or new folder")
    if not overwrite:
        again = "--resume to continue it, --overwrite" if resumable and kind == mine else "--overwrite"
        raise OutputExistsError(f"--out: {out} already holds {what}; pass {again} to replace it, or choose another --out")
    _empty_folder(out)
    return out


def _empty_folder(folder: Path) -> None:
    """Remove everything inside ``folder`` (``--overwrite``); errors name the path."""
    import shutil

    for p in sorted(folder.iterdir()):
        try:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()
        except OSError as e:
            raise with_path(e, p) from None


def add_output_arguments(p: Any, *, resumable: bool = False, what: str = "run directory",
                         default: str = "runs/<name>-<timestamp>") -> None:
    """``--out`` and ``--overwrite`` (and ``--resume`` for a ``resumable`` command) on a CLI command."""
    p.add_argument("--out", metavar="DIR", default=None, help=f"{what} (default {default})")
    if resumable:
        p.add_argument("--resume", action="store_true", help=f"continue the {what} in --out (same config)")
    p.add_argument("--overwrite", action="store_true",
                   help="--out holds an earlier run or dataset: delete its files first and start again")


def claim_from_args(args: Any, command: str, *, resumable: bool = False, dataset: bool = False,
                    out: str | Path | None = None) -> Path | None:
    """:func:`claim_output` of a command's parsed ``--out`` / ``--resume`` / ``--overwrite`` flags."""
    return claim_output(args.out if out is None else out, command, resume=getattr(args, "resume", False),
                        overwrite=getattr(args, "overwrite", False), resumable=resumable, dataset=dataset)


def save_trajectory(path: str | Path, traj: Any, params: Any) -> Path:
    """Save a simulated batch as a plain ``torch.save`` dict ``{"trajectory": {key: tensor}, "params": {...}}``.

    ``traj`` is the ``[B, T + 1]`` TensorDict of :func:`learngame.simulate.simulate`, ``params`` the ``[B]``
    scenario TensorDict; tensors are moved to the CPU. Loadable with ``torch.load(path, weights_only=True)``.
    """
    path = Path(path)
    torch_save_atomic(  # atomic: a reader never sees a half-written file; a full disk names the file
        {"trajectory": {k: v.detach().cpu() for k, v in traj.items()},
         "params": {k: v.detach().cpu() for k, v in params.items()}},
        path,
    )
    return path


def load_trajectory(path: str | Path, device: str = "cpu") -> tuple[Any, Any]:
    """Inverse of :func:`save_trajectory`: ``(traj [B, T + 1], params [B])`` TensorDicts on ``device``."""
    import torch
    from tensordict import TensorDict

    data = torch.load(Path(path), map_location=device, weights_only=True)
    tr, pa = data["trajectory"], data["params"]
    B, T1 = tr["t"].shape[:2]
    return TensorDict(tr, batch_size=[B, T1], device=device), TensorDict(pa, batch_size=[B], device=device)
