import multiprocessing as mp

import pytest
import torch

from clothflat.threads import THREAD_VARIABLES, core_share, cores, share_cores, worker_pool


def _threads_after(workers):
    share_cores(workers)
    return torch.get_num_threads()


def test_core_share_divides_the_cores():
    assert core_share(2, 2) == 1 and core_share(2, 16) == 8 and core_share(4, 2) == 1 and core_share(1, 3) == 3
    assert core_share(0, 4) == 4 and cores() >= 1


def test_a_worker_gets_its_share_unless_the_user_set_threads(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("MKL_NUM_THREADS", raising=False)
    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        assert pool.apply(_threads_after, (cores() + 1,)) == 1  # more workers than cores: one thread each
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert share_cores(1) is None  # the user's setting stands
    assert share_cores() is None  # outside a Ray task without a worker count: a no-op
    monkeypatch.delenv("OMP_NUM_THREADS")
    assert share_cores() is None


def test_worker_pool_shares_the_cores_and_reraises_a_workers_error(monkeypatch):
    for name in THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)  # the spawned workers inherit this environment
    with worker_pool(2) as pool:
        threads = [pool.apply(torch.get_num_threads) for _ in range(2)]
    assert threads == [core_share(2)] * 2
    with pytest.raises(ValueError, match="invalid literal"), worker_pool(2) as pool:
        pool.apply(int, ("not a number",))
