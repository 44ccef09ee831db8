"""Is a planner's predicted gain worth acting on? Would a margin (move only when the plan is predicted to
gain at least this much NC over doing nothing) lift a policy that moves too often?

For the first N crumpled states of a bank (spread over the tiers, tier 0 left out), lets a checkpoint (VSF:
any policy that sets `predicted_gain`) plan its first action, reads the plan's predicted NC gain over doing
nothing, carries out what the policy does (the plan, or the stop where doing nothing is predicted to cover
more) from the same state for its true NC change, and prints the Spearman correlation of the two over the
moves made and, for each margin, how many first moves it lets through and their true NC
change: the mean over the moves it keeps, and over all states (a state whose move is held back counts 0,
the stop's). A margin is worth its stops where it raises the second mean.

    python experiments/gain_margin.py outputs/v3-8280/runs/vsf-s0 --states eval --episodes 40
    python experiments/gain_margin.py outputs/v3-8280/runs/vsf-s0 --planner iterations=1   # random shooting
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from clothflat.cli import key_values  # noqa: E402
from clothflat.env import ClothFlattenEnv, load_states  # noqa: E402
from clothflat.eval.report import spearman  # noqa: E402
from clothflat.eval.runner import make_actor, select_states  # noqa: E402
from clothflat.table import print_table  # noqa: E402


def first_moves(spec: str, states: str, episodes: int, seed: int, overrides: dict
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """(predicted gains, true NC changes) of the first action (acting `overrides`) on each crumpled state, and
    how many states the mask's stop rule left alone (no plan made)."""
    bank, env = load_states(states), ClothFlattenEnv()
    crumpled = [i for i in select_states(bank, None) if bank.tier[i] > 0][:episodes]
    actor = make_actor(spec, seed, **overrides)
    gains, changes, unplanned = [], [], 0
    for index in tqdm(crumpled, desc="states", unit="state"):
        obs, info = env.reset(options={"state": bank[index]})
        actor.reset()
        action = np.asarray(actor(obs, info), dtype=np.float64)
        gain = actor.policy.predicted_gain
        if gain is None:
            unplanned += 1
            continue
        _, _, _, _, after = env.step(action)
        gains.append(gain), changes.append(after["nc"] - info["nc"])
    return np.array(gains), np.array(changes), unplanned


def summary(gains: np.ndarray, changes: np.ndarray, unplanned: int) -> str:
    """How many states moved, stopped or were left alone, and the Spearman of predicted gain and true NC
    change over the moves made (predicted gain >= 0)."""
    total, moved = len(gains) + unplanned, gains >= 0
    rho = spearman(gains[moved], changes[moved]) if moved.sum() > 2 else float("nan")
    return (f"{total} crumpled states, {unplanned} left alone by the mask's stop rule, {len(gains) - moved.sum()} "
            f"stopped (doing nothing predicted best); Spearman predicted gain ~ true NC change over the "
            f"{moved.sum()} moves made: {rho:+.3f}")


def margin_rows(gains: np.ndarray, changes: np.ndarray, unplanned: int, margins: list[float]) -> list[tuple]:
    """Per margin: the moves whose predicted gain reaches it, their mean true NC change, and their summed
    change over all states (held-back moves, stops and states left alone count 0)."""
    total, rows = len(gains) + unplanned, []
    for margin in margins:
        kept = gains >= margin
        rows.append((f"{margin:g}", f"{int(kept.sum())}", f"{changes[kept].mean():+.3f}" if kept.any() else "-",
                     f"{changes[kept].sum() / total:+.3f}"))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("checkpoint")
    parser.add_argument("--states", default="eval")
    parser.add_argument("--episodes", type=int, default=40, help="crumpled states (tiers 1 and up)")
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 0.01, 0.02, 0.05, 0.1, 0.2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--planner", nargs="*", default=[], metavar="KEY=VALUE",
                        help="acting overrides, e.g. iterations=1 population=500")
    args = parser.parse_args()
    if args.episodes < 2:
        parser.error(f"--episodes {args.episodes}: at least 2 (a correlation needs two moves)")
    gains, changes, unplanned = first_moves(args.checkpoint, args.states, args.episodes, args.seed,
                                           key_values(args.planner))
    print(summary(gains, changes, unplanned))
    print_table(["margin", "moves made", "true ΔNC of those", "true ΔNC per state"],
                margin_rows(gains, changes, unplanned, args.margins))


if __name__ == "__main__":
    main()
