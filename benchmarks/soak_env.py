"""Soak the environment at a physics preset (default v2): many random and oracle actions from many
crumples, counting NaN states, safe-setting re-runs and unstable steps (a table; exit status 1 on any NaN).

    python benchmarks/soak_env.py                       # 100 crumples x 100 actions = 10,000 actions
    python benchmarks/soak_env.py --physics v2-fast
    python benchmarks/soak_env.py --crumples 10 --actions 20
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from bench_env import on_cloth_action  # noqa: E402  (benchmarks/bench_env.py)
from clothflat.env import ClothConfig, ClothFlattenEnv  # noqa: E402
from clothflat.env.config import DEFAULT_PHYSICS, PHYSICS  # noqa: E402
from clothflat.experts import make_policy  # noqa: E402
from clothflat.table import print_table  # noqa: E402


def finite(env: ClothFlattenEnv, obs: dict) -> bool:
    """The physics state and every observation array hold only finite numbers."""
    return bool(np.isfinite(env.get_state()["physics"]).all() and np.isfinite(obs["depth"]).all())


def soak(crumples: int, actions: int, seed: int, physics: str = DEFAULT_PHYSICS) -> dict:
    """Per crumple: `actions` actions, each the oracle's with probability 1/2, else a random on-cloth drag."""
    env = ClothFlattenEnv(ClothConfig.for_physics(physics))
    rng = np.random.default_rng(seed)
    counts = {"actions": 0, "pick-places": 0, "nan states": 0, "safe re-runs": 0, "unstable": 0}
    start = time.perf_counter()
    try:
        for c in tqdm(range(crumples), desc="crumples"):
            obs, info = env.reset(seed=seed + c)
            oracle = make_policy("oracle", seed=seed + c)
            for _ in range(actions):
                a = oracle(obs, info) if rng.uniform() < 0.5 else on_cloth_action(env, rng)
                obs, _, _, _, info = env.step(a)
                counts["actions"] += 1
                counts["pick-places"] += not info["mispick"]
                counts["safe re-runs"] += info["sim_safe_rerun"]
                counts["unstable"] += info["sim_unstable"]
                counts["nan states"] += not finite(env, obs)
    finally:
        env.close()
    counts["seconds"] = round(time.perf_counter() - start, 1)
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--crumples", type=int, default=100)
    parser.add_argument("--actions", type=int, default=100, help="actions per crumple")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--physics", choices=PHYSICS, default=DEFAULT_PHYSICS)
    args = parser.parse_args()
    counts = soak(args.crumples, args.actions, args.seed, args.physics)
    print_table(list(counts), [tuple(counts.values())])
    raise SystemExit(1 if counts["nan states"] else 0)


if __name__ == "__main__":
    main()
