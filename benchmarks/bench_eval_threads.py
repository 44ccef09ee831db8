"""Benchmark `clothflat eval --workers N` with ClothMaskPick-MPC: seconds per episode when each worker
process keeps torch's default thread count (before) against its share of the cores (after,
clothflat.threads.share_cores), in one run. The policy is a randomly initialised small planet_clothpick
of a preset's size (policies/cpu-small.json: population 2000 x 30 iterations) saved with save_pretrained to a
temporary folder: the planner's cost does not depend on the weights. OMP_NUM_THREADS and MKL_NUM_THREADS are
removed for the run, since they would fix both rows' thread counts.

    python benchmarks/bench_eval_threads.py [--preset policies/cpu-small.json] [--workers 2] [--episodes 2] [--steps 3]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path
from unittest import mock

import torch

import clothflat.eval.evaluate as evaluate_module
from clothflat.eval.evaluate import evaluate
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.table import print_table
from clothflat.threads import THREAD_VARIABLES, core_share


def _default_threads(_workers: int) -> None:
    """A Pool initializer that leaves torch's default thread count (the behaviour before share_cores)."""


def _worker_threads(_=None) -> int:
    return torch.get_num_threads()


def run(policy: str, workers: int, episodes: int, steps: int, share: bool) -> tuple[float, int]:
    """Seconds per episode of one eval, and the torch threads a worker process had."""
    initializer = evaluate_module.share_cores if share else _default_threads
    with mp.get_context("spawn").Pool(1, initializer=initializer, initargs=(workers,)) as pool:
        threads = pool.apply(_worker_threads)
    with mock.patch.object(evaluate_module, "share_cores", initializer):
        began = time.perf_counter()
        evaluate(policy, episodes=episodes, steps=steps, workers=workers, overrides={"mask_source": "env"})
        seconds = time.perf_counter() - began
    return seconds / episodes, threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", default="policies/cpu-small.json", help="a train preset: its policy's size")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=2)
    parser.add_argument("--steps", type=int, default=3)
    args = parser.parse_args()
    for name in THREAD_VARIABLES:  # the benchmark compares thread counts: the environment must not fix them
        os.environ.pop(name, None)
    fields = {k: v for k, v in json.loads(Path(args.preset).read_text())["policy"].items() if k != "use_amp"}
    with tempfile.TemporaryDirectory() as tmp:
        torch.manual_seed(0)
        policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **fields))
        path = Path(tmp) / "policy"
        policy.save_pretrained(path)
        rows = []
        for label, share in (("torch default (before)", False), ("share of the cores (after)", True)):
            per_episode, threads = run(str(path), args.workers, args.episodes, args.steps, share)
            rows.append((label, threads, f"{per_episode:.1f}"))
    config = policy.config
    print(f"ClothMaskPick-MPC ({args.preset}'s size, random weights: population {config.population} x "
          f"{config.iterations} iterations), {args.workers} workers, {args.episodes} episodes of {args.steps} steps, "
          f"{os.cpu_count()} cores (share {core_share(args.workers)}):\n")
    print_table(["worker threads", "torch threads per worker", "wall s per episode"], rows)


if __name__ == "__main__":
    main()
