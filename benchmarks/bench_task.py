"""Does the task's reward agree with its expert? Every scripted data policy on fresh crumples, per task.

For each task (default: v3, the paper's framing, beside v2, the close framing of clothflat before 1.0) and
each policy, plays `--crumples` fresh crumples (`env.reset(seed=...)` from `--seed` on: seeds no bank uses)
for `--steps` steps and prints, per policy: the share of its cloth-grasping moves (neither a mis-pick nor
a stop) with a coordinate at |a| >= 0.7 (the paper's workspace rule), their mean paper reward, the
mis-pick and stop shares of all steps, the mean NC gain per move, NC at steps 10 and 20, and for the
oracle how far the flattened cloth reaches in pixel space (max |x|, |y| of its vertices once NC >= 0.95).

    python benchmarks/bench_task.py [--tasks v3 v2] [--policies oracle random ...] [--crumples 12]
        [--steps 20] [--seed 900001] [--workers 2] [--json FILE]

Default: the scripted policies of the data recipes and the Wrinkle heuristic, 12 crumples, 20 steps.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from tqdm import tqdm

from clothflat.env import ClothConfig, ClothFlattenEnv
from clothflat.env.camera import world_to_pixel
from clothflat.env.rewards import LARGE_ACTION, paper_reward
from clothflat.experts import make_policy

DATA_POLICIES = ("oracle", "noisy-oracle", "fold-diagonal-0", "random", "corner", "mix", "small-drag", "wrinkle")
FLAT_NC = 0.95


def play(args: tuple) -> dict:
    """Worker: one crumple of seed `seed` played by `policy` at `task` for `steps` steps."""
    task, policy_name, seed, steps = args
    env = ClothFlattenEnv(ClothConfig.for_physics(task, max_steps=steps))
    name, params = policy_spec(policy_name)
    if _takes_config(name):
        params["config"] = env.config
    policy = make_policy(name, seed=seed, **params)
    obs, info = env.reset(seed=seed)
    nc, moves, rewards, mispicks, stops, reach = [info["nc"]], [], [], 0, 0, 0.0
    for _ in range(steps):
        action = np.asarray(policy(obs, info), dtype=np.float64)
        before = info["nc"]
        obs, _, _, _, info = env.step(action)
        stopped = bool(getattr(policy, "stopped", False))
        stops += stopped
        mispicks += info["mispick"] and not stopped
        if not info["mispick"] and not stopped:
            moves.append(float(np.abs(action).max()))
            rewards.append(float(paper_reward(before, info["nc"], action)))
        nc.append(info["nc"])
        if info["nc"] >= FLAT_NC:
            reach = max(reach, float(np.abs(world_to_pixel(info["vertices"][:, :2], env.config.view_half_extent)).max()))
    env.close()
    return {"task": task, "policy": policy_name, "nc": nc, "moves": moves, "rewards": rewards,
            "mispicks": mispicks, "stops": stops, "reach": reach}


def policy_spec(spec: str) -> tuple[str, dict]:
    """`NAME` or `NAME:KEY=VALUE,...` (values as JSON, e.g. `oracle:angle_step=1.5708`) -> name, parameters."""
    name, _, rest = spec.partition(":")
    params = {}
    for item in filter(None, rest.split(",")):
        key, _, value = item.partition("=")
        params[key] = json.loads(value)
    return name, params


def _takes_config(name: str) -> bool:
    import inspect

    from clothflat.experts import POLICIES

    return "config" in inspect.signature(POLICIES[name]).parameters


def summarise(episodes: list[dict], steps: int) -> dict:
    """One table row from a task's and policy's episodes."""
    moves = np.concatenate([e["moves"] for e in episodes])
    rewards = np.concatenate([e["rewards"] for e in episodes])
    nc = np.array([e["nc"] for e in episodes])
    gain = (nc[:, -1] - nc[:, 0]).sum() / max(len(moves), 1)

    def at(step: int) -> float | None:
        return float(nc[:, step].mean()) if step <= steps else None

    return {"moves": int(len(moves)), "past_0.7": float((moves >= LARGE_ACTION).mean()) if len(moves) else 0.0,
            "paper_reward": float(rewards.mean()) if len(rewards) else float("nan"),
            "mispick": sum(e["mispicks"] for e in episodes) / (len(episodes) * steps),
            "stop": sum(e["stops"] for e in episodes) / (len(episodes) * steps),
            "nc_gain_per_move": float(gain), "nc0": float(nc[:, 0].mean()), "nc10": at(10), "nc20": at(20),
            "flat_reach": max(e["reach"] for e in episodes)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["v3", "v2"])
    parser.add_argument("--policies", nargs="+", default=list(DATA_POLICIES),
                        help="NAME or NAME:KEY=VALUE,... (e.g. oracle:angle_step=1.5708, the axis-aligned oracle)")
    parser.add_argument("--crumples", type=int, default=12)
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--seed", type=int, default=900001, help="the first crumple's seed (banks use 0-2027)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", help="also write the rows here")
    args = parser.parse_args()
    jobs = [(t, p, args.seed + k, args.steps) for t in args.tasks for p in args.policies for k in range(args.crumples)]
    with ProcessPoolExecutor(args.workers) as pool:
        episodes = list(tqdm(pool.map(play, jobs), total=len(jobs), desc="episodes", unit="ep"))
    rows = []
    print("| task | policy | moves | moves past 0.7 | mean paper reward of moves | mis-pick | stop | NC gain / move "
          "| NC0 | NC@10 | NC@20 | flat cloth's reach |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for task in args.tasks:
        for name in args.policies:
            row = {"task": task, "policy": name,
                   **summarise([e for e in episodes if e["task"] == task and e["policy"] == name], args.steps)}
            rows.append(row)
            fmt = {k: "-" if v is None else f"{v:.2f}" if isinstance(v, float) else v for k, v in row.items()}
            print(f"| {task} | {name} | {fmt['moves']} | {fmt['past_0.7']} | {fmt['paper_reward']} | {fmt['mispick']} "
                  f"| {fmt['stop']} | {row['nc_gain_per_move']:.3f} | {fmt['nc0']} | {fmt['nc10']} | {fmt['nc20']} "
                  f"| {fmt['flat_reach'] if row['flat_reach'] else '-'} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"args": vars(args), "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
