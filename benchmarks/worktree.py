"""Another commit's tree beside this one, for benchmarks that measure before and after in one command
(``bench_sim.py --compare``, ``bench_accuracy.py --compare``): a temporary detached ``git worktree``,
removed again at the end; the working tree and the index are not touched."""

from __future__ import annotations

import subprocess
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

CURRENT = Path(__file__).resolve().parents[1]
"""The tree these benchmarks belong to (the working tree, with whatever changes are in it)."""


@contextmanager
def checkout(rev: str) -> Iterator[Path]:
    """``rev`` checked out into a temporary directory, for as long as the ``with`` block runs."""
    with tempfile.TemporaryDirectory(prefix="bench_rev_") as scratch:
        tree = Path(scratch) / "baseline"
        subprocess.run(["git", "-C", str(CURRENT), "worktree", "add", "--detach", "--quiet", str(tree), rev], check=True)
        try:
            yield tree
        finally:
            subprocess.run(["git", "-C", str(CURRENT), "worktree", "remove", "--force", str(tree)], check=False)


def round_order(r: int) -> tuple[str, str]:
    """The two trees of a compare mode in the order round ``r`` runs them: the baseline first in even
    rounds, the current tree first in odd ones, so that the machine's load hits both alike."""
    return ("baseline", "current") if r % 2 == 0 else ("current", "baseline")


def require_imported_from(tree: Path, module_file: str) -> None:
    """Stop the benchmark unless a child's ``module_file`` lies in ``tree``: a child that imported the other
    tree (an editable install, its working directory) would measure the wrong code."""
    if not Path(module_file).resolve().is_relative_to(tree.resolve()):
        raise SystemExit(f"the child imported {module_file}, not the tree {tree}")
