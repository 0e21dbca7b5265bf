"""How a chunked expert dataset lives on disk safely: the writer lock, durable chunks, verification.

Used by :mod:`learngame.jobs.generate` (writing) and :mod:`learngame.data.records` (reading); the guarantees (README "Guarantees", ``tests/data/test_faults.py``):

- **One writer per chunk.** :func:`acquire_writer` takes an exclusive ``flock`` on
  ``OUT/.writers/shard-K-of-N.lock`` (holding the writer's pid, host, start time and command) while holding
  ``OUT/.lock`` for the few milliseconds of the check. A second writer whose chunks overlap a live writer's
  (the same shard, or any shard of another ``N`` sharing a chunk) is refused with one line naming the holder.
  ``flock`` locks die with their process, so a ``kill -9`` never leaves a stale lock behind.
- **A chunk is complete only when durable.** :func:`write_chunk` writes ``chunks/.tmp_chunk_XXXXXX/`` with
  ordinary ``write`` calls (no writes through a memory map, so a full disk is an ``ENOSPC`` ``OSError``, not
  a ``SIGBUS``), ``fsync``'s every file and folder, writes ``meta.json`` LAST with the size and SHA-256 of
  every file (the completion marker), renames the folder to ``chunk_XXXXXX`` and ``fsync``'s ``chunks/``.
- **Verification.** :func:`chunk_problem` checks a chunk against its ``meta.json`` (every file listed, no
  file unlisted, sizes always, hashes on request), so a resume repairs damaged chunks.
- **Reads never write.** :func:`read_td` reads a chunk's tensors with plain read-only ``read`` calls, checking
  every file's size against the shape and dtype tensordict recorded (a memory map with ``shared=True`` would
  silently extend a truncated file with zeros, on disk).

The on-disk layout of a chunk is tensordict's memmap layout (``TensorDict.load_memmap`` reads it).
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import os
import re
import shutil
import socket
import sys
from pathlib import Path
from typing import Any

from tensordict import TensorDict

from learngame.infra.digest import file_sha256
from learngame.infra.fsutil import fsync_dir, sync_tree, with_path, write_all, write_json_atomic

try:  # POSIX advisory locks; released by the kernel when the holder dies
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

CHUNK_PREFIX = "chunk_"
TMP_PREFIX = ".tmp_chunk_"
START_LOCK = ".lock"
WRITERS = ".writers"
MARKER = "meta.json"


class DatasetLockedError(ValueError):
    """Another live process is writing (some of) the same chunks; the message names it."""


def chunk_dir(root: Path, i: int) -> Path:
    return root / "chunks" / f"{CHUNK_PREFIX}{i:06d}"


def tmp_chunk_dir(root: Path, i: int) -> Path:
    return root / "chunks" / f"{TMP_PREFIX}{i:06d}"


# -------------------------------------------------------------------------------------------- locking


def _overlap(a: tuple[int, int], b: tuple[int, int], n_chunks: int) -> bool:
    """Whether shards ``a = (k, n)`` and ``b`` share a chunk index below ``n_chunks``."""
    return any(i % a[1] == a[0] and i % b[1] == b[0] for i in range(n_chunks))


def _holder(path: Path) -> dict[str, Any]:
    try:
        return json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        return {}


class WriterLock:
    """The exclusive right to write shard ``k/n`` of a dataset (see the module docstring)."""

    def __init__(self, root: Path, fd: int, path: Path) -> None:
        self.root, self.fd, self.path = root, fd, path

    def release(self) -> None:
        if self.fd < 0:
            return
        try:
            with _start_lock(self.root):
                try:
                    self.path.unlink()
                except OSError:
                    pass
        except OSError:
            pass
        finally:
            os.close(self.fd)  # closing releases the flock
            self.fd = -1

    def __enter__(self) -> WriterLock:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.release()


class _start_lock:  # noqa: N801 - used as a context manager
    """``OUT/.lock``, held (blocking) for the short check-and-take of a writer lock."""

    def __init__(self, root: Path) -> None:
        self.path = root / START_LOCK

    def __enter__(self) -> int:
        try:
            self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as e:
            raise with_path(e, self.path) from None
        fcntl.flock(self.fd, fcntl.LOCK_EX)
        return self.fd

    def __exit__(self, *exc: Any) -> None:
        fcntl.flock(self.fd, fcntl.LOCK_UN)
        os.close(self.fd)


def live_writer(root: Path) -> dict[str, Any] | None:
    """The holder record of a live writer of the dataset at ``root`` (``None`` if nobody writes it now)."""
    if fcntl is None:  # pragma: no cover
        return None
    for p in sorted((root / WRITERS).glob("shard-*-of-*.lock")):
        try:
            fd = os.open(p, os.O_RDWR)
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return _holder(p) or {"shard": p.stem}
        finally:
            os.close(fd)  # closing drops the probe's lock
    return None


def remove_stub(root: Path, created: Path | None) -> bool:
    """After a failed first run: remove what it wrote (manifest, lock files, empty ``chunks/``) when no chunk is
    complete and no other writer is alive, so that a plain re-run is not refused. ``created``: the outermost
    folder the run created (removed too). Returns whether anything was removed; never raises."""
    try:
        with _start_lock(root):
            if live_writer(root) is not None or chunk_indices(root):
                return False
            for p in root.iterdir():
                if p.name == START_LOCK:
                    continue
                if p.is_dir() and not p.is_symlink():
                    shutil.rmtree(p, ignore_errors=True)
                else:
                    p.unlink(missing_ok=True)
        (root / START_LOCK).unlink(missing_ok=True)
        if created is not None:
            for p in (root, *root.parents):
                if not p.is_relative_to(created):
                    break
                p.rmdir()
    except OSError:
        return False
    return True


def acquire_writer(root: Path, shard: tuple[int, int], n_chunks: int) -> WriterLock:
    """Lock shard ``shard = (k, n)`` of the dataset at ``root`` for writing; creates ``root`` if needed.

    Raises :class:`DatasetLockedError` (one line: who holds it, since when) when a live writer's chunks
    overlap these; removes the lock files of writers that died.
    """
    if fcntl is None:  # pragma: no cover
        raise OSError("learngame generate needs POSIX file locks (fcntl), not available on this platform")
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise with_path(e, root) from None
    k, n = shard
    with _start_lock(root):
        wdir = root / WRITERS
        try:
            wdir.mkdir(exist_ok=True)
        except OSError as e:
            raise with_path(e, wdir) from None
        for p in sorted(wdir.glob("shard-*-of-*.lock")):
            try:
                fd = os.open(p, os.O_RDWR)
            except OSError:
                continue
            try:
                try:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:  # a live writer
                    k2, n2 = (int(x) for x in p.stem.removeprefix("shard-").split("-of-"))
                    if _overlap((k, n), (k2, n2), n_chunks):
                        h = _holder(p)
                        raise DatasetLockedError(
                            f"out: {root} is being written by another generate (pid {h.get('pid', '?')} on"
                            f" {h.get('host', '?')}, started {h.get('started', '?')}, shard {k2}/{n2});"
                            " wait for it to finish or stop it, then rerun with --resume"
                        ) from None
                else:  # its writer is gone
                    p.unlink()
            finally:
                os.close(fd)
        path = wdir / f"shard-{k}-of-{n}.lock"
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        except OSError as e:
            raise with_path(e, path) from None
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free: checked above under the start lock
        info = {
            "pid": os.getpid(), "host": socket.gethostname(),
            "started": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "shard": f"{k}/{n}", "command": sys.argv[:20],
        }
        try:
            os.ftruncate(fd, 0)
            write_all(fd, json.dumps(info).encode(), path)
        except OSError as e:
            os.close(fd)
            raise with_path(e, path) from None
        return WriterLock(root, fd, path)


# --------------------------------------------------------------------------------------- writing chunks


def _write_td(td: TensorDict, prefix: Path) -> None:
    """``td`` in tensordict's memmap layout under ``prefix``, its data written with ordinary writes.

    ``memmap_like`` lays out the folders, metadata and (sparse, empty) data files; the bytes then go in
    through ``os.write``, so a full disk raises ``ENOSPC`` here instead of ``SIGBUS`` later.
    """
    try:
        like = td.memmap_like(prefix=str(prefix))
    except RuntimeError as e:  # torch.from_file reserving a file: "unable to write to file <p>: why (errno)"
        raise _as_oserror(e) from None
    try:
        for key in td.keys(include_nested=True, leaves_only=True):
            src = td.get(key).detach().cpu().contiguous()
            if src.numel() == 0:
                continue
            fname = like.get(key).filename
            fd = os.open(fname, os.O_WRONLY)
            try:
                write_all(fd, src.numpy().reshape(-1).view("uint8"), fname)
            finally:
                os.close(fd)
    finally:
        del like


def _as_oserror(e: RuntimeError) -> BaseException:
    m = re.search(r"file <(.+?)>: (.+?) \((\d+)\)", str(e))
    return OSError(int(m.group(3)), m.group(2), m.group(1)) if m else e


def _seal_tree(folder: Path) -> dict[str, dict[str, Any]]:
    """Make everything below ``folder`` durable; returns ``{relative path: {bytes, sha256}}`` of its files."""
    files: dict[str, dict[str, Any]] = {}
    for dirpath, dirnames, filenames in os.walk(folder):
        dirnames.sort()
        for name in sorted(filenames):
            p = Path(dirpath) / name
            try:
                digest = file_sha256(p)
            except OSError as e:
                raise with_path(e, p) from None
            files[p.relative_to(folder).as_posix()] = {"bytes": p.stat().st_size, "sha256": digest}
    sync_tree(folder)
    return files


def write_chunk(root: Path, i: int, parts: dict[str, TensorDict], meta: dict[str, Any]) -> Path:
    """Write chunk ``i`` durably (module docstring) and return its folder; on failure nothing is left."""
    chunks = root / "chunks"
    tmp, final = tmp_chunk_dir(root, i), chunk_dir(root, i)
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir(parents=True)
        for name, td in parts.items():
            _write_td(td, tmp / name)
        meta = dict(meta, files=_seal_tree(tmp))
        write_json_atomic(tmp / MARKER, meta)  # the completion marker: last
        if final.exists():  # a damaged chunk being redone
            shutil.rmtree(final)
        os.rename(tmp, final)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise with_path(e, tmp) from None
        raise
    fsync_dir(chunks)
    return final


# ---------------------------------------------------------------------------------------- verification


def chunk_problem(folder: Path, version: int, deep: bool = False) -> str | None:
    """Why chunk ``folder`` is not complete and intact (``None`` if it is).

    Format 2: ``meta.json`` must parse and list every file with its size (and, with ``deep``, SHA-256);
    format 1 (older datasets): a ``meta.json`` is all there is to check.
    """
    marker = folder / MARKER
    try:
        meta = json.loads(marker.read_text())
    except FileNotFoundError:
        return "no meta.json (never completed)"
    except (OSError, ValueError) as e:
        return f"unreadable meta.json ({e.__class__.__name__})"
    if version < 2:
        return None
    files = meta.get("files") if isinstance(meta, dict) else None
    if not isinstance(files, dict) or not files:
        return "meta.json lists no files"
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            rel = (Path(dirpath) / name).relative_to(folder).as_posix()
            if rel != MARKER and rel not in files:
                return f"{rel} is not listed in meta.json"
    for rel, rec in files.items():
        p = folder / rel
        try:
            size = p.stat().st_size
        except OSError:
            return f"{rel} is missing"
        if size != rec.get("bytes"):
            return f"{rel} has {size} bytes, meta.json says {rec.get('bytes')}"
        if deep:
            if file_sha256(p) != rec.get("sha256"):
                return f"{rel} does not match its SHA-256 (corrupted)"
    return None


def read_td(prefix: Path) -> TensorDict:
    """The TensorDict stored in tensordict's memmap layout under ``prefix``, read into memory read-only.

    Unlike ``TensorDict.load_memmap`` (a shared memory map, which extends a short file with zeros), every file
    is opened ``O_RDONLY`` and must hold exactly ``numel * itemsize`` bytes, else ``ValueError`` naming it.
    """
    import torch

    meta_path = prefix / "meta.json"
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{meta_path}: unreadable tensordict metadata ({e.__class__.__name__})") from None
    if "TensorDict" not in str(meta.get("_type", "TensorDict")):
        raise ValueError(f"{meta_path}: unsupported tensordict type {meta.get('_type')!r}")
    shape = [int(x) for x in meta.get("shape", [])]
    out: dict[str, Any] = {}
    for key, rec in meta.items():
        if key in ("shape", "device", "_type") or not isinstance(rec, dict):
            continue
        if rec.get("type") == "TensorDict":
            out[key] = read_td(prefix / key)
            continue
        if "dtype" not in rec or rec.get("is_nested"):
            raise ValueError(f"{meta_path}: unsupported entry {key!r}")
        dtype = getattr(torch, str(rec["dtype"]).removeprefix("torch."), None)
        if not isinstance(dtype, torch.dtype):
            raise ValueError(f"{meta_path}: {key!r} has an unknown dtype {rec['dtype']!r}")
        tshape = [int(x) for x in rec["shape"]]
        numel = math.prod(tshape)
        want = numel * dtype.itemsize
        path = prefix / f"{key}.memmap"
        if numel == 0:
            out[key] = torch.empty(tshape, dtype=dtype)
            continue
        try:
            fd = os.open(path, os.O_RDONLY)
        except OSError as e:
            raise with_path(e, path) from None
        try:
            size = os.fstat(fd).st_size
            if size != want:
                raise ValueError(f"{path}: holds {size} bytes, its shape {tshape} and dtype need {want} (truncated or "
                                 "damaged); rerun generate with --resume to repair the chunk")
            buf = bytearray(want)
            view, got = memoryview(buf), 0
            while got < want:
                n = os.readv(fd, [view[got:]])
                if n == 0:
                    raise ValueError(f"{path}: shorter than {want} bytes while reading")
                got += n
        except OSError as e:
            raise with_path(e, path) from None
        finally:
            os.close(fd)
        out[key] = torch.frombuffer(buf, dtype=torch.uint8).view(dtype).reshape(tshape)
    return TensorDict(out, batch_size=shape)


def chunk_indices(root: Path) -> list[int]:
    """Indices of the chunk folders under ``root/chunks`` with their final names (complete or not)."""
    cdir = root / "chunks"
    if not cdir.is_dir():
        return []
    out = []
    for p in cdir.iterdir():
        tail = p.name[len(CHUNK_PREFIX):]
        if p.name.startswith(CHUNK_PREFIX) and tail.isdigit():
            out.append(int(tail))
    return sorted(out)
