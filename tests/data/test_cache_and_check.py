import json
import shutil

import pyarrow as pa
import pyarrow.parquet as pq

import numpy as np
import pytest

from clothflat.cli import main
from clothflat.data.cache import build_cache
from clothflat.data.check import check_dataset
from clothflat.data.hub import PublishError, push
from clothflat.data.lerobot_io import UnreadableDataset, open_local_dataset


def test_a_cache_names_the_content_it_was_decoded_from(dataset):
    from clothflat.data.hub import dataset_digest
    from clothflat.data.particles import vertex_cache_path

    cache = build_cache(dataset, progress=False)
    assert cache.digest == dataset_digest(dataset)[:16]  # so that the vertex cache needs no second hash
    assert vertex_cache_path(dataset, cache.digest) == vertex_cache_path(dataset)


def test_cache_matches_stock_lerobot_frames(dataset):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    cache = build_cache(dataset, progress=False)
    ds = LeRobotDataset("clothflat/unit", root=dataset, video_backend="pyav")
    assert len(cache) == len(ds)
    for i in (0, 5, len(ds) - 1):
        item = ds[i]
        rgb = (item["observation.images.rgb"].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        assert np.array_equal(cache.arrays["rgb"][i], rgb)
        assert np.allclose(cache.arrays["depth"][i][..., 0] * 1000, item["observation.images.depth"][0].numpy())
        assert np.allclose(cache.arrays["action"][i], item["action"].numpy())


def test_sequences_stay_inside_one_episode_and_pad_past_its_end(dataset):
    cache = build_cache(dataset, progress=False)
    batch = cache.sample(64, 6, np.random.default_rng(0))
    assert batch["rgb"].shape == (64, 6, 64, 64, 3)
    assert (batch["episode_index"] == batch["episode_index"][:, :1]).all()
    frames = batch["frame_index"]
    real = ~batch["is_pad"]
    assert (np.diff(frames, axis=1)[real[:, 1:]] == 1).all()
    assert batch["is_pad"][:, -2:].all() and not batch["is_pad"][:, :4].any()  # episodes hold 4 frames
    short = cache.sample(64, 2, np.random.default_rng(1))
    assert not short["is_pad"].any() and len(np.unique(short["frame_index"][:, 0])) == 3


def test_check_passes_a_good_dataset_and_flags_damage(dataset, tmp_path, capsys):
    report = check_dataset(dataset)
    assert report["problems"] == [] and report["frames"] == 20
    assert report["policy_fractions"] == {"corner-pull": 0.4, "random": 0.6}
    assert main(["dataset", "check", str(dataset)]) == 0
    assert "ok" in capsys.readouterr().out
    damaged = tmp_path / "damaged"
    shutil.copytree(dataset, damaged)
    info_path = damaged / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["total_frames"] = 19
    info_path.write_text(json.dumps(info))
    parquet = next((damaged / "data").rglob("*.parquet"))
    parquet.write_bytes(parquet.read_bytes()[:100])
    problems = check_dataset(damaged)["problems"]
    assert any("19 frames" in p for p in problems)
    assert any(parquet.name in p for p in problems)
    stock = [p for p in problems if "stock LeRobotDataset failed" in p]
    assert len(stock) == 1 and "dataset check" not in stock[0]  # the report is the check: no hint to run it
    with pytest.raises(UnreadableDataset, match=r"cannot be read .*`clothflat dataset check .*` names the damaged"):
        open_local_dataset(damaged, "unit")  # elsewhere the hint points at the check
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "check", str(damaged)])
    assert exit_info.value.code == 1 and "PROBLEM" in capsys.readouterr().out


def _copy_with_actions(dataset, out, change):
    """A copy of `dataset` whose data parquet's action column is change(actions)."""
    shutil.copytree(dataset, out)
    path = next((out / "data").rglob("*.parquet"))
    table = pq.read_table(path)
    actions = np.asarray(table.column("action").to_pylist(), dtype=np.float32)
    column = pa.array(change(actions).tolist(), type=table.schema.field("action").type)
    pq.write_table(table.set_column(table.schema.get_field_index("action"), "action", column), path)
    return out


def test_a_dataset_the_check_fails_is_not_published(dataset, tmp_path):
    def stretch(a):
        a[0, 0] = 1.7
        return a

    outside = _copy_with_actions(dataset, tmp_path / "outside", stretch)
    with pytest.raises(PublishError, match=r"episode 0, frame 0, action: \[1.7, .*\] outside \[-1, 1\]"):
        push(outside, "lab/unit", "v0.1.0", remote=str(tmp_path / "mirror"))
    assert not (tmp_path / "mirror").exists()  # nothing published


def test_a_dataset_missing_its_data_is_named_not_fetched_from_the_hub(dataset, tmp_path, capsys):
    no_data = tmp_path / "no_data"
    shutil.copytree(dataset, no_data)
    shutil.rmtree(no_data / "data")
    assert any("lacks data/*.parquet" in p for p in check_dataset(no_data)["problems"])
    with pytest.raises(FileNotFoundError, match=r"lacks data/\*\.parquet"):
        build_cache(no_data)
    with pytest.raises(PublishError, match="not published.*data"):
        push(no_data, "lab/unit", "v0.1.0", remote=str(tmp_path / "mirror"))
    (no_data / "meta" / "info.json").write_text("{ not json")
    assert main(["dataset", "check", str(no_data)]) == 2
    err = capsys.readouterr().err.strip()
    assert f"{no_data / 'meta' / 'info.json'} is not valid JSON" in err
    assert len(err.splitlines()) == 1
