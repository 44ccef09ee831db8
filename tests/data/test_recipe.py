import copy
from collections import Counter

import pytest

from clothflat.data.recipe import RecipeError, load_recipe, parse_recipe, recipes_dir

from ..conftest import SMALL_RECIPE

REGISTRY = ["corner", "fold-a", "fold-b", "mix", "noisy-fold-a", "noisy-fold-b", "noisy-oracle", "oracle",
            "random", "small-drag"]


def _with(path, value):
    data = copy.deepcopy(SMALL_RECIPE)
    target = data
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return data


@pytest.mark.parametrize("path, value, field", [
    (("version",), "1.0", "version"),
    (("seed",), -1, "seed"),
    (("seed",), KeyError, "seed"),
    (("storage",), "tape", "storage"),
    (("image_keys",), ["rgb", "ir"], "image_keys"),
    (("steps",), 0, "steps"),
    (("groups", 0, "policies", 0, "policy"), "teleport", "groups[0].policies[0].policy"),
    (("groups", 0, "policies", 0, "fraction"), 0.7, "groups[0].policies"),
    (("groups", 1, "start"), "folded", "groups[1].start"),
    (("groups", 0, "episodes"), 0, "groups[0].episodes"),
    (("test_episodes",), 99, "test_episodes"),
    (("colour",), "red", "colour"),
    (("env",), {"resolution": 1}, "env"),
    (("states",), "eval", "states"),
    (("steps",), True, "steps"),  # a bool is not an int here
    (("groups", 0, "episodes"), True, "groups[0].episodes"),
    (("groups", 0, "policies", 0, "fraction"), True, "groups[0].policies[0].fraction"),
    (("image_keys",), "rgb", "image_keys"),
    (("image_keys",), 5, "image_keys"),
    (("env",), {"image_size": 64.5}, "env"),
    (("env",), {"edge_solref": [1]}, "env"),
    (("env",), {"friction": -1}, "env"),
])
def test_malformed_recipes_fail_naming_the_field(path, value, field):
    with pytest.raises(RecipeError) as err:
        parse_recipe(_with(path, value))
    assert repr(field) in str(err.value) or field in str(err.value)


def test_plan_is_deterministic_with_exact_proportions_and_a_test_split():
    data = {"name": "p", "version": "1.0.0", "seed": 1, "test_episodes": 100, "groups": [
        {"episodes": 50100, "policies": [
            {"policy": "random", "fraction": 0.1}, {"policy": "corner", "fraction": 0.1},
            {"policy": ["oracle", "fold-*"], "fraction": 0.4},
            {"policy": ["noisy-oracle", "noisy-fold-*"], "fraction": 0.3}, {"policy": "mix", "fraction": 0.1}]},
        {"episodes": 6000, "start": "flattened", "policies": [
            {"policy": "oracle", "fraction": 0.2}, {"policy": "noisy-oracle", "fraction": 0.2},
            {"policy": "small-drag", "fraction": 0.6}]}]}
    recipe = parse_recipe(data, registry=REGISTRY)
    plan = recipe.plan()
    assert len(plan) == 56100 and plan == parse_recipe(data, registry=REGISTRY).plan()
    counts = Counter((s.group, s.policy) for s in plan)
    assert counts[(0, "random")] == 5010 and counts[(0, "mix")] == 5010
    assert counts[(0, "oracle")] + counts[(0, "fold-a")] + counts[(0, "fold-b")] == 20040
    assert counts[(1, "small-drag")] == 3600 and counts[(1, "oracle")] == 1200
    assert sum(s.split == "test" for s in plan) == 100 and all(s.split == "test" for s in plan[-100:])
    assert len({s.seed for s in plan}) == len(plan)
    assert all(s.min_nc == 0.85 for s in plan if s.group == 1)
    # shuffled: the first 1000 episodes already hold every policy
    assert {s.policy for s in plan[:1000]} == set(REGISTRY) - {"corner-pull"}


def test_round_trip_through_to_dict(recipe):
    assert parse_recipe(recipe.to_dict()) == recipe
    assert parse_recipe(recipe.to_dict()).content_hash() == recipe.content_hash()


@pytest.mark.parametrize("full_name, slice_name, factor", [("mix56k", "mix56k-20", 20), ("small", "small-half", 2)])
def test_a_slice_keeps_the_mixtures_proportions(full_name, slice_name, factor):
    full, slice_ = load_recipe(full_name), load_recipe(slice_name)
    assert slice_.episodes * factor == full.episodes and slice_.test_episodes * factor == full.test_episodes

    def shares(recipe):
        counts = {}
        for spec in recipe.plan():
            key = (spec.group, spec.policy)
            counts[key] = counts.get(key, 0) + 1
        return {k: v / recipe.episodes for k, v in counts.items()}

    a, b = shares(full), shares(slice_)
    assert a.keys() == b.keys()
    assert max(abs(a[k] - b[k]) for k in a) < 0.002, {k: (a[k], b[k]) for k in a}


@pytest.mark.parametrize("params, fragment", [({"foo": 1}, "foo"), ({"noise": "lots"}, "lots")])
def test_policy_params_are_checked_when_the_recipe_is_parsed(params, fragment):
    data = copy.deepcopy(SMALL_RECIPE)
    data["groups"][0]["policies"][0]["params"] = params
    with pytest.raises(RecipeError, match=rf"groups\[0\]\.policies\[0\]\.params.*{fragment}"):
        parse_recipe(data)  # the shipped registry: each named policy is built once with the params


def test_a_folder_named_like_a_shipped_recipe_does_not_shadow_it(tmp_path, monkeypatch):
    (tmp_path / "tiny").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_recipe("tiny").name == "tiny"
    (tmp_path / "folder.yaml").mkdir()
    with pytest.raises(FileNotFoundError, match="a folder"):
        load_recipe("folder.yaml")
    (tmp_path / "binary.yaml").write_bytes(bytes(range(128, 256)))
    with pytest.raises(RecipeError, match="binary.yaml is not text"):
        load_recipe(tmp_path / "binary.yaml")


def test_a_key_given_twice_is_refused_naming_it_and_its_line(tmp_path):
    shipped = (recipes_dir() / "tiny.yaml").read_text()
    twice = tmp_path / "twice.yaml"
    twice.write_text(shipped + "\nseed: 5\n")  # PyYAML alone would keep seed 5 silently
    line = len((shipped + "\n").splitlines()) + 1
    with pytest.raises(RecipeError, match=rf"twice.yaml is not valid YAML: key 'seed' given twice \(line {line}, col"):
        load_recipe(twice)
    anchors = tmp_path / "anchors.yaml"  # a merge key `<<` is not a duplicate
    anchors.write_text(shipped.replace("name: tiny", "name: tiny\nx-env: &e {a: 1}\ny-env:\n  <<: *e\n  b: 2", 1))
    with pytest.raises(RecipeError, match="x-env"):  # parsed as YAML, then refused as an unknown field
        load_recipe(anchors)
