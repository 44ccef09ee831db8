"""Torch threads in worker processes: each of N workers gets its share of the cores, not torch's default.

A spawned worker starts torch with one intra-op thread per core, so N workers on a machine run N times as
many compute threads as it has cores (on 2 cores, 2 eval workers of ClothMaskPick-MPC took 20 s per episode
with torch's default against 7 s with one thread each: benchmarks/bench_eval_threads.py). Worker processes call `share_cores` first: as a multiprocessing Pool's initializer
(`initializer=share_cores, initargs=(workers,)`) or, in a Ray task, with no argument (the task's CPUs).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager

import torch

# set by the user (or by Ray, to a task's CPUs): torch reads them itself, so they are left as they are
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS")


def cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS reports one, else os.cpu_count())."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def core_share(workers: int, available: int | None = None) -> int:
    """Threads per worker: the cores divided among `workers`, at least 1."""
    return max(1, (available or cores()) // max(1, int(workers)))


def user_set_threads() -> bool:
    """Whether the environment fixes torch's thread count (OMP_NUM_THREADS or MKL_NUM_THREADS)."""
    return any(os.environ.get(name) for name in THREAD_VARIABLES)


def _ray_task_cpus() -> int | None:
    """The CPUs Ray assigned to the current task, or None outside a Ray worker."""
    ray = sys.modules.get("ray")  # a Ray worker has imported ray; elsewhere this stays a no-op
    if ray is None or not ray.is_initialized():
        return None
    try:
        context = ray.get_runtime_context()
        if context.worker.mode != ray.WORKER_MODE:
            return None
        return max(1, int(context.get_assigned_resources().get("CPU", 1)))
    except Exception:
        return None


def share_cores(workers: int | None = None) -> int | None:
    """In a worker process: set torch's intra-op threads to this worker's share of the cores
    (cores() // workers, at least 1; in a Ray task without `workers`, the task's CPUs) unless
    OMP_NUM_THREADS or MKL_NUM_THREADS is set. Returns the count it set, or None when it left torch alone."""
    if user_set_threads():
        return None
    threads = core_share(workers) if workers is not None else _ray_task_cpus()
    if threads is None:
        return None
    torch.set_num_threads(threads)
    return threads


@contextmanager
def worker_pool(workers: int) -> Iterator:
    """A spawned multiprocessing Pool of `workers` processes, each given its share of the cores
    (`share_cores`). Closed and joined when the block ends normally, so every worker exits through its own
    clean-up (a terminated worker leaves its locks, e.g. tqdm's, to the "leaked semaphore" warning at exit);
    terminated on an error."""
    pool = mp.get_context("spawn").Pool(workers, initializer=share_cores, initargs=(workers,))
    try:
        yield pool
        pool.close()
    except BaseException:
        pool.terminate()
        raise
    finally:
        pool.join()
