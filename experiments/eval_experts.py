"""Mean NC per tier at steps 5, 10 and 20 for scripted experts on the eval bank (a markdown table).

    python experiments/eval_experts.py --policies oracle noisy-oracle random --per-tier 20 --steps 20
    python experiments/eval_experts.py --physics v1       # the same at physics v1 (no cloth-cloth contact)
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from clothflat.cli import key_values  # noqa: E402
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states  # noqa: E402
from clothflat.env.config import DEFAULT_PHYSICS, PHYSICS  # noqa: E402
from clothflat.experts import POLICIES, make_policy  # noqa: E402
from clothflat.eval.report import report_steps  # noqa: E402
from clothflat.table import print_table  # noqa: E402


def run_episode(env: ClothFlattenEnv, policy, state: dict, steps: int) -> np.ndarray:
    """NC after each step of one episode (index 0 = the initial NC)."""
    policy.reset()
    obs, info = env.reset(options={"state": state})
    nc = [info["nc"]]
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs, info))
        nc.append(info["nc"])
    return np.array(nc)


def evaluate(names: list[str], per_tier: int, steps: int, tiers: list[int], seed: int,
             config: ClothConfig | None = None) -> dict:
    """{policy: {tier: (episodes, steps + 1) NC}} on the first `per_tier` eval states of each tier."""
    env = ClothFlattenEnv(config)
    bank = load_states("eval", env.config.physics if env.config.physics != "custom" else DEFAULT_PHYSICS)
    results = {}
    try:
        for name in names:
            results[name] = {}
            start = time.perf_counter()
            for tier in tiers:
                idx = np.flatnonzero(bank.tier == tier)[:per_tier]
                results[name][tier] = np.stack(
                    [run_episode(env, make_policy(name, seed=seed + int(i)), bank[int(i)], steps) for i in idx])
            print(f"# {name}: {time.perf_counter() - start:.0f} s, {env.sim.safe_reruns} safe re-runs, "
                  f"{env.unstable_count} unstable steps", flush=True)
    finally:
        env.close()
    return results


def rows(results: dict, steps: int) -> tuple[list[str], list[tuple]]:
    """Header and rows: one per policy and tier, plus tiers 2-4 and all tiers pooled."""
    cols = report_steps(steps)
    out = []
    for name, per_tier in results.items():
        groups = [(str(t), nc) for t, nc in per_tier.items()]
        hard = [nc for t, nc in per_tier.items() if t >= 2]
        if hard:
            groups.append(("2-4", np.concatenate(hard)))
        groups.append(("all", np.concatenate(list(per_tier.values()))))
        for label, nc in groups:
            out.append((name, label, len(nc), f"{nc[:, 0].mean():.3f}", *(f"{nc[:, s].mean():.3f}" for s in cols)))
    return ["policy", "tier", "episodes", "NC0", *(f"step {s}" for s in cols)], out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policies", nargs="+", default=["oracle"], help=f"any of {sorted(POLICIES)}")
    parser.add_argument("--per-tier", type=int, default=20, help="eval states per tier (the bank has 20)")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--tiers", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--seed", type=int, default=0, help="policy seed = seed + state index")
    parser.add_argument("--physics", choices=list(PHYSICS), default=DEFAULT_PHYSICS,
                        help="the physics preset, and the packaged bank of its version")
    parser.add_argument("--env", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="ClothConfig overrides on top of --physics, e.g. noslip_iterations=2")
    args = parser.parse_args()
    unknown = [p for p in args.policies if p not in POLICIES]
    if unknown:
        parser.error(f"unknown policies {unknown}; choose from {sorted(POLICIES)}")
    try:
        config = ClothConfig.from_dict({**ClothConfig.for_physics(args.physics).to_dict(), **key_values(args.env)})
    except (TypeError, ValueError) as err:
        parser.error(f"--env {' '.join(args.env)}: {err}")
    results = evaluate(args.policies, args.per_tier, args.steps, args.tiers, args.seed, config)
    print_table(*rows(results, args.steps))


if __name__ == "__main__":
    main()
