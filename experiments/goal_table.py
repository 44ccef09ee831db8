"""The baselines' goal, one row per result: does it beat doing nothing on every crumpled tier at the last step?

Reads the packed rows of two banks (files of the same name in each folder are one row; a row may lack a bank)
and prints per row and bank: the states, NC at the last step over all tiers, the crumpled tiers (1 and up)
on which its mean NC beats doing nothing's (the initial NC) on the same states, the tiers where it does not,
and its NC minus the reference row's (`--base`, paired on the states both evaluated, ± standard error).

    python experiments/goal_table.py docs/baselines-results/eval docs/baselines-results/heldout \\
        --base docs/task-v3-results/{eval,heldout}/cpu-small.json.gz --extra docs/task-v3-results/{eval,heldout}/cpu-paper.json.gz
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from clothflat.eval.report import load_results, paired_differences, paired_episodes
from clothflat.table import print_table


def tiers_against_nothing(result: dict, step: int) -> tuple[list[int], list[int]]:
    """(crumpled tiers whose mean NC at `step` is above the same states' initial NC, those where it is not)."""
    above, not_above = [], []
    for tier in sorted({e["tier"] for e in result["episodes"] if e["tier"] > 0}):
        eps = [e for e in result["episodes"] if e["tier"] == tier]
        final = np.mean([e["nc"][min(step, len(e["nc"]) - 1)] for e in eps])
        (above if final > np.mean([e["nc"][0] for e in eps]) else not_above).append(tier)
    return above, not_above


def paired(result: dict, base: dict, step: int) -> str:
    """Mean NC difference from `base` at `step` on the states both evaluated, ± its standard error."""
    diff = paired_differences(paired_episodes(result, base), step)
    if len(diff) < 2:
        return "-"
    return f"{diff.mean():+.3f} ± {diff.std(ddof=1) / np.sqrt(len(diff)):.3f}"


def bank_cells(result: dict | None, base: dict, step: int) -> tuple[str, ...]:
    """The row's cells for one bank ('-' where the row lacks it)."""
    if result is None:
        return ("-",) * 4
    above, not_above = tiers_against_nothing(result, step)
    nc = np.mean([e["nc"][step] for e in result["episodes"]])
    verdict = f"{len(above)}/{len(above) + len(not_above)}" + (f" (not {', '.join(map(str, not_above))})"
                                                              if not_above else "")
    return f"{len(result['episodes'])}", f"{nc:.2f}", verdict, paired(result, base, step)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("eval_dir", type=Path)
    parser.add_argument("heldout_dir", type=Path)
    parser.add_argument("--base", nargs=2, required=True, metavar=("EVAL", "HELDOUT"),
                        help="the reference row on each bank (e.g. cpu-small)")
    parser.add_argument("--extra", nargs="*", default=[], help="more rows, as files EVAL HELDOUT in pairs")
    parser.add_argument("--step", type=int, default=20)
    args = parser.parse_args()
    if len(args.extra) % 2:
        parser.error(f"--extra takes files in pairs (eval, held-out): {len(args.extra)} given")
    bases = load_results(args.base)
    rows = {Path(args.base[0]).name: list(args.base)}
    for i in range(0, len(args.extra), 2):
        rows[Path(args.extra[i]).name] = args.extra[i:i + 2]
    names = sorted({p.name for d in (args.eval_dir, args.heldout_dir) for p in d.glob("*.json.gz")})
    for name in names:
        rows.setdefault(name, [d / name for d in (args.eval_dir, args.heldout_dir)])
    table = []
    for name, paths in rows.items():
        results = [load_results([p])[0] if Path(p).exists() else None for p in paths]
        label = next(r["label"] for r in results if r is not None)
        table.append((label, *bank_cells(results[0], bases[0], args.step), *bank_cells(results[1], bases[1], args.step)))
    step = f"@{args.step}"
    print_table(["row", "eval states", f"NC {step}", "crumpled tiers above nothing", f"minus {bases[0]['label']}",
                 "held-out states", f"NC {step}", "crumpled tiers above nothing", f"minus {bases[1]['label']}"], table)


if __name__ == "__main__":
    main()
