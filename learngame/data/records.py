"""Reading a ``learngame generate`` dataset: its format, which chunks are complete, the records as TensorDicts.

The writing half (chunk seeds, rollouts, manifest, resume) is the ``generate`` job
(:mod:`learngame.jobs.generate`); the storage rules both halves follow (durable chunk folders, the SHA-256
seal, writer locks, read-only memmap reads) are :mod:`learngame.data.store`. Distillation, the benchmarks and
the tests read datasets through this module only, so a reader never imports a job.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from learngame.data.store import chunk_dir, chunk_indices, chunk_problem, read_td

FORMAT = "learngame-expert-dataset"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
"""Format 1: chunks without file sizes/hashes (read, not resumed); format 2: verified durable chunks."""


def _version(root: Path) -> int:
    try:
        v = json.loads((root / "manifest.json").read_text()).get("format_version", 1)
    except (OSError, ValueError, AttributeError):
        return FORMAT_VERSION
    return v if isinstance(v, int) else FORMAT_VERSION


def chunk_problems(root: str | Path, deep: bool = False) -> dict[int, str]:
    """``{chunk: why}`` for chunk folders under ``root`` that are not complete and intact (see
    :func:`learngame.data.store.chunk_problem`; ``deep`` also checks every file's SHA-256)."""
    root = Path(root)
    version = _version(root)
    out = {}
    for i in chunk_indices(root):
        why = chunk_problem(chunk_dir(root, i), version, deep)
        if why is not None:
            out[i] = why
    return out


def completed_chunks(root: str | Path) -> list[int]:
    """Indices of the chunks of the dataset at ``root`` that were written completely (sizes verified)."""
    root = Path(root)
    version = _version(root)
    return [i for i in chunk_indices(root) if chunk_problem(chunk_dir(root, i), version) is None]


def _check_dataset(root: Path) -> dict[str, Any]:
    man = root / "manifest.json"
    if not man.is_file():
        raise FileNotFoundError(f"{root}: not a generated dataset (no manifest.json)")
    try:
        manifest = json.loads(man.read_text())
    except ValueError:
        raise ValueError(f"{man}: corrupt manifest (not JSON)") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT or \
            manifest.get("format_version") not in READABLE_VERSIONS:
        got = manifest.get("format") if isinstance(manifest, dict) else None
        ver = manifest.get("format_version") if isinstance(manifest, dict) else None
        raise ValueError(f"{root}: unsupported dataset format {got!r} v{ver}")
    return manifest


def _summary_incomplete(root: Path) -> str | None:
    """Why ``summary.json`` says the dataset is unfinished (``None``: it says complete, or there is none)."""
    try:
        summary = json.loads((root / "summary.json").read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError):
        return "its summary.json is unreadable"
    if isinstance(summary, dict) and summary.get("complete") is False:
        return f"its summary.json says complete: false ({summary.get('chunks_done')}/{summary.get('n_chunks')} chunks)"
    return None


def _load(root: str | Path, part: str, require_complete: bool, device: str | torch.device | None,
          verify: bool = False) -> TensorDict:
    root = Path(root)
    manifest = _check_dataset(root)
    bad = chunk_problems(root, deep=verify)
    if bad:  # a chunk folder under its final name is complete by construction: anything else is damage
        i, why = next(iter(sorted(bad.items())))
        raise ValueError(f"{chunk_dir(root, i)}: damaged chunk ({why}); rerun generate with --resume to repair it")
    chunks = completed_chunks(root)
    if not chunks:
        raise ValueError(f"{root}: dataset holds no completed chunk yet")
    if require_complete:
        n = int(manifest["n_chunks"])
        missing = [i for i in range(n) if i not in set(chunks)]
        why = (f"chunk {missing[0]:06d} is missing ({len(chunks)}/{n} chunks)" if missing
               else _summary_incomplete(root))
        if why is not None:
            raise ValueError(f"{root}: dataset is incomplete: {why}; finish it with generate --resume, or pass "
                             "--allow-partial to use what is there")
    tds = [read_td(chunk_dir(root, i) / part) for i in chunks]  # read-only reads: a load never writes
    out = torch.cat(tds, dim=0) if len(tds) > 1 else tds[0]
    return out.to(device) if device is not None else out


def load_dataset(path: str | Path, require_complete: bool = True, device: str | torch.device | None = None,
                 verify: bool = False) -> TensorDict:
    """All decision records of a generated dataset as one in-memory TensorDict ``[N_steps]`` (chunk order).

    A dataset with chunks missing (a deleted chunk folder, an unfinished ``--shard``, ``summary.json`` saying
    ``complete: false``) raises ``ValueError`` unless ``require_complete=False`` (the CLI's
    ``--allow-partial``). A damaged chunk (a file missing, unlisted or of the wrong size; with ``verify``, any
    file not matching its SHA-256) raises ``ValueError`` naming it instead of loading partial data. Reading
    never writes to the dataset (:func:`learngame.data.store.read_td`).
    """
    return _load(path, "steps", require_complete, device, verify)


def load_episodes(path: str | Path, require_complete: bool = True, device: str | torch.device | None = None,
                  verify: bool = False) -> TensorDict:
    """Per-episode records ``[episodes]``: ``episode, params, final`` (state), ``outcome, t_end, steps``."""
    return _load(path, "episodes", require_complete, device, verify)


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The dataset's ``manifest.json`` (config, feature names, info keys, provenance)."""
    return _check_dataset(Path(path))
