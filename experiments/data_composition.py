"""What the learners' data holds, per scripted policy: the share of transitions, of stops, of the moves (the
transitions that are not stops) with a coordinate past 0.7 (the paper's -0.5 rule), of mis-picks, of +0.5 and
-0.5 rewards and the share of the +0.5 that are stops (a no-op on flat cloth), the mean stored reward and
the mean NC change; the last row is the whole dataset. (docs/baselines.md, "The data, per policy")

    python experiments/data_composition.py datasets/generated/screen-v3 [--json OUT.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from clothflat.data.cache import build_cache
from clothflat.data.lerobot_io import CLOTHFLAT_META
from clothflat.env.rewards import BONUS, LARGE_ACTION, PENALTY
from clothflat.jsonfiles import read_json
from clothflat.table import print_table


def family(name: str) -> str:
    """A policy's row: the fold experts (and their noisy twins) share one."""
    for prefix in ("noisy-fold-", "fold-"):
        if name.startswith(prefix):
            return prefix + "*"
    return name


def composition(root: Path) -> list[dict]:
    """One record per policy family, then one for all: the transitions (frames with a next frame) only."""
    cache = build_cache(root, progress=False)
    names = read_json(root / CLOTHFLAT_META)["policies"]
    a = cache.arrays
    moves = ~np.asarray(a["is_terminal"]).astype(bool)
    nxt = np.minimum(np.arange(len(cache)) + 1, len(cache) - 1)
    delta = np.asarray(a["nc"])[nxt] - np.asarray(a["nc"])
    reward, action = np.asarray(a["reward"]), np.asarray(a["action"])
    past = np.abs(action).max(axis=1) > LARGE_ACTION
    stop, mispick = np.asarray(a["stop"]).astype(bool), np.asarray(a["mispick"]).astype(bool)
    fam = np.array([family(names[i]) for i in np.asarray(a["policy_index"])])
    rows = []
    for name in [*sorted(set(fam[moves])), "all"]:
        sel = moves & (fam == name) if name != "all" else moves
        n = int(sel.sum())
        bonus = sel & (reward == BONUS)
        rows.append({"policy": name, "transitions": n, "share": n / int(moves.sum()), "stop": float(stop[sel].mean()),
                     "moves_past_0.7": float(past[sel & ~stop].mean()) if (sel & ~stop).any() else 0.0,
                     "mispick": float(mispick[sel].mean()), "reward_+0.5": float((reward[sel] == BONUS).mean()),
                     "+0.5_at_stops": float(stop[bonus].mean()) if bonus.any() else 0.0,
                     "reward_-0.5": float((reward[sel] == PENALTY).mean()), "mean_reward": float(reward[sel].mean()),
                     "mean_nc_change": float(delta[sel].mean())})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--json", type=Path, help="also write the records here")
    args = parser.parse_args()
    rows = composition(args.dataset)
    keys = list(rows[0])
    print_table(keys, [[f"{r[k]:.3f}" if isinstance(r[k], float) else r[k] for k in keys] for r in rows])
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
