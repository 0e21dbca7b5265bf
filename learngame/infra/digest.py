"""SHA-256 digests of files and of source trees: the one hash of provenance and integrity checks.

Used for a checkpoint's start provenance and an exported program's metadata (:func:`file_sha256`), a
dataset chunk's sealed files, the expert sources that labelled a dataset and the sources of a paper
reproduction (:func:`sources_sha256`, :func:`source_hashes`). Stdlib only.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

BLOCK = 1 << 22
"""Bytes read at a time (4 MiB): files are hashed as a stream, never read whole."""
PACKAGE = Path(__file__).resolve().parents[1]
"""The ``learngame`` package folder (source trees are named relative to it)."""


def file_sha256(path: str | os.PathLike) -> str:
    """Hex SHA-256 of the file at ``path`` (an ``OSError`` names it)."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        while block := f.read(BLOCK):
            h.update(block)
    return h.hexdigest()


def package_sources(*patterns: str) -> list[Path]:
    """The package's files matching ``patterns`` (globs relative to the package folder, ``**`` allowed), sorted
    by their path relative to the package."""
    found = {p for pat in patterns for p in PACKAGE.glob(pat) if p.is_file() and "__pycache__" not in p.parts}
    return sorted(found, key=lambda p: p.relative_to(PACKAGE).as_posix())


def source_hashes(files: Iterable[Path]) -> dict[str, str]:
    """``{path relative to the package: SHA-256}`` of package source files (a run's ``meta.json``)."""
    return {p.relative_to(PACKAGE).as_posix(): file_sha256(p) for p in files}


def sources_sha256(folder: str) -> str:
    """One SHA-256 over the ``*.py`` files below the package's ``folder`` (e.g. ``experts``): each file's path
    relative to ``folder`` and then its bytes, in path order. Which version of that code produced a result."""
    root = PACKAGE / folder
    h = hashlib.sha256()
    for f in package_sources(f"{folder}/**/*.py"):
        h.update(f.relative_to(root).as_posix().encode())
        h.update(f.read_bytes())
    return h.hexdigest()
