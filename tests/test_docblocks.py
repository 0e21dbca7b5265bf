"""learngame.infra.docblocks: a generated block replaces only the text between its markers, never a page's own."""

from __future__ import annotations

import pytest

from learngame.infra.docblocks import (
    doc_markers,
    marked_blocks_problem,
    write_marked_block,
    write_marked_blocks,
)


def test_a_block_replaces_only_its_marked_text(tmp_path):
    doc = tmp_path / "d.md"
    b1, e1 = doc_markers("tool", "main")
    b2, e2 = doc_markers("tool", "continuous")
    assert (b1, e1) == ("<!-- BEGIN tool: main -->", "<!-- END tool: main -->")
    doc.write_text(f"# Title\n\nintro\n\n{b1}\nold\n{e1}\n\nmiddle\n\n{b2}\nkeep\n{e2}\n\nanalysis\n")
    write_marked_block(doc, b1, e1, "| new |")
    text = doc.read_text()
    assert "old" not in text and "| new |" in text and "keep" in text
    assert text.startswith("# Title\n\nintro\n\n") and text.endswith(f"{e2}\n\nanalysis\n")
    write_marked_blocks(doc, "tool", {"continuous": "cont"})
    assert "keep" not in doc.read_text() and f"{b2}\ncont\n{e2}" in doc.read_text()
    fresh = tmp_path / "e.md"
    write_marked_block(fresh, b1, e1, "x")
    assert fresh.read_text() == f"{b1}\nx\n{e1}\n"


def test_several_blocks_are_checked_before_any_is_written(tmp_path):
    doc = tmp_path / "d.md"
    b1, e1 = doc_markers("tool", "a")
    doc.write_text(f"{b1}\nold\n{e1}\n")  # block b has no markers: nothing may change
    assert "no generated block" in marked_blocks_problem(doc, "tool", ["a", "b"])
    with pytest.raises(ValueError, match="--doc: .*<!-- BEGIN tool: b -->"):
        write_marked_blocks(doc, "tool", {"a": "new", "b": "x"})
    assert doc.read_text() == f"{b1}\nold\n{e1}\n"
    new = tmp_path / "new.md"
    write_marked_blocks(new, "tool", {"a": "one\n", "b": "two"})
    b2, e2 = doc_markers("tool", "b")
    assert new.read_text() == f"{b1}\none\n{e1}\n\n{b2}\ntwo\n{e2}\n"
    assert marked_blocks_problem(new, "tool", ["a", "b"]) is None
