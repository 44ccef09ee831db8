"""A small recipe and one generated dataset shared by the data tests."""

import pytest
import yaml

from clothflat.data.generate import generate
from clothflat.data.recipe import parse_recipe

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
