"""Benchmark the data pipeline: generation episodes/s with 1 and 2 workers, bytes per frame for video
and image storage, and (batch x length) sequence loading from the decoded cache against a naive
per-item loader (stock LeRobotDataset with delta_timestamps) in the same run.

    python benchmarks/bench_data.py [--recipe tiny] [--episodes 12] [--batch 50] [--length 50]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from pathlib import Path

import numpy as np

from clothflat.data.cache import build_cache
from clothflat.data.generate import generate
from clothflat.data.lerobot_io import FPS, IMAGE_FEATURE
from clothflat.data.recipe import load_recipe
from clothflat.table import print_table


def shrink(recipe, episodes: int, storage: str):
    """The recipe's mixture scaled down to `episodes` episodes."""
    scale = episodes / recipe.episodes
    groups = tuple(dataclasses.replace(g, episodes=max(1, round(g.episodes * scale))) for g in recipe.groups)
    total = sum(g.episodes for g in groups)
    return dataclasses.replace(recipe, groups=groups, storage=storage, test_episodes=min(recipe.test_episodes, total - 1),
                               shard_episodes=max(1, total // 4))


def dataset_bytes(root: Path) -> int:
    return sum(p.stat().st_size for sub in ("data", "videos") for p in (root / sub).rglob("*") if p.is_file())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--recipe", default="tiny")
    parser.add_argument("--episodes", type=int, default=12)
    parser.add_argument("--batch", type=int, default=50)
    parser.add_argument("--length", type=int, default=50)
    parser.add_argument("--naive-batches", type=int, default=1)
    parser.add_argument("--cache-batches", type=int, default=20)
    args = parser.parse_args()
    base = load_recipe(args.recipe)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for workers in (1, 2):
            recipe = shrink(base, args.episodes, "image")
            t0 = time.perf_counter()
            root = generate(recipe, tmp / f"image-w{workers}", workers=workers, progress=False)
            rate = recipe.episodes / (time.perf_counter() - t0)
            rows.append(("generation, image storage", f"{workers} worker(s)", f"{rate:.3f} episodes/s"))
        frames = recipe.episodes * (recipe.steps + 1)
        video = generate(shrink(base, args.episodes, "video"), tmp / "video", workers=2, progress=False)
        for name, path in (("image (PNG/TIFF in parquet)", root), ("video (MP4, depth 12-bit)", video)):
            rows.append(("bytes per frame", name, f"{dataset_bytes(path) / frames:,.0f} B"))
        from lerobot.datasets.lerobot_dataset import LeRobotDataset

        keys = [IMAGE_FEATURE[k] for k in recipe.image_keys]
        window = [i / FPS for i in range(args.length)]
        ds = LeRobotDataset(f"clothflat/{recipe.name}", root=root, video_backend="pyav",
                            delta_timestamps={**{k: window for k in keys}, "action": window})
        rng = np.random.default_rng(0)
        t0 = time.perf_counter()
        for _ in range(args.naive_batches):
            [ds[int(i)] for i in rng.integers(len(ds), size=args.batch)]
        naive = args.naive_batches * args.batch * args.length / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        cache = build_cache(root, progress=False)
        build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        for _ in range(args.cache_batches):
            cache.sample(args.batch, args.length, rng)
        ours = args.cache_batches * args.batch * args.length / (time.perf_counter() - t0)
        label = f"batch {args.batch} x length {args.length}, {len(keys)} image keys"
        rows.append(("sequence loading", f"naive LeRobotDataset per item ({label})", f"{naive:,.0f} frames/s"))
        rows.append(("sequence loading", f"decoded cache ({label})", f"{ours:,.0f} frames/s"))
        rows.append(("sequence loading", "decoded cache, one-off build", f"{build_s:.1f} s for {len(cache)} frames"))
    print_table(["measure", "variant", "value"], rows)


if __name__ == "__main__":
    main()
