"""Durable, atomic file writes whose failures name the path (shared by checkpoints, datasets and runs).

- :func:`write_bytes_atomic` / :func:`write_text_atomic`: the bytes go to a temporary file in the target's
  folder with ordinary ``write`` calls (so a full disk raises ``ENOSPC`` as an ``OSError`` instead of
  killing the process with ``SIGBUS`` as a write through a memory map would), are ``fsync``'ed, renamed
  over the target (``os.replace``) and the folder is ``fsync``'ed: a reader sees the old file or the
  complete new one, also after ``kill -9`` or a power cut.
- Temporary files are named ``.<target>~<host>~<pid>~<random>.tmp``; :func:`remove_stale_tmp` deletes
  those whose writer process is gone, so a killed writer's leftovers disappear at the next write.
- Every ``OSError`` raised here carries the path it concerns in ``filename`` (the CLI prints
  ``<path>: <reason>``).
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import sys
import time
from pathlib import Path
from typing import Any

TMP_SUFFIX = ".tmp"
LEGACY_TMP_AGE_S = 3600.0
"""Temporary files without a writer id (older learngame versions) are removed once this old."""


def with_path(e: OSError, path: str | os.PathLike) -> OSError:
    """``e`` with ``filename`` set to ``path`` when the OS left it empty (e.g. ``write`` -> ENOSPC)."""
    if e.filename is not None:
        return e
    out = type(e)(e.errno, e.strerror or str(e), os.fspath(path))
    out.__cause__ = e
    return out


def fsync_dir(path: str | os.PathLike) -> None:
    """Make the entries of folder ``path`` (a rename, a new file) durable; a no-op where unsupported."""
    try:
        fd = os.open(os.fspath(path), os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _syncfs_fn():
    try:
        import ctypes

        fn = ctypes.CDLL(None, use_errno=True).syncfs
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int]
    return fn


_SYNCFS = _syncfs_fn() if sys.platform.startswith("linux") else None


def sync_tree(folder: str | os.PathLike) -> None:
    """Make every file and folder below ``folder`` durable.

    One ``syncfs(2)`` of the filesystem where Linux has it (one call instead of an ``fsync`` per file: 15x
    faster for a chunk of ~100 files), else an ``fsync`` of every file and folder. Errors name the path.
    """
    folder = os.fspath(folder)
    if _SYNCFS is not None:
        fd = os.open(folder, os.O_RDONLY)
        try:
            if _SYNCFS(fd) == 0:
                return
        finally:
            os.close(fd)
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            p = os.path.join(dirpath, name)
            try:
                fd = os.open(p, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError as e:
                raise with_path(e, p) from None
        fsync_dir(dirpath)


def write_all(fd: int, data: bytes | memoryview, path: str | os.PathLike) -> None:
    """``os.write`` until everything is written; errors name ``path``."""
    view = memoryview(data).cast("B")
    try:
        while view:
            n = os.write(fd, view[: 1 << 24])
            view = view[n:]
    except OSError as e:
        raise with_path(e, path) from None


def tmp_name(target: str) -> str:
    """A temporary file name for ``target`` that identifies this writer (host and pid)."""
    host = socket.gethostname().replace("~", "-")
    return f".{target}~{host}~{os.getpid()}~{secrets.token_hex(4)}{TMP_SUFFIX}"


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return True
    return True


def remove_stale_tmp(folder: str | os.PathLike, target: str | None = None) -> list[Path]:
    """Delete temporary files in ``folder`` left by writers that died (optionally only ``target``'s).

    A file written by a live process on this host, or by another host, is kept; one without a writer id
    (``.<name>.<random>.tmp`` from older versions) is removed once :data:`LEGACY_TMP_AGE_S` old.
    Returns the removed paths. Never raises: cleaning up is best effort.
    """
    folder = Path(folder)
    removed: list[Path] = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    host = socket.gethostname().replace("~", "-")
    for p in entries:
        name = p.name
        if not (name.startswith(".") and name.endswith(TMP_SUFFIX)) or not p.is_file():
            continue
        parts = name[1 : -len(TMP_SUFFIX)].split("~")
        if len(parts) >= 4:
            base, who, pid = "~".join(parts[:-3]), parts[-3], parts[-2]
            if target is not None and base != target:
                continue
            stale = who == host and pid.isdigit() and not _pid_alive(int(pid))
        else:
            if target is not None and not name.startswith(f".{target}."):
                continue
            try:
                stale = time.time() - p.stat().st_mtime > LEGACY_TMP_AGE_S
            except OSError:
                continue
        if stale:
            try:
                p.unlink()
                removed.append(p)
            except OSError:
                pass
    return removed


def write_bytes_atomic(path: str | os.PathLike, data: bytes | memoryview, mode: int | None = None) -> Path:
    """Write ``data`` to ``path`` atomically and durably (see the module docstring); returns ``path``.

    ``mode`` defaults to the usual ``0o666 & ~umask``. On any failure the temporary file is removed, the
    old ``path`` (if any) is untouched and the ``OSError`` names the path.
    """
    path = Path(path)
    folder = path.parent
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise with_path(e, folder) from None
    remove_stale_tmp(folder, path.name)
    tmp = folder / tmp_name(path.name)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666 if mode is None else mode)
    except OSError as e:
        raise with_path(e, tmp) from None
    try:
        try:
            write_all(fd, data, path)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException as e:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):
            raise with_path(e, path) from None
        raise
    fsync_dir(folder)
    return path


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """:func:`write_bytes_atomic` of UTF-8 ``text``."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: object, **dumps: Any) -> Path:
    """``obj`` as indented JSON (plus a newline) through :func:`write_text_atomic`: the one JSON writer of run
    directories, manifests and chunk markers. ``dumps``: extra ``json.dumps`` arguments (``default=str``)."""
    return write_text_atomic(path, json.dumps(obj, indent=2, **dumps) + "\n")


def torch_save_atomic(obj: object, path: str | os.PathLike) -> Path:
    """``torch.save(obj)`` to ``path`` atomically; a failed write is an ``OSError`` naming the path.

    The archive is built in memory first: ``torch.save`` to a file turns a failed write (a full disk) into
    an opaque ``RuntimeError`` ("unexpected pos ...") that names no file.
    """
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    return write_bytes_atomic(path, buf.getbuffer())


def is_torch_write_failure(e: BaseException) -> bool:
    """Whether ``e`` is torch's ``RuntimeError`` for a file write that failed (typically a full disk)."""
    text = str(e)
    return isinstance(e, RuntimeError) and ("PytorchStreamWriter" in text or "inline_container" in text
                                            or "unexpected pos" in text)


def save_figure(fig, path: str | os.PathLike, **savefig_kw) -> Path:
    """``fig.savefig`` rendered in memory, then written atomically: a full disk is an ``OSError`` naming
    ``path`` and never leaves a truncated image behind (the format follows the suffix)."""
    import io

    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", **savefig_kw)
    return write_bytes_atomic(path, buf.getbuffer())
