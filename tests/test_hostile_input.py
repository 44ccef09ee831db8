"""Untrusted input cannot run code or escape its folder: a hostile mirror manifest, a mirror holding links or
files of another size, a model folder holding a pickle, a recipe with a Python tag."""

import hashlib
import json
import pickle
import re
import shutil
from pathlib import Path

import pytest

from clothflat.cli import main
from clothflat.data.hub import PublishError, pull
from clothflat.data.recipe import RecipeError, load_recipe
from clothflat.eval.runner import make_actor
from clothflat.policies import PlaNetClothPickPolicy
from clothflat.policies.pretrained import check_model_folder, resolve_pretrained, shipped_models

VERSION = "lab/unit/v0.1.0"


def _entry(data: bytes) -> dict:
    return {"sha256": hashlib.sha256(data).hexdigest(), "size": len(data)}


def _mirror(tmp_path: Path, listed: dict) -> Path:
    """A directory mirror whose lab/unit v0.1.0 has `listed` as its manifest's files and a good data file."""
    top = tmp_path / "mirror" / VERSION
    (top / "data").mkdir(parents=True)
    (top / "data" / "file.parquet").write_bytes(b"rows")
    (top / "manifest.json").write_text(json.dumps({"files": {"data/file.parquet": _entry(b"rows"), **listed}}))
    return tmp_path / "mirror"


def _left_behind(tmp_path: Path) -> list[str]:
    """What a pull left in `tmp_path` and beside it, besides the mirror and the files the test made."""
    return sorted(p.name for p in tmp_path.iterdir() if p.name not in ("mirror", "secret.txt")) + \
        sorted(p.name for p in tmp_path.parent.iterdir() if p.name.startswith("escape"))


@pytest.mark.parametrize("path", ["../escape.txt", "data/../../escape.txt", "/tmp/escape.txt", "data//x",
                                  ".hidden", "data/./x", "data/x y", ""])
def test_a_manifest_path_outside_the_version_folder_is_refused_before_anything_is_written(tmp_path, path):
    mirror = _mirror(tmp_path, {path: _entry(b"payload")})
    (tmp_path / "mirror" / "lab" / "unit" / "escape.txt").write_bytes(b"payload")  # where `..` would reach
    with pytest.raises(PublishError, match=re.escape(f"lists {path!r}: not a relative path of plain names")):
        pull("lab/unit", "v0.1.0", tmp_path / "out", remote=str(mirror))
    assert _left_behind(tmp_path) == []


@pytest.mark.parametrize("entry", [{"sha256": "abc", "size": 4}, {"sha256": "0" * 64, "size": -1},
                                   {"sha256": "0" * 64, "size": True}, "data", None])
def test_a_manifest_entry_without_a_sha256_and_a_size_is_refused(tmp_path, entry):
    mirror = _mirror(tmp_path, {"meta/info.json": entry})
    with pytest.raises(PublishError, match="'meta/info.json' has .*, not a sha256 and a size"):
        pull("lab/unit", "v0.1.0", tmp_path / "out", remote=str(mirror))
    assert _left_behind(tmp_path) == []


def test_a_link_on_the_mirror_is_refused_and_nothing_is_left(tmp_path, capsys):
    secret = tmp_path / "secret.txt"
    secret.write_bytes(b"private")
    mirror = _mirror(tmp_path, {"meta/info.json": _entry(b"private")})
    (mirror / VERSION / "meta").mkdir()
    (mirror / VERSION / "meta" / "info.json").symlink_to(secret)
    assert main(["dataset", "pull", "lab/unit", "--version", "v0.1.0", "--out", str(tmp_path / "out"),
                 "--remote", str(mirror)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"clothflat: error: meta/info.json on mirror {mirror / VERSION} is a link; refused"
    assert _left_behind(tmp_path) == []
    (mirror / VERSION / "meta" / "info.json").unlink()
    (mirror / VERSION / "meta").rmdir()
    (mirror / VERSION / "meta").symlink_to(tmp_path, target_is_directory=True)  # a linked folder
    secret.rename(tmp_path / "info.json")
    with pytest.raises(PublishError, match="meta/info.json on mirror .* is a link"):
        pull("lab/unit", "v0.1.0", tmp_path / "out", remote=str(mirror))


def test_a_mirror_file_of_another_size_is_refused_before_it_is_copied(tmp_path):
    mirror = _mirror(tmp_path, {"meta/info.json": _entry(b"{}")})
    (mirror / VERSION / "meta").mkdir()
    (mirror / VERSION / "meta" / "info.json").write_bytes(b"{" + b" " * 10_000 + b"}")
    with pytest.raises(PublishError, match="meta/info.json on mirror .* is 10002 bytes, its manifest says 2"):
        pull("lab/unit", "v0.1.0", tmp_path / "out", remote=str(mirror))
    assert _left_behind(tmp_path) == []


class _RunsCode:
    """Unpickling this writes `marker`: what loading a hostile pickle could do."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return Path.write_text, (self.marker, "ran")


@pytest.fixture()
def shipped_model() -> Path:
    if not shipped_models():
        pytest.skip("no shipped model")
    return resolve_pretrained(f"pretrained:{shipped_models()[0]}")


@pytest.mark.parametrize("pickle_name, keep_safetensors", [("pytorch_model.bin", False), ("model.pt", True)])
def test_a_model_folder_holding_a_pickle_is_refused_by_name(shipped_model, tmp_path, pickle_name, keep_safetensors):
    folder = tmp_path / "model"
    shutil.copytree(shipped_model, folder)
    if not keep_safetensors:
        (folder / "model.safetensors").unlink()
    marker = tmp_path / "ran.txt"
    (folder / pickle_name).write_bytes(pickle.dumps(_RunsCode(marker)))
    refused = f"model folder {folder} holds {pickle_name}: clothflat loads only safetensors and JSON"
    with pytest.raises(ValueError, match=refused):
        PlaNetClothPickPolicy.from_pretrained(folder)
    with pytest.raises(ValueError, match=refused):
        make_actor(str(folder), 0)  # what `clothflat eval --policy`, `view model` and `diagnose` load through
    assert not marker.exists()


def test_every_shipped_model_folder_holds_only_safetensors_and_json(shipped_model):
    for name in shipped_models():
        check_model_folder(resolve_pretrained(f"pretrained:{name}"))


def test_a_recipe_with_a_python_tag_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran.txt"
    recipe = tmp_path / "hostile.yaml"
    recipe.write_text(f"name: !!python/object/apply:pathlib.Path.write_text [{str(marker)!r}, ran]\n")
    with pytest.raises(RecipeError, match="is not valid YAML"):
        load_recipe(recipe)
    assert not marker.exists()
