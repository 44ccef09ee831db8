"""Benchmark the shard merge: clothflat's byte-copying concatenation against LeRobot's aggregate_datasets
in the same run, by shard count and frames. One real shard of the `tiny` mixture (random and scripted
episodes, image storage) is generated once and copied to make 10, 100, ... shards (the merge does not care
that their contents repeat); LeRobot's merge is timed up to --lerobot-max shards (it slows with the data).

    python benchmarks/bench_merge.py [--shards 10 100 1000] [--episodes 5] [--steps 20] [--lerobot-max 100]
"""

from __future__ import annotations

import argparse
import copy
import shutil
import tempfile
import time
from pathlib import Path

from clothflat.data.concat import concat_shards
from clothflat.data.generate import build_shard
from clothflat.data.lerobot_io import quiet_library_progress
from clothflat.data.recipe import load_recipe, parse_recipe
from clothflat.table import print_table


def one_shard(root: Path, episodes: int, steps: int) -> Path:
    data = copy.deepcopy(load_recipe("tiny").to_dict())
    data.update(steps=steps, shard_episodes=episodes, test_episodes=0)
    return build_shard(parse_recipe(data), 0, root / "shard-source")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--shards", type=int, nargs="+", default=[10, 100, 1000])
    parser.add_argument("--episodes", type=int, default=5, help="episodes per shard")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--lerobot-max", type=int, default=100, help="time LeRobot's merge up to this many shards")
    args = parser.parse_args()
    from lerobot.datasets.aggregate import aggregate_datasets

    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        source = one_shard(root, args.episodes, args.steps)
        for count in args.shards:
            shards = []
            for k in range(count):
                shards.append(root / f"s{count}" / f"shard-{k:05d}")
                shutil.copytree(source, shards[-1])
            began = time.perf_counter()
            frames = concat_shards(shards, root / f"ours-{count}")
            ours = time.perf_counter() - began
            theirs = "-"
            if count <= args.lerobot_max:
                began = time.perf_counter()
                with quiet_library_progress():
                    aggregate_datasets(["bench/merge"] * count, "bench/merge", roots=shards,
                                       aggr_root=root / f"lerobot-{count}")
                theirs = time.perf_counter() - began
            rows.append((count, frames, f"{ours:.2f}", f"{frames / ours:.0f}",
                         "-" if theirs == "-" else f"{theirs:.2f}", "-" if theirs == "-" else f"{frames / theirs:.0f}"))
            shutil.rmtree(root / f"s{count}")
    print_table(["shards", "frames", "clothflat s", "clothflat frames/s", "LeRobot aggregate s",
                 "LeRobot frames/s"], rows)


if __name__ == "__main__":
    main()
