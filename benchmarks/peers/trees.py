"""Source trees measured side by side: the current checkout and ``--against`` (a commit, or a checkout's folder).

A benchmark that compares two versions of this project in one run (same machine, same load) runs each tree's
code in its own worker process; :func:`comparison_trees` yields ``{label: root}``, checking a commit out with
``git worktree add`` into a temporary folder for the duration (an existing checkout is used as it is, so its
numba cache is kept).
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path


def git_head(root: Path, short: int | None = None) -> str:
    """The commit checked out at ``root`` (``short`` hex digits, or the full hash)."""
    cmd = ["git", "-C", str(root), "rev-parse"] + ([f"--short={short}"] if short else []) + ["HEAD"]
    return subprocess.run(cmd, capture_output=True, text=True).stdout.strip()


@contextlib.contextmanager
def comparison_trees(repo: Path, against: str | None, prefix: str) -> Iterator[dict[str, Path]]:
    """``{"current": repo}`` plus the ``against`` tree labelled ``name@sha``; a temporary worktree is removed after."""
    trees = {"current": repo}
    wt = None
    if against and Path(against).is_dir():
        trees[f"{Path(against).name}@{git_head(Path(against), 10)}"] = Path(against).resolve()
    elif against:
        wt = Path(tempfile.mkdtemp(prefix=prefix)) / "tree"
        subprocess.run(["git", "-C", str(repo), "worktree", "add", "--detach", str(wt), against], check=True,
                       capture_output=True)
        trees[f"{against}@{git_head(wt, 10)}"] = wt
    try:
        yield trees
    finally:
        if wt is not None:
            subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(wt)], capture_output=True)
            shutil.rmtree(wt.parent, ignore_errors=True)
