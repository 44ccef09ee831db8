"""A Markdown table of `clothflat diagnose --out` files, one row per checkpoint (a learning curve).

    python experiments/diagnosis_table.py outputs/cpu-small-*/checkpoints/[0-9]*/diagnosis.json
"""

from __future__ import annotations

import sys
from pathlib import Path

from clothflat.jsonfiles import read_json
from clothflat.table import print_table

COLUMNS = ("rgb_prior_mse", "mask_prior_mse", "change_mse", "change_mse_no_change", "sign_accuracy", "correlation")


def row(path: Path) -> tuple:
    """run, updates and the diagnostic figures of one diagnosis.json: a file at RUN/checkpoints/STEP/ names
    its run and updates, any other its own path (updates "-")."""
    d = read_json(path)
    at_checkpoint = path.parent.name.isdigit() and len(path.parents) > 2 and path.parents[1].name == "checkpoints"
    run, updates = (path.parents[2].name, int(path.parent.name)) if at_checkpoint else (str(path), "-")
    return (run, updates, *(f"{d[c]:.4f}" if c in d else "-" for c in COLUMNS), d.get("beats_no_change", "-"))


def main(paths: list[str]) -> None:
    if not paths:
        sys.exit("usage: diagnosis_table.py DIAGNOSIS.json [...]")
    try:
        rows = sorted((row(Path(p)) for p in paths), key=lambda r: (r[0], r[1] if isinstance(r[1], int) else -1))
    except (OSError, ValueError) as err:
        sys.exit(f"diagnosis_table.py: error: {err}")
    print_table(["run", "updates", *COLUMNS, "beats no-change"], rows)


if __name__ == "__main__":
    main(sys.argv[1:])
