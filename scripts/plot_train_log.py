"""Training curves from `clothflat train` runs: the chosen `train_log.jsonl` keys against the update, one panel
per key, one line per run; writes OUT(.png) and prints, per run and key, the first, last, lowest and highest value.

    python scripts/plot_train_log.py outputs/baselines/drq-sac outputs/baselines/curl-sac --keys q critic --out q
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

from clothflat.table import print_table


def read_log(run: str) -> list[dict]:
    """The logged rows (those with a `step`) of RUN/train_log.jsonl, or of RUN itself when it is the file."""
    path = Path(run)
    if path.is_dir():
        path = path / "train_log.jsonl"
    if not path.is_file():
        raise SystemExit(f"no training log at {path}")
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as error:
            raise SystemExit(f"{path} line {number} is not JSON ({error.msg}): {line[:80]!r}") from None
        if isinstance(row, dict) and "step" in row:
            rows.append(row)
    return rows


def curves(logs: dict[str, list[dict]], keys: list[str]) -> dict[str, dict[str, tuple[list, list]]]:
    """Per key, per run: the steps and the finite numeric values logged for it. A key no run logs is an error."""
    out = {}
    for key in keys:
        out[key] = {}
        for name, rows in logs.items():
            points = [(r["step"], r[key]) for r in rows
                      if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
            if points:
                out[key][name] = ([s for s, _ in points], [v for _, v in points])
        if not out[key]:
            logged = sorted({k for rows in logs.values() for r in rows for k in r if k != "step"})
            raise SystemExit(f"no run logs the key '{key}' (logged: {', '.join(logged)})")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", help="training output folders (or train_log.jsonl files)")
    parser.add_argument("--keys", nargs="+", default=["loss"], help="logged values to plot (default: loss)")
    parser.add_argument("--out", required=True,
                        help="the .png plot's path (.png is added when missing; missing folders are made; an "
                             "existing folder gets train_log.png)")
    parser.add_argument("--symlog", action="store_true", help="symmetric log y axes, for values that diverge")
    args = parser.parse_args()
    names = [Path(run).name if Path(run).is_dir() else Path(run).parent.name for run in args.runs]
    if len(set(names)) != len(names):
        names = list(args.runs)
    data = curves({name: read_log(run) for name, run in zip(names, args.runs)}, args.keys)
    print_table(["run", "key", "points", "first", "last", "min", "max"],
                [(name, key, len(values), f"{values[0]:.4g}", f"{values[-1]:.4g}", f"{min(values):.4g}",
                  f"{max(values):.4g}") for key, runs in data.items() for name, (_, values) in runs.items()])

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    fig, axes = plt.subplots(1, len(args.keys), figsize=(4.5 * len(args.keys), 3.4), squeeze=False)
    for ax, (key, runs) in zip(axes[0], data.items()):
        for name, (steps, values) in runs.items():
            ax.plot(steps, values, label=name, linewidth=1.2)
        if args.symlog:
            ax.set_yscale("symlog", linthresh=1.0)
        ax.set_title(key)
        ax.set_xlabel("update")
        ax.xaxis.set_major_locator(MaxNLocator(5, integer=True))
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    png = Path(args.out) / "train_log.png" if Path(args.out).is_dir() else \
        Path(args.out if args.out.endswith(".png") else f"{args.out}.png")  # a folder gets train_log.png in it
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=120)
    print(f"wrote {png}")


if __name__ == "__main__":
    main()
