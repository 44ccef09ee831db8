"""JSON and JSON-lines files: atomic writes, and reads whose errors name the file."""

from __future__ import annotations

import contextlib
import gzip
import json
import os
import zlib
from pathlib import Path


@contextlib.contextmanager
def replacing(path: str | Path):
    """A temporary path beside `path` (hidden, same suffix) to write the new file into; it replaces `path`
    when the block ends without an error and is removed otherwise, so that a reader (or a process killed at
    any moment) finds the old file or the new one, never a half-written one. Its name is fixed, so that the
    next write replaces what a killed one left."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    tmp.unlink(missing_ok=True)  # what a killed write left (a file, or a link)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text(path: str | Path, text: str) -> None:
    """Write a text file atomically (`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def write_json(path: Path, data) -> None:
    """Write JSON atomically (`replacing`)."""
    write_text(path, json.dumps(data, indent=2, sort_keys=True) + "\n")


def _not_a_file(path: Path) -> OSError:
    """The error for a path that is no file: a folder, or nothing."""
    return IsADirectoryError(f"{path} is a folder, not a file") if path.is_dir() else FileNotFoundError(f"{path} is missing")


def _unique_keys(pairs: list) -> dict:
    """A JSON object's pairs as a dict, refusing a key given twice (json would keep the last silently)."""
    mapping = {}
    for key, value in pairs:
        if key in mapping:
            raise ValueError(f"key {key!r} given twice in one object")
        mapping[key] = value
    return mapping


def read_json(path: str | Path):
    """The JSON value in `path`, gzip-compressed where its name ends in .gz; a missing, unreadable or
    malformed file (a key given twice included) raises an error naming it."""
    path = Path(path)
    if not path.is_file():
        raise _not_a_file(path)
    try:
        text = gzip.decompress(path.read_bytes()).decode() if path.suffix == ".gz" else path.read_text()
        return json.loads(text, object_pairs_hook=_unique_keys)
    except (UnicodeDecodeError, ValueError, gzip.BadGzipFile, EOFError, zlib.error) as err:  # JSONDecodeError too
        raise ValueError(f"{path} is not valid JSON: {err}") from None


def read_jsonl(path: str | Path) -> list:
    """The JSON values of a JSON-lines file, one a non-empty line; a bad line is named by number."""
    path = Path(path)
    if not path.is_file():
        raise _not_a_file(path)
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as err:
        raise ValueError(f"{path} is not text: {err}") from None
    records = []
    for number, line in enumerate(lines, 1):
        if line.strip():
            try:
                records.append(json.loads(line))
            except json.JSONDecodeError as err:
                raise ValueError(f"{path}, line {number}, is not valid JSON: {err}") from None
    return records
