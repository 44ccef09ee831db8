"""One compact row per evaluation result: NC at step 10 / step 20 per tier and over all tiers, NC at step 5
over all tiers, the mis-pick, stop and setback rates (setback: an episode with an action that lost more
than 0.2 NC) and seconds per action, then the do-nothing row (the initial NC). `--first N`
summarises only each result's first N episodes (the first N states of the bank, spread over the tiers),
so that results of different sizes compare on the same states.

    python experiments/tier_table.py outputs/levers/results/eval/*/result.json [--first 50]
"""

from __future__ import annotations

import argparse

from clothflat.eval.report import load_results, summarise
from clothflat.table import print_table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+")
    parser.add_argument("--first", type=int, help="only the first N episodes of each result")
    args = parser.parse_args()
    if args.first is not None and args.first < 1:
        parser.error(f"--first {args.first}: at least 1")
    results = load_results(args.results)
    short = [r["label"] for r in results if len(r["episodes"][0]["nc"]) <= 20]
    if short:
        parser.error(f"{', '.join(short)}: the table reads NC at steps 10 and 20, these ran fewer steps")
    # summarised again from the episodes, so that results written before a column existed have it too
    results = [{**r, "summary": summarise(r["episodes"][: args.first])} for r in results]
    groups = [g for g in results[0]["summary"] if g != "all"] + ["all"]
    rows = []
    for r in results:
        s = r["summary"]
        rows.append((r["label"], *(f"{s[g]['nc@10'][0]:.2f} / {s[g]['nc@20'][0]:.2f}" for g in groups),
                     f"{s['all']['nc@5'][0]:.2f}", f"{s['all']['mispick_rate']:.2f}",
                     f"{s['all']['stop_rate']:.2f}", f"{s['all']['setback_rate']:.2f}",
                     f"{s['all']['s_per_action_mean']:.2f}"))
    start = results[0]["summary"]
    rows.append(("do nothing (initial NC)", *(f"{start[g]['initial_nc']:.2f}" for g in groups),
                 f"{start['all']['initial_nc']:.2f}", "-", "-", "0.00", "-"))
    print_table(["policy", *groups, "all @5", "mis-pick", "stopped", "setback", "s/action"], rows)


if __name__ == "__main__":
    main()
