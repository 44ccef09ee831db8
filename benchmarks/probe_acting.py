"""Probe cheaper acting settings of a shipped model before evaluating them in the closed loop: on the same
observations, how well each optimises the shipped planner's own objective (the score that the shipped settings
give the returned action: with `views` 8, the mean over the eight views of the expected NC gain), and how long
it takes. The observations are the shipped model's own, acting on dev states of a bank (never an eval state).

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/probe_acting.py --states outputs/variants/heldout-v2.npz:dev \\
        --acting "seed=1" --acting "view_screen=50 population=250"

Each row: the mean objective, its paired difference from the shipped settings (± standard error over the
observations), the median seconds per action and the samples scored per action (each scored in every view
unless screened). The objective favours planners that optimise exactly it (the shipped settings, any seed):
a planner scoring fewer views is read in the closed loop (`clothflat eval`), not here.
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np
import torch
from tqdm import tqdm

from bench_planner import record_episodes
from clothflat.cli import key_values
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.eval.runner import apply_acting
from clothflat.policies.planet_clothpick import PlaNetClothPickPolicy
from clothflat.policies.pretrained import resolve_pretrained
from clothflat.table import print_table


@torch.no_grad()
def probe(policy: PlaNetClothPickPolicy, batch: dict, overrides: dict) -> tuple[float, float, int]:
    """(the shipped objective of the action planned with `overrides`, seconds, samples scored) on one observation,
    each from a fresh belief."""
    shipped = {name: getattr(policy.config, name) for name in overrides}
    apply_acting(policy.config, overrides)
    policy.reset()
    start = time.perf_counter()
    action = policy.select_action(batch)
    seconds = time.perf_counter() - start
    scored = sum(len(samples) for samples, _ in policy.last_plan_trace)
    for name, value in shipped.items():
        setattr(policy.config, name, value)
    policy.reset()
    encoded = policy.encode_observation(batch, policy.config.views)
    objective = policy.view_scorer(policy.posterior(encoded), encoded)(action[:, None].float())
    return float(objective[0]), seconds, scored


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shipped", default="cpu-small", help="the shipped model's name")
    parser.add_argument("--states", default="dev", help="the bank split whose states are played (not eval)")
    parser.add_argument("--count", type=int, default=30, help="states played")
    parser.add_argument("--steps", type=int, default=3, help="steps per state at most")
    parser.add_argument("--physics", default="v2")
    parser.add_argument("--acting", action="append", default=[], metavar="'KEY=VALUE ...'",
                        help="planner overrides of one row (repeatable)")
    args = parser.parse_args()
    if args.states.rpartition(":")[2] == "eval":  # "eval", or PATH:eval
        parser.error(f"--states {args.states}: probe on dev states, the eval states are for the closed loop")
    model = resolve_pretrained(f"pretrained:{args.shipped}")
    policy = PlaNetClothPickPolicy.from_pretrained(model).eval()
    rows = {"shipped settings": {}}
    for words in args.acting:  # each row checked before anything runs
        try:
            rows[words] = key_values(words.split())
            apply_acting(copy.deepcopy(policy.config), rows[words])
        except ValueError as err:
            parser.error(f"--acting {words!r}: {err}")
    episodes = record_episodes(model, args.count, args.steps, args.states, args.physics)
    batches = [observation_to_lerobot(obs) for episode in episodes for obs in episode]
    results = {name: [] for name in rows}
    for batch in tqdm(batches, desc="observations"):  # the rows take turns, so that a shared machine slows them alike
        for name, overrides in rows.items():
            results[name].append(probe(policy, batch, overrides))
    base = np.array([objective for objective, _, _ in results["shipped settings"]])
    table = []
    for name, runs in results.items():
        objective, seconds, scored = (np.array(column) for column in zip(*runs))
        diff = objective - base
        table.append((name, f"{objective.mean():.4f}", f"{diff.mean():+.4f} ± {diff.std(ddof=1) / np.sqrt(len(diff)):.4f}",
                      f"{np.median(seconds):.3f}", f"{scored.mean():.0f}"))
    print(f"pretrained:{args.shipped}, {len(batches)} observations of {args.count} states of {args.states} "
          f"({args.physics}), {torch.get_num_threads()} thread(s)")
    print_table(["acting", "objective", "minus the shipped settings", "median s / action", "samples scored"], table)


if __name__ == "__main__":
    main()
