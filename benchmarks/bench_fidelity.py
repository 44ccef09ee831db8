"""Physical fidelity and cost of the physics presets, side by side in one run on one core: seconds per real
pick-and-place (the oracle's actions from eval states of every tier, and random on-cloth drags from fresh
crumples), physics steps per action, close pairs (non-neighbour vertex pairs closer than 1.5 vertex radii:
layers through each other) after crumpling and after the actions, half- and diagonal-fold stacking, how the
layers of a fold slide, divergences and safe re-runs.

    python benchmarks/bench_fidelity.py [--physics v2 v2-fast v1 v1-fast] [--crumples 6] [--actions 20]
                                        [--oracle-states 1]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from bench_env import on_cloth_action  # benchmarks/bench_env.py
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.config import PHYSICS
from clothflat.env.fidelity import close_pairs, fold, layer_drag
from clothflat.experts import make_policy
from clothflat.table import print_table


class Tally:
    """Seconds and physics steps of real pick-and-places (mis-picks excluded) and close pairs seen."""

    def __init__(self):
        self.seconds, self.moves, self.steps = 0.0, 0, 0
        self.pairs_start: list[int] = []
        self.pairs_end: list[int] = []

    def step(self, env: ClothFlattenEnv, action: np.ndarray):
        t0 = time.perf_counter()
        out = env.step(action)
        info = out[-1]
        if not info["mispick"] and not info["sim_unstable"]:
            self.seconds += time.perf_counter() - t0
            self.moves += 1
            self.steps += info["sim_steps"]
        return out

    def pairs(self, env: ClothFlattenEnv, at_start: bool) -> None:
        c = env.config
        (self.pairs_start if at_start else self.pairs_end).append(
            close_pairs(env.sim.vertices(), c.resolution, c.vertex_radius))


def measure(names: list[str], crumples: int, actions: int, oracle_states: int) -> dict[str, dict]:
    """Every column of the table for each physics preset. The presets take turns episode by episode, so
    that a load that comes and goes on the machine weighs on each of them alike."""
    envs = {name: ClothFlattenEnv(ClothConfig.for_physics(name)) for name in names}
    oracle, drags = {name: Tally() for name in names}, {name: Tally() for name in names}
    try:
        banks = {name: load_states("eval", name) for name in names}
        tiers = np.unique(banks[names[0]].tier)
        for tier, k in ((t, k) for t in tiers for k in range(oracle_states)):
            for name, env in envs.items():
                bank = banks[name]
                i = int(np.flatnonzero(bank.tier == tier)[k])
                policy = make_policy("oracle", seed=i)
                obs, info = env.reset(options={"state": bank[i]})
                oracle[name].pairs(env, True)
                for _ in range(env.config.max_steps):
                    obs, _, _, _, info = oracle[name].step(env, policy(obs, info))
                oracle[name].pairs(env, False)
        for k in range(crumples):
            for name, env in envs.items():
                rng = np.random.default_rng([0, k])
                env.reset(seed=k)
                drags[name].pairs(env, True)
                for _ in range(actions):
                    drags[name].step(env, on_cloth_action(env, rng))
                drags[name].pairs(env, False)
        return {name: summary(env, oracle[name], drags[name]) for name, env in envs.items()}
    finally:
        for env in envs.values():
            env.close()


def summary(env: ClothFlattenEnv, oracle: Tally, drags: Tally) -> dict:
    """The table's columns for one preset's env after its episodes; the folds are made here."""
    half, diagonal, slide = fold(env.sim, "half"), fold(env.sim, "diagonal"), layer_drag(env.sim)
    start, end = oracle.pairs_start + drags.pairs_start, oracle.pairs_end + drags.pairs_end
    return {
        "s/oracle pick-place": oracle.seconds / max(oracle.moves, 1),
        "s/random drag": drags.seconds / max(drags.moves, 1),
        "steps/action": (oracle.steps + drags.steps) / max(oracle.moves + drags.moves, 1),
        "close pairs at start (mean / max)": f"{np.mean(start):.1f} / {max(start)}",
        "after the actions": f"{np.mean(end):.1f} / {max(end)}",
        "half fold mm (over below)": f"{1000 * half['height']:.1f} ({1000 * half['over_below']:.1f})",
        "diagonal fold mm (over below)": f"{1000 * diagonal['height']:.1f} ({1000 * diagonal['over_below']:.1f})",
        "fold close pairs": half["close_pairs"] + diagonal["close_pairs"],
        "top / lower layer follow": f"{slide['top']:.2f} / {slide['lower']:.2f}",
        "divergences": env.unstable_count + env.sim.divergences,
        "safe re-runs": env.sim.safe_reruns,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--physics", nargs="+", choices=PHYSICS, default=list(PHYSICS))
    parser.add_argument("--crumples", type=int, default=6, help="fresh crumples, each followed by random drags")
    parser.add_argument("--actions", type=int, default=20, help="random on-cloth drags per crumple")
    parser.add_argument("--oracle-states", type=int, default=1, help="eval states per tier for oracle episodes")
    args = parser.parse_args()
    for name in ("crumples", "actions", "oracle_states"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} {getattr(args, name)}: at least 1")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows = list(measure(args.physics, args.crumples, args.actions, args.oracle_states).items())
    keys = list(rows[0][1])
    print_table(["physics", *keys],
                [(name, *(f"{r[k]:.3f}" if isinstance(r[k], float) else r[k] for k in keys)) for name, r in rows])


if __name__ == "__main__":
    main()
