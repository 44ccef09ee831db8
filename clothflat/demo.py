"""The README's main job for now: roll out simple policies on eval states, print NC, write PNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from clothflat.env import ClothFlattenEnv, load_states
from clothflat.experts import make_policy

DEMO_POLICIES = ("random", "corner-pull")


def pick_states(bank, per_tier: int) -> list[int]:
    """Indices of the first `per_tier` states of each tier in the bank."""
    chosen = []
    for tier in sorted(t for t in bank.tier_counts() if t >= 0):
        chosen.extend(np.flatnonzero(bank.tier == tier)[:per_tier].tolist())
    return chosen


def rollout(env: ClothFlattenEnv, policy, state: dict, steps: int) -> dict:
    """One episode from `state`: NC per step (step 0 = initial) and the RGB frames."""
    obs, info = env.reset(options={"state": state})
    nc, frames = [info["nc"]], [obs["rgb"]]
    for _ in range(steps):
        obs, _, _, _, info = env.step(policy(obs, info))
        nc.append(info["nc"])
        frames.append(obs["rgb"])
    return {"nc": np.array(nc), "frames": np.stack(frames)}


def run_demo(out: Path, episodes_per_tier: int = 1, steps: int = 10, seed: int = 0) -> dict:
    """Roll out each demo policy on the same eval states; print the NC table and save PNGs in `out`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    bank = load_states("eval")
    indices = pick_states(bank, episodes_per_tier)
    env = ClothFlattenEnv()
    results = {}
    try:
        for name in DEMO_POLICIES:
            runs = [rollout(env, make_policy(name, seed=seed + i), bank[i], steps) for i in indices]
            results[name] = np.stack([r["nc"] for r in runs])
            strip = np.concatenate([np.concatenate(list(r["frames"]), axis=1) for r in runs], axis=0)
            Image.fromarray(strip).save(out / f"frames_{name}.png")
    finally:
        env.close()
    header = "step " + " ".join(f"{n:>12s}" for n in results)
    print(f"mean NC over {len(indices)} eval states (tiers {sorted(set(bank.tier[indices].tolist()))})")
    print(header)
    for t in range(steps + 1):
        print(f"{t:>4d} " + " ".join(f"{results[n][:, t].mean():>12.3f}" for n in results))
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, nc in results.items():
        ax.plot(nc.mean(axis=0), marker="o", label=name)
    ax.set_xlabel("step")
    ax.set_ylabel("normalised coverage")
    ax.set_ylim(0, 1.02)
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "nc_per_step.png", dpi=120)
    plt.close(fig)
    print(f"wrote {out / 'nc_per_step.png'} and frames_<policy>.png")
    return results
