"""scripts/ship_model.py: rows of an earlier card carried into a new card's tables, by bank and group."""

import importlib.util
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "ship_model.py"
CARD = """# pretrained:old

| | |
|---|---|
| training command | `clothflat train ...` |

## Results: eval bank

### tier 0

| policy | eps | NC0 |
|---|---|---|
| old model | 20 | 0.97 |
| reference A | 20 | 0.97 |
| do nothing (initial NC) | 20 | 0.97 |

### all

| policy | eps | NC0 |
|---|---|---|
| old model | 100 | 0.60 |
| reference A | 100 | 0.60 |
| do nothing (initial NC) | 100 | 0.60 |

## Results: held-out bank

### all

| policy | eps | NC0 |
|---|---|---|
| old model | 100 | 0.61 |
"""


def _ship_model():
    spec = importlib.util.spec_from_file_location("ship_model", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_earlier_rows_are_kept_by_bank_and_group_and_marked():
    rows = _ship_model().earlier_rows(CARD, ["old model"])
    assert rows == {("eval bank", "tier 0"): ["| old model (earlier card) | 20 | 0.97 |"],
                    ("eval bank", "all"): ["| old model (earlier card) | 100 | 0.60 |"],
                    ("held-out bank", "all"): ["| old model (earlier card) | 100 | 0.61 |"]}
    both = _ship_model().earlier_rows(CARD, ["old model", "reference"])
    assert len(both[("eval bank", "all")]) == 2 and len(both[("held-out bank", "all")]) == 1


def test_a_label_the_earlier_card_lacks_is_refused_by_name():
    with pytest.raises(SystemExit, match="'reference B'"):
        _ship_model().earlier_rows(CARD, ["old model", "reference B"])


def test_kept_rows_go_before_the_do_nothing_row():
    table = "| policy | eps |\n|---|---|\n| new model | 100 |\n| do nothing (initial NC) | 100 |"
    lines = _ship_model().with_kept_rows(table, ["| old model (earlier card) | 100 |"])
    assert [line.split(" | ")[0] for line in lines[2:]] == ["| new model", "| old model (earlier card)", "| do nothing (initial NC)"]
    assert _ship_model().with_kept_rows("| policy |\n|---|\n| a |", ["| b |"])[-1] == "| b |"


def test_kept_rows_of_a_bank_the_new_results_lack_are_refused_by_name():
    rows = _ship_model().earlier_rows(CARD, ["old model"])
    new = {"eval bank": [{"summary": {"tier 0": {}, "all": {}}}]}  # no held-out bank
    with pytest.raises(SystemExit, match="held-out bank"):
        _ship_model().refuse_unplaced(rows, new)
    _ship_model().refuse_unplaced(rows, {**new, "held-out bank": [{"summary": {"all": {}}}]})


def test_half_precision_halves_the_weights_and_loads_back_rounded(tmp_path):
    import torch
    from safetensors.torch import load_file, save_file

    weights = tmp_path / "model.safetensors"
    original = {"w": torch.randn(64, 64), "steps": torch.arange(3)}
    save_file(original, weights)
    before = weights.stat().st_size
    _ship_model().half_precision(weights)
    half = load_file(weights)
    assert half["w"].dtype == torch.float16 and half["steps"].dtype == torch.int64
    assert torch.equal(half["w"].float(), original["w"].half().float()) and torch.equal(half["steps"], original["steps"])
    assert weights.stat().st_size < 0.6 * before
    model = torch.nn.Linear(64, 64, bias=False)
    model.load_state_dict({"weight": half["w"]})  # a float32 module takes the float16 tensor, cast
    assert model.weight.dtype == torch.float32 and torch.equal(model.weight, half["w"].float())


def test_shipping_checks_everything_before_it_replaces_a_model(dataset, tmp_path, monkeypatch):
    import json
    import re
    import shutil
    import sys

    from clothflat.policies.pretrained import resolve_pretrained

    module = _ship_model()
    shipped = tmp_path / "pretrained"
    (shipped / "old").mkdir(parents=True)
    (shipped / "old" / "README.md").write_text("the old card")
    monkeypatch.setattr(module, "SHIPPED_DIR", shipped)
    checkpoint = tmp_path / "checkpoint"
    shutil.copytree(resolve_pretrained("pretrained:cpu-small"), checkpoint)
    (checkpoint / "train_config.json").write_text('{"seed": 3}')

    def ship(*args):
        monkeypatch.setattr(sys, "argv", ["ship_model.py", *args])
        module.main()

    rest = ["--dataset", str(dataset), "--command", "clothflat train ..."]
    for name in (".", "..", "Bad/Name"):  # "." once removed every shipped model
        with pytest.raises(SystemExit, match=f"NAME {re.escape(repr(name))}"):
            ship(str(checkpoint), name, *rest)
    with pytest.raises(FileNotFoundError, match="clothflat.json is missing"):
        ship(str(checkpoint), "old", "--dataset", str(tmp_path / "no-data"), *rest[2:])
    for word, message in (("population=-5", "population=-5"), ("deter=8", "it shapes or trains the model")):
        with pytest.raises(ValueError, match=message):
            ship(str(checkpoint), "old", *rest, "--planner", word)
    with pytest.raises(SystemExit, match="expected BANK=A.json"):
        ship(str(checkpoint), "old", *rest, "--results", "a.json")
    assert (shipped / "old" / "README.md").read_text() == "the old card"  # every refusal left it as it was
    ship(str(checkpoint), "old", *rest, "--planner", "mask_source=none", "views=2")  # words as eval takes them
    config = json.loads((shipped / "old" / "config.json").read_text())
    assert (config["mask_source"], config["views"]) == ("none", 2)
    card = (shipped / "old" / "README.md").read_text()
    assert "| seed | 3 |" in card and 'mask_source="none", ' in card and "views=2, " in card  # every acting setting
    assert sorted(p.name for p in shipped.iterdir()) == ["old"]  # nothing staged is left beside it


def test_card_only_rewrites_notes_and_tables_and_keeps_the_shipped_rows(tmp_path, monkeypatch):
    import gzip
    import json
    import shutil
    import sys

    from clothflat.policies.pretrained import resolve_pretrained

    module = _ship_model()
    shipped = tmp_path / "pretrained"
    shutil.copytree(resolve_pretrained("pretrained:cpu-small"), shipped / "cpu-small")
    monkeypatch.setattr(module, "SHIPPED_DIR", shipped)
    head = (shipped / "cpu-small" / "README.md").read_text().split("| weights |")[0]
    from clothflat.eval.report import summarise

    episode = {"tier": 2, "nc": [0.4, 0.5, 0.9], "ni": [0.0, 0.17, 0.83], "success": [False, False, True],
               "mispick": [False, False], "seconds": [0.2, 0.3]}
    result = {"label": "model A", "config": {"steps": 2}, "summary": summarise([episode]), "episodes": [episode]}
    path = tmp_path / "a.json.gz"
    path.write_bytes(gzip.compress(json.dumps(result).encode()))

    def recard(folder, *args):
        monkeypatch.setattr(sys, "argv", ["ship_model.py", str(folder), "cpu-small", "--card-only", *args])
        module.main()

    with pytest.raises(SystemExit, match="not the shipped folder of 'cpu-small'"):
        recard(tmp_path, "--results", f"eval bank={path}")
    recard(shipped / "cpu-small", "--results", f"eval bank={path}", "--notes", "measured after shipping")
    card = (shipped / "cpu-small" / "README.md").read_text()
    assert card.startswith(head)  # data, command, seed and acting settings as shipped
    assert card.count("## Results: eval bank") == 1 and "| model A |" in card
    assert "measured after shipping" in card and "Load: `PlaNetClothPickPolicy" in card
    recard(shipped / "cpu-small", "--results", f"held-out bank={path}")  # a second call replaces, never appends
    card = (shipped / "cpu-small" / "README.md").read_text()
    assert "## Results: eval bank" not in card and card.count("## Results: held-out bank") == 1
    assert "measured after shipping" not in card


def test_the_card_names_the_policy_type_and_its_acting_settings():
    from clothflat.policies import PlaNetClothPickConfig, TransporterConfig

    module = _ship_model()
    assert set(module.DESCRIPTIONS) == {"planet_clothpick", "transporter"}
    text = module.acting_text(TransporterConfig(device="cpu", stop_nc=0.95))
    assert text == "mask_pick=true, stop_nc=0.95, stop_mask_scale=433.0"
    assert "view_screen=0" in module.acting_text(PlaNetClothPickConfig(device="cpu"))
