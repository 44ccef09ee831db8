"""A checkout of another git revision for the benchmarks' before/after runs."""

from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path


def worktree(revision: str) -> Path:
    """A checkout of `revision` under /tmp (made once, kept for later runs)."""
    root = Path(__file__).resolve().parents[1]
    sha = subprocess.run(["git", "rev-parse", revision], cwd=root, check=True, capture_output=True,
                         text=True).stdout.strip()
    path = Path(tempfile.gettempdir()) / f"clothflat-{sha[:12]}"
    if not path.exists():
        subprocess.run(["git", "worktree", "add", "--detach", str(path), sha], cwd=root, check=True,
                       capture_output=True)
    return path
