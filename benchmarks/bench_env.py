"""Benchmark the environment on one core: seconds per pick-and-place of the oracle's grasping actions
(from eval states of every tier) and of random on-cloth drags, per 20-step episode, physics steps per
second and render milliseconds, at several cloth resolutions: each physics preset (default: all four) in
the same run. benchmarks/bench_fidelity.py measures what the presets simulate.

    python benchmarks/bench_env.py [--actions 20] [--episodes 2] [--oracle-states 2] [--resolutions 16 25 32]
                                   [--physics v2 v2-fast v1 v1-fast]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.config import PHYSICS
from clothflat.env.camera import world_to_pixel
from clothflat.experts import make_policy
from clothflat.table import print_table


def on_cloth_action(env: ClothFlattenEnv, rng: np.random.Generator) -> np.ndarray:
    """Pick a random vertex's pixel and place it nearby, so that nearly every action moves the cloth."""
    verts = env.sim.vertices()
    pick = world_to_pixel(verts[rng.integers(len(verts)), :2], env.config.view_half_extent)
    return np.clip(np.r_[pick, pick + rng.normal(0, 0.25, 2)], -1, 1)


def oracle_seconds_per_pick_place(env: ClothFlattenEnv, per_tier: int) -> float:
    """Mean seconds of the oracle's real pick-and-places (mis-picks and stops excluded), 20-step episodes
    from the first `per_tier` eval states of each tier."""
    bank = load_states("eval", env.config.physics)
    total, count = 0.0, 0
    for tier in np.unique(bank.tier):
        for i in np.flatnonzero(bank.tier == tier)[:per_tier]:
            oracle = make_policy("oracle", seed=int(i))
            obs, info = env.reset(options={"state": bank[int(i)]})
            for _ in range(env.config.max_steps):
                a = oracle(obs, info)
                t0 = time.perf_counter()
                obs, _, _, _, info = env.step(a)
                if not info["mispick"]:
                    total, count = total + time.perf_counter() - t0, count + 1
    return total / max(count, 1)


def measure(config: ClothConfig, actions: int, episodes: int, oracle_states: int) -> dict:
    env = ClothFlattenEnv(config)
    rng = np.random.default_rng(0)
    try:
        oracle = oracle_seconds_per_pick_place(env, oracle_states) if config.resolution == 16 else float("nan")
        env.reset(seed=0)
        steps, t_step, t_render, moves = 0, 0.0, 0.0, 0
        for _ in range(actions):
            a = on_cloth_action(env, rng)
            t0 = time.perf_counter()
            _, _, _, _, info = env.step(a)
            t_step += time.perf_counter() - t0
            steps += info["sim_steps"]
            moves += not info["mispick"]
            t0 = time.perf_counter()
            env._observe()
            t_render += time.perf_counter() - t0
        t0 = time.perf_counter()
        for e in range(episodes):
            env.reset(seed=100 + e)
            for _ in range(config.max_steps):
                env.step(on_cloth_action(env, rng))
        t_episode = (time.perf_counter() - t0) / episodes
        sim_time = t_step - t_render  # each step renders one observation
        return {
            "s/oracle pick-place": oracle,
            "s/random drag": t_step / actions,
            "s/episode": t_episode,
            "steps/s": steps / max(sim_time, 1e-9),
            "render ms": 1000 * t_render / actions,
            "steps/action": steps / max(moves, 1),
            "safe re-runs": env.sim.safe_reruns,
            "unstable": env.unstable_count,
        }
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--actions", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--oracle-states", type=int, default=2, help="eval states per tier (16x16 only)")
    parser.add_argument("--resolutions", type=int, nargs="+", default=[16, 25, 32])
    parser.add_argument("--physics", nargs="+", choices=PHYSICS, default=list(PHYSICS))
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows = []
    for res in args.resolutions:
        for physics in args.physics:
            rows.append((res, physics, measure(ClothConfig.for_physics(physics, resolution=res), args.actions,
                                               args.episodes, args.oracle_states)))
    keys = ["s/oracle pick-place", "s/random drag", "s/episode", "steps/s", "render ms", "steps/action",
            "safe re-runs", "unstable"]
    table = []
    for res, label, r in rows:
        cells = [f"{r[k]:.3f}" if isinstance(r[k], float) else r[k] for k in keys]
        table.append((f"{res}x{res}", label, *cells))
    print_table(["grid", "physics", *keys], table)


if __name__ == "__main__":
    main()
