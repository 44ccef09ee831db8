"""Data-parallel `clothflat train --nproc=2`: two ranks stay in sync and learn like one process at the
combined batch; the rendezvous store and gloo listen on loopback only (checked while the ranks live)."""

import json
import os
import subprocess
import sys

import time

import numpy as np
import psutil

from clothflat.data.cache import build_cache
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train
from tests.policies.test_planet_clothpick import _tiny_flags
from tests.test_cluster import _is_loopback


def _losses(out) -> tuple[list[dict], np.ndarray]:
    records = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    return records, np.array([r["loss"] for r in records if "loss" in r])


def test_two_ranks_train_in_sync_like_one_process_at_the_combined_batch(dataset, tmp_path):
    build_cache(dataset, progress=False)
    common = _tiny_flags(dataset, "--log_freq=1", "--steps=30", "--save_freq=30", "--policy.head=nc")
    clothflat = os.path.join(os.path.dirname(sys.executable), "clothflat")
    cmd = [clothflat, "train", "--nproc=2", *common, "--batch_size=2", f"--output_dir={tmp_path / 'ranks'}"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    listening = set()
    while proc.poll() is None:  # the rendezvous store and gloo's sockets, sampled while the ranks live
        family = {p.pid for p in psutil.Process(proc.pid).children(recursive=True)} | {proc.pid}
        try:
            listening |= {c.laddr.ip for c in psutil.net_connections(kind="inet")
                          if c.status == psutil.CONN_LISTEN and c.pid in family}
        except psutil.Error:
            pass
        time.sleep(0.2)
    _, err = proc.communicate()
    assert proc.returncode == 0, err[-3000:]
    assert listening and all(_is_loopback(ip) for ip in listening), listening
    records, two = _losses(tmp_path / "ranks")
    assert records[-1] == {"ranks": 2, "ranks_in_sync": True}
    assert all(r.get("ranks") == 2 for r in records if "loss" in r)
    train(parse_train_flags([*common, "--batch_size=4", f"--output_dir={tmp_path / 'one'}"]), progress=False)
    _, one = _losses(tmp_path / "one")
    assert len(two) == len(one) == 30
    # the same start, the same learning: the first losses agree, and both fall by a like amount
    assert abs(two[0] - one[0]) / one[0] < 0.15, (two[0], one[0])
    assert two[-10:].mean() < 0.8 * two[:5].mean() and one[-10:].mean() < 0.8 * one[:5].mean()
    assert abs(two[-10:].mean() - one[-10:].mean()) / one[-10:].mean() < 0.25, (two[-10:].mean(), one[-10:].mean())
    assert (tmp_path / "ranks" / "checkpoints" / "last" / "pretrained_model" / "model.safetensors").exists()
