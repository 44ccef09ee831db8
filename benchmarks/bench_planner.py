"""Benchmark ClothMaskPick-MPC planning per action: ours (horizon-1 fast path: action-independent work
done once, only on-mask samples scored) against a straightforward batched implementation (every sample
rolled through the full transition and reward head, off-mask samples then discarded), fp32 and bf16
autocast, at the paper's model size and budget (5000 samples x 100 iterations), and ours with each
conditioning lever (action-local features, Fourier features), the stop rule and the view ensemble.

    python benchmarks/bench_planner.py [--population 5000] [--iterations 100] [--repeats 2] [--device cpu]
"""

from __future__ import annotations

import argparse
import contextlib
import time

import torch

from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.env import ClothFlattenEnv
from clothflat.planning import CEMConfig, on_mask
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.table import print_table


# planner rows: the baseline, ours, and ours with each lever of the [learning] issue (config overrides)
VARIANTS = {
    "straightforward": {},
    "ours, all iterations": {},
    "ours, stop at collapse": {},
    "ours + action_local": {"action_local": True},
    "ours + action_fourier=4": {"action_fourier": 4},
    "ours + stop rule (head nc)": {"head": "nc", "stop_gain": 0.005},
    "ours + action_local, views=4": {"action_local": True, "views": 4},
    "ours + action_local, views=8": {"action_local": True, "views": 8},
}


def straightforward_plan(policy, batch, config: CEMConfig, generator):
    """The baseline: re-encode, roll every sample through `imagine`, mask by -inf, refit on elites."""
    model = policy.model
    from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images
    from clothflat.policies.planet_clothpick.world_model import to_model_images

    embed = model.encode(to_model_images(batch_images(batch, ("rgb",)))).embed[:, 0]
    h, _ = model.transition.initial(1, embed.device)
    state = model.transition.posterior(h, embed, sample=False)
    mask = batch_images(batch, ("mask",))["mask"][0, 0, 0] > 0.5
    mean, std = torch.zeros(1, 4), torch.ones(1, 4)
    for _ in range(config.iterations):
        samples = (mean + std * torch.randn(config.population, 1, 4, generator=generator)).clamp(-1, 1)
        n = len(samples)
        rolled = model.transition.imagine(state.h.expand(n, -1), state.z.expand(n, -1), samples, sample=False)
        values = model.head(rolled.features())[:, 0, 0].float()
        values = torch.where(on_mask(samples[:, 0, :2], mask), values, torch.full_like(values, -float("inf")))
        elites = samples[torch.topk(values, config.elites).indices]
        mean, std = elites.mean(0), elites.std(0, unbiased=False)
    return mean


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--population", type=int, default=5000)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    env = ClothFlattenEnv()
    obs, _ = env.reset(seed=3)
    env.close()
    batch = observation_to_lerobot(obs)
    torch.manual_seed(0)
    cem = CEMConfig(args.population, args.iterations)
    rows = []
    for dtype in ("fp32", "bf16"):
        autocast = torch.autocast(torch.device(args.device).type, dtype=torch.bfloat16) if dtype == "bf16" \
            else contextlib.nullcontext()
        for name, lever in VARIANTS.items():
            stop = 0.0 if name.endswith("all iterations") or name == "straightforward" else 1e-3
            torch.manual_seed(0)  # the same weights for every row
            policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(
                device=args.device, population=args.population, iterations=args.iterations, planner_dtype=dtype,
                planner_stop_std=stop, **lever)).to(args.device).eval()
            times = []
            for _ in range(args.repeats):
                policy.reset()
                t0 = time.perf_counter()
                with torch.no_grad():
                    if name.startswith("ours"):
                        policy.select_action(batch)
                    else:
                        with autocast:
                            straightforward_plan(policy, batch, cem, torch.Generator().manual_seed(0))
                if args.device.startswith("cuda"):
                    torch.cuda.synchronize()
                times.append(time.perf_counter() - t0)
            iterations = len(policy.last_plan_trace) if name.startswith("ours") else args.iterations
            rows.append((name, dtype, min(times), iterations))
    base = {d: t for n, d, t, _ in rows if n == "straightforward"}
    on = float(on_mask(torch.zeros(1, 2), torch.from_numpy(obs["mask"]))[0])
    print(f"CEM {args.population} x {args.iterations}, horizon 1, device {args.device}, "
          f"mask covers {obs['mask'].mean():.0%} of the image (centre on mask: {bool(on)})")
    print_table(["planner", "dtype", "iterations run", "s / action", "speed-up vs straightforward fp32"],
                [(name, dtype, it, f"{t:.3f}", f"{base['fp32'] / t:.1f}x") for name, dtype, t, it in rows])


if __name__ == "__main__":
    main()
