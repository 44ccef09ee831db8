"""The data-size learning curve: NC at steps 10 and 20 (all tiers, mean and standard error) against the
number of training episodes, from one evaluation result per size; writes OUT.md (a table) and OUT.png.

    python experiments/plot_learning_curve.py r500/result.json r1000/result.json --episodes 500 1000 --out curve
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from clothflat.eval.report import load_results
from clothflat.table import markdown_table


def curve_rows(results: list[dict], episodes: list[int]) -> list[dict]:
    """Per size: the episode count, NC at steps 0 / 10 / 20 over all tiers (mean, standard error), stop rate."""
    rows = []
    for n, result in sorted(zip(episodes, results), key=lambda pair: pair[0]):
        nc = np.array([e["nc"] for e in result["episodes"]])  # (episodes, steps + 1)
        sem = nc.std(0) / np.sqrt(len(nc))
        rows.append({"episodes": n, "states": len(nc), "nc0": nc[:, 0].mean(), "nc10": nc[:, 10].mean(),
                     "sem10": sem[10], "nc20": nc[:, 20].mean(), "sem20": sem[20],
                     "stop": result["summary"]["all"].get("stop_rate", 0.0)})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", nargs="+")
    parser.add_argument("--episodes", type=int, nargs="+", required=True, help="training episodes of each result")
    parser.add_argument("--out", required=True, help="path without suffix for the .md table and the .png plot")
    args = parser.parse_args()
    if len(args.episodes) != len(args.results):
        parser.error(f"{len(args.results)} results but {len(args.episodes)} --episodes values")
    rows = curve_rows(load_results(args.results), args.episodes)
    table = markdown_table(["training episodes", "states", "NC0", "NC @10 (± s.e.)", "NC @20 (± s.e.)", "stopped"],
                           [(r["episodes"], r["states"], f"{r['nc0']:.3f}", f"{r['nc10']:.3f} ± {r['sem10']:.3f}",
                             f"{r['nc20']:.3f} ± {r['sem20']:.3f}", f"{r['stop']:.2f}") for r in rows])
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out + ".md", "w") as f:
        f.write(table + "\n")
    print(table)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.5), dpi=120)
    x = [r["episodes"] for r in rows]
    for step, colour in ((10, "tab:blue"), (20, "tab:green")):
        ax.errorbar(x, [r[f"nc{step}"] for r in rows], yerr=[r[f"sem{step}"] for r in rows], marker="o",
                    capsize=3, color=colour, label=f"NC at step {step}")
    ax.axhline(rows[0]["nc0"], color="grey", linestyle=":", label="doing nothing (NC0)")
    ax.set(xscale="log", xlabel="training episodes (log scale)", ylabel="normalised coverage, all tiers",
           title=f"ClothMaskPick-MPC, fixed updates, {rows[0]['states']} eval states", ylim=(0, 1.05))
    ax.minorticks_off()
    ax.set_xticks(x, [str(v) for v in x])
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out + ".png")
    print(f"wrote {args.out}.md and {args.out}.png")


if __name__ == "__main__":
    main()
