"""Shared fixtures: one environment per module (building the model and GL context costs ~0.5 s), a
small recipe and one dataset generated from it per session."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402
import yaml  # noqa: E402

from clothflat.data.generate import generate  # noqa: E402
from clothflat.data.recipe import parse_recipe  # noqa: E402
from clothflat.env import ClothFlattenEnv  # noqa: E402


@pytest.fixture(scope="module")
def env():
    e = ClothFlattenEnv()
    yield e
    e.close()

SMALL_RECIPE = {
    "name": "unit",
    "version": "0.1.0",
    "seed": 3,
    "steps": 3,
    "shard_episodes": 2,
    "test_episodes": 1,
    "groups": [
        {"episodes": 4, "policies": [{"policy": "random", "fraction": 0.5},
                                     {"policy": "corner-pull", "fraction": 0.5}]},
        {"episodes": 1, "start": "flattened", "policies": [{"policy": "random", "fraction": 1.0}]},
    ],
}


@pytest.fixture(scope="session")
def recipe():
    return parse_recipe(SMALL_RECIPE)


@pytest.fixture(scope="session")
def recipe_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("recipes") / "unit.yaml"
    path.write_text(yaml.safe_dump(SMALL_RECIPE))
    return path


@pytest.fixture(scope="session")
def dataset(recipe, tmp_path_factory):
    return generate(recipe, tmp_path_factory.mktemp("gen") / "unit", progress=False)
