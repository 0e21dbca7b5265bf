"""The shipped configs and checkpoints, addressable by name as well as by path, in a checkout and in a wheel.

Researchers edit the repository's top-level ``configs/`` and ``checkpoints/``. A wheel carries the same files
as package data, ``learngame/_data/configs`` and ``learngame/_data/checkpoints`` (``pyproject.toml`` maps
those two data packages onto the top-level folders with ``package-dir``, so nothing is copied by hand and
``pip install -e`` keeps reading the folders themselves). :func:`data_dir` finds them through
:mod:`importlib.resources` in an installed package and falls back to the checkout's folders.

Names: a config is named by its path under ``configs/`` without ``.yaml`` (``paper/DOC_colli``,
``eval/quick``, ``default``), a checkpoint by its file stem (``pursuer_risk_finetuned``). A path that exists
always wins; ``configs/...`` and ``checkpoints/...`` paths (the README's spelling) that do not exist from
the current folder are looked up in the shipped data too, so the README's commands work from anywhere.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

KINDS = ("configs", "checkpoints")
SUFFIX = {"configs": ".yaml", "checkpoints": ".pt"}


def data_dir(kind: str) -> Path:
    """The folder holding the shipped ``kind`` (``"configs"`` or ``"checkpoints"``)."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    packaged = resources.files("learngame").joinpath("_data", kind)
    if packaged.is_dir():  # an installed wheel
        return Path(str(packaged))
    return Path(str(resources.files("learngame"))).parent / kind  # a checkout (plain or pip install -e)


def names(kind: str) -> list[str]:
    """Every shipped ``kind`` by name, sorted (configs: ``sub/folder/name``; checkpoints: file stem)."""
    root = data_dir(kind)
    if not root.is_dir():
        return []
    files = root.rglob(f"*{SUFFIX[kind]}") if kind == "configs" else root.glob(f"*{SUFFIX[kind]}")
    return sorted(p.relative_to(root).with_suffix("").as_posix() for p in files if p.is_file())


def find(kind: str, name: str | Path) -> Path | None:
    """The shipped file for ``name`` (a name, with or without suffix, or a ``configs/...`` /
    ``checkpoints/...`` relative path), or ``None``."""
    raw = Path(name)
    if raw.is_absolute():
        return None
    parts = raw.parts
    if parts and parts[0] == kind:
        parts = parts[1:]
    if not parts:
        return None
    rel = Path(*parts)
    root = data_dir(kind)
    for cand in (root / rel, root / rel.with_name(rel.name + SUFFIX[kind])):
        if cand.is_file():
            return cand
    return None


def resolve(kind: str, name_or_path: str | Path) -> Path:
    """An existing path as given, else the shipped file of that name, else the path unchanged (so the
    caller's own 'not found' error names what the user typed)."""
    p = Path(name_or_path)
    if p.exists():
        return p
    return find(kind, p) or p


def resolve_config(name_or_path: str | Path) -> Path:
    """``--config`` value -> file: a path, or a shipped config's name (``paper/DOC_colli``)."""
    return resolve("configs", name_or_path)
