"""What a job killed (or failing) mid-write leaves: the old file or the new one, never a half one, and no
debris a rerun trips on (found by benchmarks/bench_kill.py's kill points)."""

import json
import os
import shutil

import pytest

from clothflat.data.generate import generate
from clothflat.data.hub import dataset_digest, pull, push
from clothflat.data.lerobot_io import SHARDS
from clothflat.eval import evaluate as evaluation
from clothflat.jsonfiles import read_json, replacing, write_json
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

TINY = ["--policy.device=cpu", "--policy.cnn_depth=8", "--policy.embedding=256", "--policy.deter=32",
        "--policy.stoch=8", "--policy.hidden=32", "--policy.sequence_length=4", "--batch_size=2", "--save_freq=1"]


def test_a_failed_replacing_write_leaves_the_old_file_and_no_temporary(tmp_path):
    write_json(tmp_path / "a.json", {"v": 1})
    with pytest.raises(RuntimeError), replacing(tmp_path / "a.json") as tmp:
        tmp.write_text('{"v": ')  # half written, then the writer dies
        raise RuntimeError("killed")
    assert read_json(tmp_path / "a.json") == {"v": 1} and os.listdir(tmp_path) == ["a.json"]


def test_an_eval_write_stopped_midway_leaves_no_result_json(tmp_path, monkeypatch):
    result = evaluation.evaluate("no-op", episodes=2, steps=2)
    out = tmp_path / "eval"
    evaluation.write_result({**result, "label": "old"}, out)

    def killed(*args):
        raise KeyboardInterrupt("killed while plotting")

    monkeypatch.setattr(evaluation, "plot_results", killed)
    with pytest.raises(KeyboardInterrupt):
        evaluation.write_result(result, out)
    # result.json marks a finished evaluation: before the fix it was written first and stayed, beside an old plot
    assert sorted(os.listdir(out)) == ["nc_ni.png", "table.md"]
    monkeypatch.undo()
    evaluation.write_result(result, out)
    assert read_json(out / "result.json") == json.loads(json.dumps(result))
    assert (out / "table.md").read_text() == evaluation.result_table(result)


def test_a_resumed_generation_removes_the_shards_a_kill_left_after_the_merge(dataset, recipe, tmp_path):
    out = tmp_path / "killed"
    shutil.copytree(dataset, out, ignore=shutil.ignore_patterns(".cache"))
    (out / SHARDS / "shard-00002").mkdir(parents=True)  # killed while removing the merged shards
    (out / SHARDS / "shard-00002" / "x.parquet").write_text("partial")
    assert generate(recipe, out, resume=True, progress=False) == out
    assert not (out / SHARDS).exists() and dataset_digest(out) == dataset_digest(dataset)


def test_a_pull_rerun_after_a_kill_clears_its_staging_and_keeps_a_finished_pull(dataset, tmp_path):
    mirror = tmp_path / "mirror"
    push(dataset, "lab/unit", "v0.1.0", str(mirror))
    staging = tmp_path / ".pulled.pulling"  # a pull killed while downloading
    (staging / "data").mkdir(parents=True)
    (staging / "data" / "half.parquet").write_text("half")
    out = pull("lab/unit", "v0.1.0", tmp_path / "pulled", str(mirror))
    assert sorted(os.listdir(tmp_path)) == ["mirror", "pulled"] and dataset_digest(out) == dataset_digest(dataset)
    # killed after the move into place: the rerun finds the version there and keeps it
    assert pull("lab/unit", "v0.1.0", out, str(mirror)) == out and dataset_digest(out) == dataset_digest(dataset)
    (out / "extra.txt").write_text("mine")
    with pytest.raises(ValueError, match="is not empty"):
        pull("lab/unit", "v0.1.0", out, str(mirror))


def test_a_checkpoint_save_stopped_before_the_link_swap_leaves_last_on_the_previous_one(dataset, tmp_path,
                                                                                          monkeypatch):
    run = tmp_path / "run"
    flags = [f"--dataset.root={dataset}", f"--output_dir={run}", *TINY]
    train(parse_train_flags([*flags, "--steps=1"]), progress=False)
    last = run / "checkpoints" / "last"
    replace = os.replace

    def killed(src, dst):
        if os.path.basename(dst) == "last":
            raise KeyboardInterrupt("killed before the link swap")
        replace(src, dst)

    monkeypatch.setattr(os, "replace", killed)
    with pytest.raises(KeyboardInterrupt):
        train(parse_train_flags([*flags, "--steps=2", "--resume=true"]), progress=False)
    assert os.readlink(last) == "000001"  # before the fix `last` was unlinked first, then made anew
    monkeypatch.undo()
    (run / "checkpoints" / "000002.tmp" / "stale").mkdir(parents=True)  # a save killed midway
    train(parse_train_flags([*flags, "--steps=2", "--resume=true"]), progress=False)
    assert os.readlink(last) == "000002" and sorted(os.listdir(run / "checkpoints")) == ["000001", "000002", "last"]
