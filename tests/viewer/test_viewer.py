import os
import subprocess
import sys
from collections import Counter

import pytest

from clothflat.cli import main
from clothflat.eval.evaluate import evaluate, write_result


def entity_rows(path) -> Counter:
    """Rows per entity path in a recording, read back with rerun's own reader."""
    import rerun.chunk as chunk

    rows: Counter = Counter()
    for c in chunk.RrdReader(str(path)).store().stream():
        rows[c.entity_path] += c.num_rows
    return rows


def verify(path) -> None:
    rerun = os.path.join(os.path.dirname(sys.executable), "rerun")
    run = subprocess.run([rerun, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr


def test_dataset_view_records_every_step(dataset, recipe, tmp_path):
    out = tmp_path / "ep.rrd"
    assert main(["view", "dataset", str(dataset), "--episode", "1", "--save", str(out)]) == 0
    rows = entity_rows(out)
    frames = recipe.steps + 1
    assert rows["/images/rgb"] == frames and rows["/images/depth"] == frames and rows["/images/mask"] == frames
    assert rows["/plots/nc"] == frames and rows["/plots/ni"] == frames and rows["/plots/reward"] == recipe.steps
    assert rows["/images/rgb/action"] == frames  # an arrow per action, cleared on the final frame
    assert rows["/info"] == 1
    verify(out)
    with pytest.raises(ValueError, match="episode 99"):
        from clothflat.viewer.views import view_dataset

        view_dataset(dataset, 99, tmp_path / "none.rrd")


def test_rollout_view_replays_the_recorded_actions(tmp_path):
    result = evaluate("corner-pull", episodes=2, steps=3, seed=0)
    path = write_result(result, tmp_path / "eval")["json"]
    from clothflat.viewer.views import replay_rollout

    replay = replay_rollout(result, 1)
    assert list(replay["nc"]) == result["episodes"][1]["nc"]  # the replay is the same rollout
    out = tmp_path / "rollout.rrd"
    assert main(["view", "rollout", str(path), "--episode", "1", "--save", str(out)]) == 0
    rows = entity_rows(out)
    assert rows["/images/rgb"] == 4 and rows["/plots/reward"] == 3
    verify(out)


def tiny_model(dataset, out, **io) -> str:
    """A planet_clothpick checkpoint trained 2 updates on the tiny dataset (rgb -> rgb + mask by default)."""
    from clothflat.training.flags import parse_train_flags
    from clothflat.training.train import train

    tiny = {"cnn_depth": 8, "embedding": 256, "deter": 32, "stoch": 8, "hidden": 32, "sequence_length": 4,
            "population": 200, "iterations": 3, "outputs": "rgb+mask", **io}
    train(parse_train_flags([f"--dataset.root={dataset}", f"--output_dir={out}", "--steps=2", "--batch_size=2",
                             "--policy.device=cpu", *(f"--policy.{k}={v}" for k, v in tiny.items())]),
          progress=False)
    return str(out / "checkpoints" / "last")


def test_model_view_shows_reconstructions_predictions_and_cem(dataset, recipe, tmp_path):
    out = tmp_path / "model.rrd"
    ckpt = tiny_model(dataset, tmp_path / "run")
    assert main(["view", "model", str(ckpt), "--dataset", str(dataset), "--episode", "0", "--save", str(out)]) == 0
    rows = entity_rows(out)
    frames = recipe.steps + 1
    for key in ("rgb", "mask"):
        assert rows[f"/model/{key}/truth"] == frames and rows[f"/model/{key}/posterior"] == frames
        assert rows[f"/model/{key}/prior"] == frames - 1  # open-loop predictions from the first state
    assert rows["/images/rgb/cem/candidates"] == 1 and rows["/images/rgb/cem/elites"] == 1
    verify(out)


def test_reconstruction_figure_has_a_row_per_model_and_predicts_before_it_sees(dataset, tmp_path, capsys):
    from PIL import Image

    from clothflat.viewer.figures import model_frames
    from clothflat.viewer.views import dataset_episode

    rgb = tiny_model(dataset, tmp_path / "rgb")
    depth = tiny_model(dataset, tmp_path / "depth", inputs="depth", outputs="depth")
    out = tmp_path / "figure.png"
    assert main(["view", "model", rgb, depth, "--dataset", str(dataset), "--frame", "2", "--figure", str(out),
                 "--labels", "rgb2rgb+mask", "d2d"]) == 0
    width, height = Image.open(out).size
    assert width > height > 300  # two rows of panels, wider than tall (7 panels in the rgb row)
    episode, _ = dataset_episode(dataset, 0)
    seen = model_frames(rgb, episode, 2)
    assert set(seen) == {"input", "rgb", "mask"} and seen["rgb"]["prior"].shape == (64, 64, 3)
    assert model_frames(depth, episode, 2)["depth"]["posterior"].shape == (64, 64)
    episode["rgb"] = episode["rgb"].copy()
    episode["rgb"][2] = 255 - episode["rgb"][2]  # frame 2 changed: its posterior moves, its prediction cannot
    changed = model_frames(rgb, episode, 2)
    assert abs(changed["rgb"]["posterior"] - seen["rgb"]["posterior"]).max() > 0  # 2 updates: it barely listens
    assert abs(changed["rgb"]["prior"] - seen["rgb"]["prior"]).max() == 0
    assert main(["view", "model", rgb, "--dataset", str(dataset), "--frame", "0", "--figure", str(out)]) == 2
    assert "--frame 0: a one-step prediction needs 1 <= frame" in capsys.readouterr().err
    assert main(["view", "model", rgb, "--dataset", str(dataset), "--figure", str(tmp_path / "f.jpg")]) == 2
    assert "ends in .png" in capsys.readouterr().err
    assert main(["view", "dataset", str(dataset), str(dataset), "--save", str(tmp_path / "d.rrd")]) == 2
    assert "view dataset takes one source, not 2" in capsys.readouterr().err


def logged(path, entity: str, component: str):
    """Every row's values of one component of `entity`, flattened, read back from the recording."""
    import numpy as np
    import rerun.chunk as chunk

    values = []
    for c in chunk.RrdReader(str(path)).store().stream():
        batch = c.to_record_batch()
        if c.entity_path == entity and component in batch.schema.names:
            column = batch.column(component)
            values.append(column.to_pylist() if not component.endswith(":buffer") else
                          np.asarray(column.flatten().flatten().to_numpy(zero_copy_only=False)))
    assert values, f"no {component} at {entity}"
    return values


def test_depth_view_shows_the_cloth_height_and_the_mask_its_classes(dataset, tmp_path):
    import numpy as np

    from clothflat.policies.planet_clothpick.world_model import TABLE_DEPTH
    from clothflat.viewer import recording

    assert recording.TABLE_DEPTH == TABLE_DEPTH  # heights as the world model reads depth
    out = tmp_path / "ep.rrd"
    assert main(["view", "dataset", str(dataset), "--episode", "0", "--save", str(out)]) == 0
    height = np.concatenate(logged(out, "/images/depth", "DepthImage:buffer")).view(np.float32)
    lo, hi = recording.HEIGHT_RANGE
    assert np.median(height) == pytest.approx(0.0, abs=1e-3)  # the table, at the bottom of the colour map
    assert 0.002 < height.max() < 0.06 and hi >= np.percentile(height, 99) > lo  # the cloth, within its range
    first = {k: logged(out, "/images/depth", f"DepthImage:{k}")[0][0] for k in ("depth_range", "colormap")}
    assert first["depth_range"] == [pytest.approx([lo, hi])] and first["colormap"] == [recording.HEIGHT_COLORMAP.value]
    mask = np.concatenate(logged(out, "/images/mask", "SegmentationImage:buffer"))
    assert set(np.unique(mask)) == {recording.TABLE, recording.CLOTH}
    context = logged(out, "/", "AnnotationContext:context")[0][0][0]
    assert {(c["class_id"], c["class_description"]["info"]["label"]) for c in context} == {(0, "table"), (1, "cloth")}


def test_a_fast_physics_rollout_replays_at_its_physics_and_a_changed_bank_is_refused(tmp_path):
    from clothflat.viewer.views import replay_rollout

    result = evaluate("corner-pull", episodes=2, steps=3, seed=0, physics="v2-fast")
    assert list(replay_rollout(result, 1)["nc"]) == result["episodes"][1]["nc"]  # at the fast preset, exactly
    other = {**result, "config": {**result["config"], "bank_hash": "0" * 64}}
    with pytest.raises(ValueError, match="the result was evaluated on 0000"):
        replay_rollout(other, 1)
    far = {**result, "episodes": [{**result["episodes"][1], "bank_index": 10**6}]}
    with pytest.raises(ValueError, match="bank index 1000000 is not in 'eval'"):
        replay_rollout(far, 0)


def test_view_refuses_bad_sources_and_outputs_before_any_work(dataset, tmp_path, capsys):
    info = dataset / "meta" / "info.json"
    before = info.read_bytes()
    assert main(["view", "dataset", str(dataset), "--save", str(info)]) == 2  # not over a dataset's file
    assert "ends in .rrd" in capsys.readouterr().err and info.read_bytes() == before
    assert main(["view", "dataset", str(dataset), "--save", str(tmp_path)]) == 2
    assert "a folder is there" in capsys.readouterr().err
    not_result = tmp_path / "not_result.json"
    not_result.write_text('{"summary": {}}')
    assert main(["view", "rollout", str(not_result), "--save", str(tmp_path / "r.rrd")]) == 2
    assert "not_result.json is not a result of `clothflat eval`" in capsys.readouterr().err
    assert main(["view", "model", "oracle", "--dataset", str(dataset), "--save", str(tmp_path / "m.rrd")]) == 2
    assert "'oracle' is not a planet_clothpick checkpoint: view model reads its world model" in capsys.readouterr().err
    for figure in ([], ["--figure", str(tmp_path / "f.png")]):  # the recording and the figure both need one
        assert main(["view", "model", "oracle", *figure]) == 2
        assert "view model needs --dataset DIR" in capsys.readouterr().err
    nested = tmp_path / "new" / "folder" / "ep.rrd"  # a missing folder is made
    assert main(["view", "dataset", str(dataset), "--save", str(nested)]) == 0 and nested.stat().st_size > 0


def test_view_without_save_on_a_machine_without_a_display_says_so(dataset, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", "dataset", str(dataset)]) == 2
    assert "no display to spawn the rerun viewer on: pass --save FILE.rrd" in capsys.readouterr().err


def test_crumple_view_shows_each_physics_side_by_side_with_its_close_pairs(tmp_path, capsys):
    out = tmp_path / "crumple.rrd"
    assert main(["view", "crumple", "6", "--task", "v1", "v2", "--save", str(out)]) == 0
    printed = capsys.readouterr().out
    v1, v2 = (int(printed.split(f"{name} ")[1].split(",")[0].split()[0]) for name in ("v1", "v2"))
    assert v1 > 10 and v2 == 0  # the same draws: v1's layers pass through each other, v2's stack
    rows = entity_rows(out)
    for name in ("v1", "v2"):
        assert all(rows[f"/crumple/{name}/{part}"] == 1 for part in ("rgb", "depth", "mask", "cloth"))
    assert rows["/info"] == 1
    verify(out)
    assert main(["view", "crumple", "three", "--save", str(tmp_path / "x.rrd")]) == 2
    assert "the source is the crumple's seed" in capsys.readouterr().err


def test_the_default_crumple_view_is_the_close_framing_beside_the_papers(tmp_path, capsys):
    out = tmp_path / "crumple.rrd"
    assert main(["view", "crumple", "6", "--save", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "v2 " in printed and "v3 " in printed  # one crumple, one physics, two cameras
    rows = entity_rows(out)
    assert all(rows[f"/crumple/{name}/rgb"] == 1 for name in ("v2", "v3"))
