"""Benchmark world-model training: updates/s at the paper's size (batch 50 x sequence 50) and at the
cpu-small preset, fp32 and bf16 autocast, and the loader's time against the model's on a generated
dataset (decoded cache with a background thread vs stock LeRobotDataset per item, same batches).

    python benchmarks/bench_train.py --dataset DIR [--updates 3]

With --before REV, instead: the model's update of each variant preset (policies/<variant>-cpu.json: batch
16 x 11 and 32 sibling groups of 8, random images) before (the code of git revision REV, checked out in a
worktree under /tmp) and after (this tree), each in its own process (benchmarks/update_timer.py with that
tree's code) and taking turns, so that a shared machine slows them alike; the time is the process's CPU
time per update (on one thread: the update's time on a core of its own):

    OMP_NUM_THREADS=1 python benchmarks/bench_train.py --before HEAD~1 [--variants rgb2mask rgb2rgb d2d]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import FPS, IMAGE_FEATURE
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
from clothflat.table import print_table
from clothflat.training.train import make_policy
from revisions import worktree
from update_timer import random_batch, time_updates

TIMER = Path(__file__).with_name("update_timer.py")  # run against either tree's clothflat
PRESETS = {
    "paper (50 x 50)": ({}, 50, 50),
    "cpu-small": (json.loads(Path("policies/cpu-small.json").read_text())["policy"], 16, 11),
}


def before_after(args) -> None:
    """The model's update of each variant preset, before (revision args.before) and after (this tree)."""
    here = Path(__file__).resolve().parents[1]
    trees = {f"before ({args.before})": worktree(args.before), "after (this tree)": here}
    threads = os.environ.get("OMP_NUM_THREADS", "1")
    seconds = {(variant, tree): [] for variant in args.variants for tree in trees}
    for _ in range(args.repeats):
        for variant, tree in seconds:
            preset = here / "policies" / f"{variant}-cpu.json"
            out = subprocess.run([sys.executable, str(TIMER), str(preset), str(args.updates), threads],
                                 cwd=trees[tree], env={**os.environ, "PYTHONPATH": str(trees[tree])}, check=True,
                                 capture_output=True, text=True).stdout
            seconds[variant, tree] += json.loads(out.strip().splitlines()[-1])
    print(f"model update of the variant presets (batch 16 x 11, 32 sibling groups of 8, random images), "
          f"{args.updates} updates x {args.repeats} turns per row, {threads} thread(s), CPU time per update")
    rows = []
    for variant, tree in seconds:
        median = float(np.median(seconds[variant, tree]))
        before = float(np.median(seconds[variant, next(iter(trees))]))
        rows.append((variant, tree, f"{median * 1000:.0f}", f"{1 / median:.2f}", f"{before / median:.2f}x"))
    print_table(["variant", "code", "median ms / update", "updates / s", "speed-up vs before"], rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", help="a generated dataset (the loader's rows); not needed with --before")
    parser.add_argument("--updates", type=int, default=3, help="timed updates per row (after one warm-up)")
    parser.add_argument("--before", help="a git revision: time the variant presets' update before and after instead")
    parser.add_argument("--variants", nargs="+", default=["rgb2mask", "rgb2rgb", "d2d"],
                        help="the presets policies/<variant>-cpu.json timed with --before")
    parser.add_argument("--repeats", type=int, default=3, help="turns of before and after (--before)")
    parser.add_argument("--sizes", nargs="+", choices=list(PRESETS), default=list(PRESETS),
                        help="model sizes to time (default: both)")
    parser.add_argument("--precision", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"],
                        help="default both; bf16 autocast is emulated, and slow, on a CPU without native bf16")
    args = parser.parse_args()
    if args.updates < 1:
        parser.error(f"--updates {args.updates}: at least 1")
    if args.before:
        return before_after(args)
    if args.dataset is None:
        parser.error("--dataset is required (unless --before)")
    rows = []
    for name in args.sizes:
        fields, batch, length = PRESETS[name]
        for amp in [precision == "bf16" for precision in args.precision]:
            policy = make_policy(PlaNetClothPickConfig(**{**fields, "use_amp": amp, "sequence_length": length}), "cpu")
            s = float(np.mean(time_updates(policy, random_batch(batch, length), args.updates, amp)))
            rows.append((name, "bf16" if amp else "fp32", f"{1 / s:.3f} updates/s ({s:.2f} s each)"))
    fields, batch, length = PRESETS["cpu-small"]
    root = Path(args.dataset)
    cache = build_cache(root, progress=False)
    rng = np.random.default_rng(0)
    keys = ("rgb", "mask")
    t0 = time.perf_counter()
    for _ in range(20):
        cache_batch(cache, batch, length, rng, keys)
    ours = (time.perf_counter() - t0) / 20
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    window = [i / FPS for i in range(length)]
    meta = json.loads((root / "meta" / "clothflat.json").read_text())
    ds = LeRobotDataset(f"clothflat/{meta['name']}", root=root, video_backend="pyav",
                        delta_timestamps={IMAGE_FEATURE[k]: window for k in keys} | {"action": window})
    t0 = time.perf_counter()
    [ds[int(i)] for i in rng.integers(len(ds), size=batch)]
    naive = time.perf_counter() - t0
    policy = make_policy(PlaNetClothPickConfig(**{**fields, "sequence_length": length}), "cpu")
    amp = "bf16" in args.precision
    model = float(np.mean(time_updates(policy, cache_batch(cache, batch, length, rng, keys), args.updates, amp)))
    rows.append(("loader, cpu-small batch", "decoded cache", f"{ours * 1000:.1f} ms per batch"))
    rows.append(("loader, cpu-small batch", "stock LeRobotDataset per item", f"{naive * 1000:.0f} ms per batch"))
    rows.append(("model, cpu-small batch", f"{'bf16' if amp else 'fp32'} update", f"{model * 1000:.0f} ms per update"))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print_table(["measure", "variant", "value"], rows)


if __name__ == "__main__":
    main()
