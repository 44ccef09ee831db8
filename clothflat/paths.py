"""Output paths, checked before any work so that a run does not fail after it has spent its time."""

from __future__ import annotations

from pathlib import Path


def out_folder(path: str | Path, flag: str) -> None:
    """Refuse, before any work, an output folder that is an existing file."""
    if Path(path).exists() and not Path(path).is_dir():
        raise ValueError(f"{flag} {path}: a file is there; give a folder")


def out_file(path: str | Path, flag: str) -> None:
    """Refuse, before any work, an output file that is an existing folder."""
    if Path(path).is_dir():
        raise ValueError(f"{flag} {path}: a folder is there; give a file")
