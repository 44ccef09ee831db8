"""Benchmark ClothMaskPick-MPC planning per action: ours (horizon-1 fast path: action-independent work
done once, only on-mask samples scored) against a straightforward batched implementation (every sample
rolled through the full transition and reward head, off-mask samples then discarded), fp32 and bf16
autocast, at the paper's model size and budget (5000 samples x 100 iterations), and ours with each
conditioning lever (action-local features, Fourier features), the stop rule and the view ensemble.

    python benchmarks/bench_planner.py [--population 5000] [--iterations 100] [--repeats 2] [--device cpu]

With --shipped NAME, instead: seconds per action of a shipped model at its own acting settings, before
(the code and the shipped folder of git revision --before, checked out in a worktree under /tmp: the acting
settings shipped then) and after (this tree) in one run, fp32 and bf16, on the observations of a few eval-bank
episodes at the v1 physics, each variant in its own process and the variants taking turns, so that a shared
machine slows them alike; each --acting adds this tree with those planner overrides (another planner):

    OMP_NUM_THREADS=1 taskset -c 1 python benchmarks/bench_planner.py --shipped cpu-small --before 90082bf \
        --acting "view_screen=0 population=500"
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import pickle
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import torch

from clothflat.cli import key_values
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.env import ClothFlattenEnv
from clothflat.planning import CEMConfig, on_mask
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.table import print_table
from revisions import worktree


# planner rows: the baseline, ours, and ours with each lever of the learning bar (config overrides)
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


# times select_action (with the eval's observation conversion) on pickled episodes; runs in its own process
# against either tree, so it uses only what both have
TIMER = r"""
import json, pickle, sys, time, torch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.policies.planet_clothpick import PlaNetClothPickPolicy
torch.set_num_threads(int(sys.argv[4]))
policy = PlaNetClothPickPolicy.from_pretrained(sys.argv[1])
for key, value in json.loads(sys.argv[3]).items():
    setattr(policy.config, key, value)
policy = policy.to(sys.argv[5]).eval()
seconds = []
for observations in pickle.load(open(sys.argv[2], "rb")):
    policy.reset()
    for obs in observations:
        t0 = time.perf_counter()
        policy.select_action(observation_to_lerobot(obs))[0].cpu()
        seconds.append(time.perf_counter() - t0)
print(json.dumps(seconds))
"""


def record_episodes(model: Path, states: int, steps: int, bank: str = "eval", physics: str = "v1") -> list[list[dict]]:
    """The observations of the first `states` states of `bank` (spread over the tiers; a split name is the
    packaged bank of `physics`) at `physics`, the model acting for up to `steps` steps (to its stop)."""
    from clothflat.env import ClothConfig, load_states
    from clothflat.eval.runner import CheckpointActor, select_states

    bank = load_states(bank, physics=physics)
    env = ClothFlattenEnv(ClothConfig.for_physics(physics))
    actor = CheckpointActor(model)
    episodes = []
    for index in select_states(bank, states):
        obs, info = env.reset(options={"state": bank[index]})
        actor.reset()
        episodes.append([])
        for _ in range(steps):
            episodes[-1].append(obs)
            action = actor(obs, info)
            if actor.stopped:
                break
            obs, _, _, _, info = env.step(np.asarray(action, dtype=np.float64))
    env.close()
    return episodes


def shipped(args) -> None:
    """Before and after on one shipped model: median and p95 seconds per action per variant."""
    from clothflat.policies.pretrained import resolve_pretrained

    from clothflat.eval.runner import CheckpointActor

    model = resolve_pretrained(f"pretrained:{args.shipped}")
    for words in args.acting:  # refused by name before anything is timed
        try:
            CheckpointActor(model, **key_values(words.split()))
        except ValueError as err:
            sys.exit(f"bench_planner.py: --acting {words!r}: {err}")
    episodes = record_episodes(model, args.states, args.steps)
    trees = {f"before ({args.before})": worktree(args.before), "after (this tree)": Path(__file__).resolve().parents[1]}
    after = list(trees)[1]
    # each tree acts with its own shipped folder: the same weights, and the acting settings shipped then
    folders = {tree: root / model.relative_to(trees[after]) for tree, root in trees.items()}
    if not folders[list(trees)[0]].is_dir():
        sys.exit(f"bench_planner.py: pretrained:{args.shipped} was not shipped at {args.before}")
    variants = [(tree, f"planner_dtype={dtype}") for tree in trees for dtype in ("fp32", "bf16")]
    variants += [(after, words) for words in args.acting]
    seconds = {v: [] for v in variants}
    threads = os.environ.get("OMP_NUM_THREADS", "1")
    with tempfile.NamedTemporaryFile(suffix=".pkl") as file:
        pickle.dump(episodes, file)
        file.flush()
        for _ in range(args.repeats):
            for tree, words in variants:
                env = {**os.environ, "PYTHONPATH": str(trees[tree])}
                out = subprocess.run([sys.executable, "-c", TIMER, str(folders[tree]), file.name,
                                      json.dumps(key_values(words.split())), threads, args.device],
                                     cwd=trees[tree], env=env, check=True, capture_output=True, text=True).stdout
                seconds[tree, words] += json.loads(out.strip().splitlines()[-1])
    before = float(np.median(seconds[variants[0]]))
    print(f"pretrained:{args.shipped} at its acting settings (but for the overrides), {sum(map(len, episodes))} "
          f"observations of {len(episodes)} eval episodes (v1 physics) x {args.repeats} turns, device {args.device}, "
          f"{threads} thread(s)")
    print_table(["code", "overrides", "median s / action", "p95", "speed-up (median) vs before fp32"],
                [(tree, words, f"{np.median(t):.3f}", f"{np.percentile(t, 95):.3f}", f"{before / np.median(t):.1f}x")
                 for (tree, words), t in seconds.items()])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--population", type=int, default=5000)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--shipped", help="a shipped model's name: time it before and after instead")
    parser.add_argument("--before", default="5439810~1", help="the git revision timed as before (--shipped)")
    parser.add_argument("--states", type=int, default=6, help="eval-bank episodes recorded (--shipped)")
    parser.add_argument("--steps", type=int, default=4, help="steps per episode at most (--shipped)")
    parser.add_argument("--acting", action="append", default=[], metavar="'KEY=VALUE ...'",
                        help="with --shipped, also this tree with these planner overrides (repeatable)")
    args = parser.parse_args()
    if args.shipped:
        return shipped(args)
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
