"""The world model's update, timed: random batches and a loop of updates, for benchmarks/bench_train.py.

It imports from clothflat only what every revision has (the config and `make_policy`), so bench_train's
before/after mode runs this file as a script against another tree's code (PYTHONPATH):

    python benchmarks/update_timer.py PRESET.json UPDATES THREADS     # prints the CPU seconds of each update
"""

from __future__ import annotations

import contextlib
import json
import sys
import time

import torch

from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
from clothflat.training.train import make_policy


def random_images(*shape: int, prefix: str = "observation.images.") -> dict:
    """Random rgb, depth and mask images of leading shape `shape` under the dataset's keys."""
    return {f"{prefix}rgb": torch.rand(*shape, 3, 64, 64), f"{prefix}depth": torch.rand(*shape, 1, 64, 64),
            f"{prefix}mask": (torch.rand(*shape, 1, 64, 64) > 0.5).float()}


def random_batch(batch: int, length: int, sibling_groups: int = 0, group_size: int = 8) -> dict:
    """A training batch of random sequences (batch x length), with `sibling_groups` random sibling groups."""
    out = {**random_images(batch, length), "action": torch.rand(batch, length, 4) * 2 - 1,
           "next.reward": torch.rand(batch, length), "observation.nc": torch.rand(batch, length)}
    if sibling_groups:
        g, k = sibling_groups, group_size
        out |= {**random_images(g, 1, prefix="siblings.observation.images."),
                "siblings.action": torch.rand(g, k, 4) * 2 - 1, "siblings.observation.nc": torch.rand(g, k),
                "siblings.next.mispick": torch.zeros(g, k, dtype=torch.bool), "siblings.root_nc": torch.rand(g)}
    return out


def time_updates(policy, batch: dict, updates: int, amp: bool = False, clock=time.perf_counter) -> list[float]:
    """The seconds (by `clock`) of each of `updates` Adam updates of `policy` on `batch`, after one warm-up."""
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-4)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if amp else contextlib.nullcontext()
    policy.train()
    seconds = []
    for _ in range(updates + 1):
        t0 = clock()
        with ctx:
            loss, _ = policy.forward(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        seconds.append(clock() - t0)
    return seconds[1:]


def main() -> None:
    preset, updates, threads = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    torch.set_num_threads(threads)
    torch.manual_seed(0)
    policy = make_policy(PlaNetClothPickConfig(**json.load(open(preset))["policy"]), "cpu")
    print(json.dumps(time_updates(policy, random_batch(16, 11, sibling_groups=32), updates,
                                  clock=time.process_time)))


if __name__ == "__main__":
    main()
