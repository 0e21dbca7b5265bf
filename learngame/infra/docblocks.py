"""Generated blocks in hand-written markdown: a command rewrites only the text between its marker lines.

``reproduce-paper``, ``evaluate`` and ``exploit`` keep their tables in pages people also write by hand
(``docs/*.md``, the README). Each block sits between two HTML comment lines, :func:`doc_markers`
``(tool, tag)``; :func:`marked_block_problem` says why a page cannot take a block (checked before any work
starts) and :func:`write_marked_block` replaces the block atomically (:func:`learngame.infra.fsutil.write_text_atomic`).
A page without its markers is refused, never appended to or rewritten; a new file gets just the marked
block(s). Knows nothing of the tables themselves.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

from learngame.infra.fsutil import write_text_atomic


def doc_markers(tool: str, tag: str) -> tuple[str, str]:
    """The HTML comment lines delimiting ``tool``'s generated block ``tag`` in a markdown file."""
    return f"<!-- BEGIN {tool}: {tag} -->", f"<!-- END {tool}: {tag} -->"


def marked_block_problem(path: str | os.PathLike, begin: str, end: str) -> str | None:
    """Why the generated block between ``begin`` / ``end`` cannot be written into ``path`` (``None``: it can).

    A missing file is fine (it is created with the markers). An existing file must hold the two marker lines
    once each, ``begin`` first: generated text never replaces anything a person wrote.
    """
    path = Path(path)
    if not path.exists():
        return None
    if not path.is_file():
        return f"{path} is not a file"
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        return f"{path} cannot be read ({e.__class__.__name__})"
    nb, ne = text.count(begin), text.count(end)
    if nb == 0 and ne == 0:
        return (f"{path} exists but has no generated block; learngame writes only between its markers: add the lines "
                f"'{begin}' and '{end}' where the block should go (or give a new file)")
    if nb != 1 or ne != 1 or text.index(begin) > text.index(end):
        return f"{path}: the markers '{begin}' / '{end}' must appear once each, in this order"
    return None


def write_marked_block(path: str | os.PathLike, begin: str, end: str, block: str) -> Path:
    """Replace the text between the ``begin`` / ``end`` marker lines of ``path`` by ``block`` (atomically), or
    create ``path`` holding only the marked block; refuses (``ValueError``) a file without its markers."""
    path = Path(path)
    why = marked_block_problem(path, begin, end)
    if why is not None:
        raise ValueError(f"--doc: {why}")
    new = f"{begin}\n{block.rstrip()}\n{end}"
    if path.exists():
        text = path.read_text(encoding="utf-8")
        pre, rest = text.split(begin, 1)
        _, post = rest.split(end, 1)
        text = pre + new + post
    else:
        text = new + "\n"
    return write_text_atomic(path, text)


def marked_blocks_problem(path: str | os.PathLike, tool: str, tags: Sequence[str]) -> str | None:
    """:func:`marked_block_problem` for ``tool``'s blocks ``tags`` (the first problem found)."""
    for tag in tags:
        why = marked_block_problem(path, *doc_markers(tool, tag))
        if why is not None:
            return why
    return None


def write_marked_blocks(path: str | os.PathLike, tool: str, blocks: Mapping[str, str]) -> Path:
    """Write ``tool``'s blocks ``{tag: text}`` into ``path``; every marker pair is checked before anything is
    written, and a new file gets every block, in this order, separated by a blank line."""
    path = Path(path)
    why = marked_blocks_problem(path, tool, list(blocks))
    if why is not None:
        raise ValueError(f"--doc: {why}")
    if not path.exists():
        text = "\n\n".join(f"{b}\n{block.rstrip()}\n{e}" for b, e, block in
                           ((*doc_markers(tool, t), blk) for t, blk in blocks.items()))
        return write_text_atomic(path, text + "\n")
    for tag, block in blocks.items():
        write_marked_block(path, *doc_markers(tool, tag), block)
    return path
