"""Damaged datasets: `dataset check` names each problem by file, episode, frame and key and exits 1, and
training names the same place when it meets the bad frame."""

import dataclasses
import io
import json
import re
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from PIL import Image

from clothflat.cli import main
from clothflat.data.cache import build_cache
from clothflat.data.check import check_dataset
from clothflat.data.generate import generate

DATA = "data/chunk-000/file-000.parquet"  # the unit dataset's one data file: row 4 * episode + frame
EPISODES = "meta/episodes/chunk-000/file-000.parquet"
TINY_TRAIN = ["--steps=1", "--batch_size=2", "--policy.device=cpu", "--policy.cnn_depth=8", "--policy.embedding=256",
              "--policy.deter=32", "--policy.stoch=8", "--policy.hidden=32", "--policy.sequence_length=4"]


def _rewrite(path, key, change, type=None):
    """Replace column `key` of the parquet file at `path` by change(its values as Python lists)."""
    table = pq.read_table(path)
    column = pa.array(change(table.column(key).to_pylist()), type=type or table.schema.field(key).type)
    index = table.schema.get_field_index(key)
    pq.write_table(table.set_column(index, pa.field(key, column.type), column) if index >= 0
                   else table.append_column(key, column), path)


def _copy(dataset, out, key=None, change=None, type=None):
    """A copy of `dataset`, with column `key` of its data file changed by `change` if given."""
    shutil.copytree(dataset, out)
    if key:
        _rewrite(out / DATA, key, change, type)
    return out


def _at(row, edit, field=None):
    """A change of column values that edits one row's value (or its `field`, for image structs)."""
    def change(values):
        if field:
            values[row][field] = edit(values[row][field])
        else:
            values[row] = edit(values[row])
        return values
    return change


def _png(height, width, mode):
    out = io.BytesIO()
    Image.new(mode, (width, height)).save(out, format="PNG")
    return out.getvalue()


def _problems(root):
    return "\n".join(check_dataset(root)["problems"])


def test_zeroed_or_truncated_image_bytes_are_named_by_check_and_by_training(dataset, tmp_path, capsys):
    zeroed = _copy(dataset, tmp_path / "zeroed", "observation.images.rgb", _at(6, lambda b: bytes(len(b)), "bytes"))
    _rewrite(zeroed / DATA, "observation.images.depth", _at(12, lambda b: b[:500], "bytes"))
    problems = _problems(zeroed)
    assert re.search(rf"{DATA}: episode 1, frame 2, observation.images.rgb: \d+ bytes that are no image", problems)
    assert f"{DATA}: episode 3, frame 0, observation.images.depth: image does not decode (OSError: image file " \
           "is truncated" in problems
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "check", str(zeroed)])
    out = capsys.readouterr().out
    assert exit_info.value.code == 1 and f"PROBLEM: {DATA}: episode 1, frame 2, observation.images.rgb" in out
    assert main(["train", f"--dataset.root={zeroed}", f"--output_dir={tmp_path / 'run'}", *TINY_TRAIN]) == 2
    err = capsys.readouterr().err
    assert f"clothflat: error: dataset {zeroed}: {DATA}: episode 1, frame 2, observation.images.rgb: " in err
    assert f"`clothflat dataset check {zeroed}` lists every problem" in err


def test_an_image_of_the_wrong_size_or_channels_is_named(dataset, tmp_path):
    wrong = _copy(dataset, tmp_path / "wrong", "observation.images.mask", _at(9, lambda _: _png(32, 32, "RGB"), "bytes"))
    _rewrite(wrong / DATA, "observation.images.rgb", _at(10, lambda _: _png(64, 64, "L"), "bytes"))
    problems = _problems(wrong)
    assert f"{DATA}: episode 2, frame 1, observation.images.mask: a 32x32x3 image, its feature's shape is 64x64x3" \
        in problems
    assert f"{DATA}: episode 2, frame 2, observation.images.rgb: a 64x64x1 image, its feature's shape is 64x64x3" \
        in problems
    with pytest.raises(ValueError, match=f"{DATA}: episode 2, frame 1, observation.images.mask: a 32x32x3 image"):
        build_cache(wrong)


def test_non_finite_or_out_of_range_values_are_named_by_feature(dataset, tmp_path):
    bad = _copy(dataset, tmp_path / "bad", "action", _at(3, lambda _: [0.0, float("nan"), 0.0, 0.0]))
    _rewrite(bad / DATA, "observation.nc", _at(5, lambda _: 1.5))
    _rewrite(bad / DATA, "next.reward", _at(7, lambda _: float("inf")))
    problems = _problems(bad)
    assert f"{DATA}: episode 0, frame 3, action: [0, nan, 0, 0] is not finite" in problems
    assert f"{DATA}: episode 1, frame 1, observation.nc: [1.5] outside [0, 1]" in problems
    assert f"{DATA}: episode 1, frame 3, next.reward: [inf] is not finite" in problems
    with pytest.raises(ValueError, match=rf"{DATA}: episode 0, frame 3, action: \[0, nan"):
        build_cache(bad)
    stretched = _copy(dataset, tmp_path / "stretched", "action", _at(0, lambda _: [1.7, 0.0, 0.0, -1.0]))
    assert f"{DATA}: episode 0, frame 0, action: [1.7, 0, 0, -1] outside [-1, 1]" in _problems(stretched)


def test_columns_are_checked_by_their_feature_in_info_json(dataset, tmp_path):
    short = _copy(dataset, tmp_path / "short", "action", _at(2, lambda _: [0.0, 0.0, 0.0]), type=pa.list_(pa.float32()))
    _rewrite(short / DATA, "next.done", lambda v: [int(x) for x in v], type=pa.int64())
    _rewrite(short / DATA, "next.stop", lambda v: [0] * 20, type=pa.int64())  # a column new to the features
    info_path = short / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["features"]["next.stop"] = {"dtype": "bool", "shape": [1], "names": None}
    info["features"]["next.extra"] = {"dtype": "float32", "shape": [1], "names": None}
    info_path.write_text(json.dumps(info))
    problems = _problems(short)
    assert f"{DATA}: episode 0, frame 2, action: 3 values, its feature's shape is (4,)" in problems
    assert f"{DATA}: next.done is stored as int64, its feature's dtype is bool" in problems
    assert f"{DATA}: next.stop is stored as int64, its feature's dtype is bool" in problems
    assert f"{DATA}: no column next.extra" in problems


def test_a_missing_or_truncated_data_file_is_named(dataset, tmp_path):
    truncated = _copy(dataset, tmp_path / "truncated")
    (truncated / DATA).write_bytes((truncated / DATA).read_bytes()[:5000])
    problems = _problems(truncated)
    assert f"{DATA}: cannot be read (" in problems and "data/: 0 readable frames, meta/info.json says 20" in problems
    missing = _copy(dataset, tmp_path / "missing")
    (missing / DATA).unlink()
    assert f"{DATA}: missing (meta/episodes stores episodes 0-4 there)" in _problems(missing)


def test_metadata_that_disagrees_with_the_data_is_named(dataset, tmp_path):
    off = _copy(dataset, tmp_path / "off")
    info_path = off / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    info["total_episodes"] = 6
    info_path.write_text(json.dumps(info))
    _rewrite(off / EPISODES, "length", _at(2, lambda _: 5))
    table = pq.read_table(off / DATA)
    pq.write_table(table.filter(pc.not_equal(table.column("episode_index"), 4)), off / DATA)
    problems = _problems(off)
    assert "meta/info.json: total_episodes 6, meta/episodes lists 5 episodes" in problems
    assert "meta/info.json: total_frames 20, meta/episodes' lengths sum to 21" in problems
    assert f"{DATA}: episode 2 has 4 frames, meta/episodes says 5" in problems
    assert f"{DATA}: episode 4 has 0 frames, meta/episodes says 4" in problems
    assert "data/: 16 readable frames, meta/info.json says 20" in problems


@pytest.fixture(scope="module")
def video_dataset(recipe, tmp_path_factory):
    return generate(dataclasses.replace(recipe, storage="video"), tmp_path_factory.mktemp("video") / "unit",
                    progress=False)


def test_a_damaged_or_missing_video_file_is_named_by_check_and_by_training(video_dataset, tmp_path):
    assert check_dataset(video_dataset)["problems"] == []
    damaged = _copy(video_dataset, tmp_path / "damaged")
    rgb = "videos/observation.images.rgb/chunk-000/file-001.mp4"
    (damaged / rgb).write_bytes((damaged / rgb).read_bytes()[:1000])
    problems = _problems(damaged)
    assert f"{rgb}: decoding stops after" in problems
    assert f"{rgb}: episode 2, frame 0, observation.images.rgb: not in the video" in problems
    with pytest.raises(ValueError, match=f"dataset {damaged}: {rgb}: decoding stops after"):
        build_cache(damaged)
    (damaged / "videos/observation.images.depth/chunk-000/file-002.mp4").unlink()
    assert "videos/observation.images.depth/chunk-000/file-002.mp4: missing (meta/episodes stores episodes 4 " \
           "there)" in _problems(damaged)
