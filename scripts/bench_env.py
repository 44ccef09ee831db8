"""Benchmark the environment on one core: seconds per pick-and-place and per 20-step episode, physics
steps per second and render milliseconds, at several cloth resolutions, against a baseline in the same
run (the same primitive with a fixed settle time: no early exit once the cloth is still).

    python scripts/bench_env.py [--actions 20] [--episodes 2] [--resolutions 16 25 32]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from table import print_table

from clothflat.env import ClothConfig, ClothFlattenEnv
from clothflat.env.camera import world_to_pixel


def on_cloth_action(env: ClothFlattenEnv, rng: np.random.Generator) -> np.ndarray:
    """Pick a random vertex's pixel and place it nearby, so that nearly every action moves the cloth."""
    verts = env.sim.vertices()
    pick = world_to_pixel(verts[rng.integers(len(verts)), :2], env.config.view_half_extent)
    return np.clip(np.r_[pick, pick + rng.normal(0, 0.25, 2)], -1, 1)


def measure(config: ClothConfig, actions: int, episodes: int) -> dict:
    env = ClothFlattenEnv(config)
    rng = np.random.default_rng(0)
    try:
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
            "s/action": t_step / actions,
            "s/episode": t_episode,
            "steps/s": steps / max(sim_time, 1e-9),
            "render ms": 1000 * t_render / actions,
            "steps/action": steps / max(moves, 1),
            "unstable": env.unstable_count,
        }
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--actions", type=int, default=20)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--resolutions", type=int, nargs="+", default=[16, 25, 32])
    parser.add_argument("--no-self-collision-row", action="store_true")
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rows = []
    for res in args.resolutions:
        for label, early in (("ours (early settle exit)", True), ("baseline (fixed settle)", False)):
            rows.append((res, label, measure(ClothConfig(resolution=res, early_settle_exit=early),
                                             args.actions, args.episodes)))
    if not args.no_self_collision_row:
        cfg = ClothConfig(self_collision=True, solver_iterations=150)
        rows.append((16, "self-collision, 150 solver iterations", measure(cfg, args.actions, args.episodes)))
    keys = ["s/action", "s/episode", "steps/s", "render ms", "steps/action", "unstable"]
    table = []
    for res, label, r in rows:
        cells = [f"{r[k]:.3f}" if isinstance(r[k], float) else r[k] for k in keys]
        table.append((f"{res}x{res}", label, *cells))
    print_table(["grid", "variant", *keys], table)


if __name__ == "__main__":
    main()
