"""Benchmark world-model training: updates/s at the paper's size (batch 50 x sequence 50) and at the
cpu-small preset, fp32 and bf16 autocast, and the loader's time against the model's on a generated
dataset (decoded cache with a background thread vs stock LeRobotDataset per item, same batches).

    python benchmarks/bench_train.py --dataset DIR [--updates 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import time
from pathlib import Path

import numpy as np
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import FPS, IMAGE_FEATURE
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
from clothflat.table import print_table
from clothflat.training.train import make_policy

PRESETS = {
    "paper (50 x 50)": ({}, 50, 50),
    "cpu-small": (json.loads(Path("policies/cpu-small.json").read_text())["policy"], 16, 11),
}


def random_batch(batch: int, length: int) -> dict:
    return {IMAGE_FEATURE["rgb"]: torch.rand(batch, length, 3, 64, 64), "action": torch.rand(batch, length, 4) * 2 - 1,
            "next.reward": torch.rand(batch, length), "observation.nc": torch.rand(batch, length),
            IMAGE_FEATURE["mask"]: (torch.rand(batch, length, 1, 64, 64) > 0.5).float()}


def time_updates(policy, batch, updates: int, amp: bool) -> float:
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-4)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if amp else contextlib.nullcontext()
    policy.train()
    for i in range(updates + 1):
        if i == 1:
            t0 = time.perf_counter()
        with ctx:
            loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return (time.perf_counter() - t0) / updates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dataset", required=True)
    parser.add_argument("--updates", type=int, default=3, help="timed updates per row (after one warm-up)")
    parser.add_argument("--sizes", nargs="+", choices=list(PRESETS), default=list(PRESETS),
                        help="model sizes to time (default: both)")
    parser.add_argument("--precision", nargs="+", choices=("fp32", "bf16"), default=["fp32", "bf16"],
                        help="default both; bf16 autocast is emulated, and slow, on a CPU without native bf16")
    args = parser.parse_args()
    if args.updates < 1:
        parser.error(f"--updates {args.updates}: at least 1")
    rows = []
    for name in args.sizes:
        fields, batch, length = PRESETS[name]
        for amp in [precision == "bf16" for precision in args.precision]:
            policy = make_policy(PlaNetClothPickConfig(**{**fields, "use_amp": amp, "sequence_length": length}), "cpu")
            s = time_updates(policy, random_batch(batch, length), args.updates, amp)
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
    model = time_updates(policy, cache_batch(cache, batch, length, rng, keys), args.updates, amp)
    rows.append(("loader, cpu-small batch", "decoded cache", f"{ours * 1000:.1f} ms per batch"))
    rows.append(("loader, cpu-small batch", "stock LeRobotDataset per item", f"{naive * 1000:.0f} ms per batch"))
    rows.append(("model, cpu-small batch", f"{'bf16' if amp else 'fp32'} update", f"{model * 1000:.0f} ms per update"))
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    print_table(["measure", "variant", "value"], rows)


if __name__ == "__main__":
    main()
