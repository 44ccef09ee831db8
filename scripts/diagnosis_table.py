"""A Markdown table of `clothflat diagnose --out` files, one row per checkpoint (a learning curve).

    python scripts/diagnosis_table.py outputs/cpu-small-*/checkpoints/[0-9]*/diagnosis.json
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from table import print_table  # scripts/table.py

COLUMNS = ("rgb_prior_mse", "mask_prior_mse", "change_mse", "change_mse_no_change", "sign_accuracy", "correlation")


def row(path: Path) -> tuple:
    """run, updates and the diagnostic figures of one checkpoint's diagnosis.json."""
    d = json.loads(path.read_text())
    run, updates = path.parents[2].name, int(path.parent.name)
    return (run, updates, *(f"{d[c]:.4f}" if c in d else "-" for c in COLUMNS), d["beats_no_change"])


def main(paths: list[str]) -> None:
    if not paths:
        sys.exit("usage: diagnosis_table.py DIAGNOSIS.json [...]")
    rows = sorted(row(Path(p)) for p in paths)
    print_table(["run", "updates", *COLUMNS, "beats no-change"], rows)


if __name__ == "__main__":
    main(sys.argv[1:])
