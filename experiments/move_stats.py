"""What a row's moves do: one line per result file, from its per-state actions and NC per step.

Columns: the states, the moves made (actions the environment executed), the share of episodes that stopped,
the share of moves that missed the cloth, the pick's spread (the standard deviation per axis, averaged over
x and y, in action units: the view spans [-1, 1]), the drag (the distance from pick to place, the same unit), the
mean NC change per move, and the shares of moves that raise NC by 0.005 or more, lower it by as much, or
change it by less. A row that barely moves the cloth or always picks at one place shows here.

    python experiments/move_stats.py docs/baselines-results/eval/*.json.gz
"""

from __future__ import annotations

import sys

import numpy as np

from clothflat.eval.report import load_results
from clothflat.table import print_table

STILL = 0.005  # an NC change below this is "no change"


def move_stats(result: dict) -> tuple:
    """The label and the figures of one evaluation result (see the module docstring)."""
    episodes = result["episodes"]
    actions = np.array([a for e in episodes for a in e.get("actions", [])], dtype=float).reshape(-1, 4)
    changes = np.array([b - a for e in episodes for a, b in zip(e["nc"], e["nc"][1:len(e.get("actions", [])) + 1])])
    mispicks = [m for e in episodes for m in e.get("mispick", [])]
    stopped = np.mean([e.get("stop") is not None for e in episodes])
    if not len(actions):
        return (result.get("label", "?"), len(episodes), 0, f"{stopped:.2f}", *["-"] * 7)
    spread = actions[:, :2].std(axis=0).mean()
    drag = np.linalg.norm(actions[:, 2:] - actions[:, :2], axis=1).mean()
    return (result.get("label", "?"), len(episodes), len(actions), f"{stopped:.2f}", f"{np.mean(mispicks):.2f}",
            f"{spread:.3f}", f"{drag:.3f}", f"{changes.mean():+.4f}", f"{np.mean(changes >= STILL):.2f}",
            f"{np.mean(changes <= -STILL):.2f}", f"{np.mean(np.abs(changes) < STILL):.2f}")


def main(paths: list[str]) -> None:
    if not paths:
        sys.exit("usage: move_stats.py RESULT.json[.gz] [...]")
    rows = [move_stats(r) for r in load_results(paths)]
    print_table(("row", "states", "moves", "stopped", "mis-picks", "pick spread", "drag", "NC change / move",
                 "raise", "lower", "still"), rows)


if __name__ == "__main__":
    main(sys.argv[1:])
