import json

import pytest

from clothflat.demo import SHIPPED_LABEL, run_demo


CHEAP = {"views": 2, "population": 100, "iterations": 3}  # the tiny variant plans cheaper (the real demo: each model's own settings)


def test_tiny_demo_runs_every_stage_then_reuses_them(recipe, tmp_path, capsys):
    results = run_demo(tmp_path, recipe=recipe, train_steps=4, per_tier=1, steps=2, workers=1, planner=CHEAP)
    labels = [r["label"] for r in results]
    assert labels == [SHIPPED_LABEL, "ClothMaskPick-MPC (cpu-tiny, just trained)", "MPC-CEM (cpu-tiny)", "oracle",
                      "random", "mask-random"]
    for r in results:
        assert r["summary"]["all"]["episodes"] == 5 and len(r["episodes"][0]["nc"]) == 3
    report = (tmp_path / "report.md").read_text()
    assert report.count("ClothMaskPick-MPC (cpu-tiny") == 6 and report.count("do nothing (initial NC)") == 6  # all + 5 tiers
    assert (tmp_path / "report.png").stat().st_size > 5000 and (tmp_path / "rollout.rrd").stat().st_size > 1000
    first = capsys.readouterr().out
    assert "reusing" not in first
    run_demo(tmp_path, recipe=recipe, train_steps=4, per_tier=1, steps=2, workers=1, planner=CHEAP)
    assert capsys.readouterr().out.count("reusing") == 8  # dataset, training, six evaluations
    saved = json.loads((tmp_path / "eval" / "MPC-CEM" / "result.json").read_text())
    assert saved["config"]["overrides"] == {**CHEAP, "mask_source": "none"}
    shipped = json.loads((tmp_path / "eval" / "shipped" / "result.json").read_text())
    assert shipped["config"]["overrides"] == CHEAP
    # other acting settings re-run the three world-model rows and reuse the rest
    run_demo(tmp_path, recipe=recipe, train_steps=4, per_tier=1, steps=2, workers=1, planner={**CHEAP, "views": 1})
    assert capsys.readouterr().out.count("reusing") == 5
    # an evaluation saved with other steps (or seed, or states) is re-run, not reused as this run's
    oracle = tmp_path / "eval" / "oracle" / "result.json"
    oracle.write_text(oracle.read_text().replace('"steps": 2', '"steps": 7', 1))
    run_demo(tmp_path, recipe=recipe, train_steps=4, per_tier=1, steps=2, workers=1, planner={**CHEAP, "views": 1})
    assert capsys.readouterr().out.count("reusing") == 7 and json.loads(oracle.read_text())["config"]["steps"] == 2


@pytest.mark.parametrize("change, message", [
    ({"seed": 1}, r"holds a training run with other settings \(seed=0 -> 1\)"),
    ({"planner": {**CHEAP, "stop_gain": 0.5}}, "stop_gain"),  # fine for the shipped model, not for cpu-tiny's head
    ({"train_steps": 0}, "train_steps=0: at least 1"),
])
def test_demo_refuses_before_any_work_what_its_stages_would_not_honour(change, message, recipe, tmp_path, monkeypatch):
    import clothflat.demo as demo

    (tmp_path / "train" / "checkpoints" / "last" / "pretrained_model").mkdir(parents=True)
    (tmp_path / "train" / "checkpoints" / "last" / "pretrained_model" / "train_config.json").write_text(
        json.dumps(demo.parse_train_flags([f"--config_path={demo.PRESET}", f"--dataset.root={tmp_path / 'dataset'}",
                                           f"--output_dir={tmp_path / 'train'}", "--policy.device=cpu", "--seed=0",
                                           "--steps=4"]).to_dict()))
    monkeypatch.setattr(demo, "generate", lambda *a, **k: pytest.fail("generated before refusing"))
    kwargs = {"recipe": recipe, "train_steps": 4, "per_tier": 1, "steps": 2, "workers": 1, "planner": CHEAP, **change}
    with pytest.raises(ValueError, match=message):
        run_demo(tmp_path, **kwargs)


def test_demo_refuses_an_out_holding_another_recipes_dataset(recipe, tmp_path, monkeypatch):
    import clothflat.demo as demo

    (tmp_path / "dataset" / "meta").mkdir(parents=True)
    (tmp_path / "dataset" / demo.CLOTHFLAT_META).write_text(json.dumps({"recipe_hash": "another"}))
    monkeypatch.setattr(demo, "generate", lambda *a, **k: pytest.fail("generated before refusing"))
    with pytest.raises(ValueError, match=f"holds a dataset of another recipe than '{recipe.name}'"):
        run_demo(tmp_path, recipe=recipe, train_steps=4, steps=2, workers=1, planner=CHEAP)


@pytest.mark.slow
def test_full_demo_within_budget(tmp_path):
    results = run_demo(tmp_path)
    by_label = {r["label"]: r["summary"]["all"] for r in results}
    assert by_label["oracle"]["nc@10"][0] > by_label["random"]["nc@10"][0]
