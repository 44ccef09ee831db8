import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from clothflat.cluster import init_ray
from clothflat.data.generate import generate
from clothflat.data.hub import dataset_digest
from clothflat.data.lerobot_io import SHARDS, read_episode_table


def test_stock_lerobot_loads_every_frame_with_the_final_observation(dataset, recipe):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    ds = LeRobotDataset("clothflat/unit", root=dataset, video_backend="pyav",
                        delta_timestamps={"action": [0.0, 0.5]})
    assert ds.num_episodes == 5 and len(ds) == 5 * (recipe.steps + 1)
    last = ds[recipe.steps]
    assert bool(last["observation.is_terminal"]) and float(last["action"][0].abs().sum()) == 0.0
    first = ds[0]
    assert first["observation.images.depth"].shape == (1, 64, 64)
    assert 900 < float(first["observation.images.depth"].min()) < 1000.5  # millimetres from the camera
    assert first["action"].shape == (2, 4) and not bool(first["action_is_pad"][1])
    info = json.loads((dataset / "meta" / "info.json").read_text())
    assert info["splits"] == {"train": "0:4", "test": "4:5"}


def test_metadata_records_versions_recipe_and_policies(dataset, recipe):
    meta = json.loads((dataset / "meta" / "clothflat.json").read_text())
    assert meta["version"] == "0.1.0" and meta["recipe_hash"] == recipe.content_hash()
    assert meta["lerobot_codebase_version"] == "v3.0" and meta["clothflat_version"]
    records = read_episode_table(dataset)
    plan = recipe.plan()
    assert [r["policy"] for r in records] == [s.policy for s in plan]
    assert [r["split"] for r in records] == [s.split for s in plan]
    flattened = [r for r in records if r["start"] == "flattened"]
    assert flattened and all(r["initial_nc"] >= 0.85 for r in flattened)
    assert "clothflat/unit v0.1.0" in (dataset / "README.md").read_text()
    assert not (dataset / SHARDS).exists()


def test_episode_rewards_follow_the_recorded_nc(dataset):
    import pyarrow.parquet as pq

    table = pq.read_table(next((dataset / "data").rglob("*.parquet")),
                          columns=["observation.nc", "next.reward", "observation.is_terminal", "episode_index"])
    nc = np.array(table.column("observation.nc").to_pylist()).ravel()
    reward = np.array(table.column("next.reward").to_pylist()).ravel()
    terminal = np.array(table.column("observation.is_terminal").to_pylist()).ravel()
    assert terminal.sum() == 5 and (reward[terminal] == 0).all()
    # where no penalty or bonus applies the paper's reward is the NC change to the next frame
    plain = ~terminal & (np.abs(reward) < 0.5)
    idx = np.flatnonzero(plain)
    assert len(idx) > 0 and np.allclose(reward[idx], nc[idx + 1] - nc[idx], atol=1e-6)


def test_a_non_empty_output_needs_resume(dataset, recipe, tmp_path):
    (tmp_path / "x").write_text("precious")
    with pytest.raises(ValueError, match="--resume"):
        generate(recipe, tmp_path, progress=False)
    assert (tmp_path / "x").read_text() == "precious"
    assert generate(recipe, dataset, progress=False) == dataset  # finished: nothing to redo
    plan = tmp_path / "damaged" / SHARDS / "plan.json"
    plan.parent.mkdir(parents=True)
    plan.write_text("{}")
    with pytest.raises(ValueError, match="plan.json is damaged"):
        generate(recipe, plan.parent.parent, resume=True, progress=False)
    assert plan.read_text() == "{}"  # left as it was
    with pytest.raises(ValueError, match="output folder .*x: a file is there; give a folder"):
        generate(recipe, tmp_path / "x", resume=True, progress=False)


def test_two_local_workers_give_the_same_bytes(dataset, recipe, tmp_path):
    out = generate(recipe, tmp_path / "two", workers=2, progress=False)
    assert dataset_digest(out) == dataset_digest(dataset)


@pytest.mark.xdist_group("ray")  # Ray clusters start one at a time (tests run in two workers)
def test_ray_backend_gives_the_same_bytes(dataset, recipe, tmp_path):
    import ray

    init_ray(num_cpus=2)
    try:
        out = generate(recipe, tmp_path / "ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert dataset_digest(out) == dataset_digest(dataset)


@pytest.mark.parametrize("kill_when", ["first-shard", "merging"])
def test_sigkill_then_resume_gives_the_uninterrupted_bytes(dataset, recipe_file, tmp_path, kill_when):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "clothflat.cli", "generate", str(recipe_file), "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ))
    marker = out / SHARDS / "shard-00000" if kill_when == "first-shard" else out / ".merge.tmp"
    deadline = time.time() + 240
    while not marker.exists() and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    resumed = subprocess.run([*cmd, "--resume"], capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert dataset_digest(out) == dataset_digest(dataset)


def test_video_storage_with_two_workers_loads_in_stock_lerobot(recipe, tmp_path):
    import dataclasses

    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    video = dataclasses.replace(recipe, storage="video")
    out = generate(video, tmp_path / "video", workers=2, progress=False)
    assert list((out / "videos").rglob("*.mp4"))
    ds = LeRobotDataset("clothflat/unit", root=out, video_backend="pyav")
    assert len(ds) == 5 * (recipe.steps + 1) and ds[0]["observation.images.rgb"].shape == (3, 64, 64)


def test_a_generate_run_prints_no_traceback_and_no_library_bars(recipe_file, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "CLOTHFLAT_VERBOSE"}
    run = subprocess.run([sys.executable, "-m", "clothflat.cli", "generate", str(recipe_file), "--out",
                          str(tmp_path / "ds"), "--workers", "2"], capture_output=True, text=True, timeout=600, env=env)
    output = run.stdout + run.stderr
    assert run.returncode == 0, output[-3000:]
    assert "Traceback" not in output and "torchcodec" not in output and "leaked semaphore" not in output
    assert "Map:" not in output and "Copy data and videos" not in output  # the libraries' per-shard bars
    assert "generating unit" in output and "wrote 5 episodes" in output  # our own bar and summary
