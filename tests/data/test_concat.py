"""The byte-copying shard concatenation against LeRobot's own aggregate_datasets."""

import copy

import pytest
import torch
from lerobot.datasets.aggregate import aggregate_datasets
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from clothflat.data.concat import concat_shards
from clothflat.data.generate import build_shard
from clothflat.data.recipe import parse_recipe
from tests.conftest import SMALL_RECIPE


def _shards(tmp_path, storage):
    recipe = parse_recipe({**copy.deepcopy(SMALL_RECIPE), "storage": storage})
    return [build_shard(recipe, k, tmp_path / f"shard-{k}") for k in range(recipe.num_shards)]


@pytest.mark.parametrize("storage", ["image", "video"])
def test_concatenation_loads_frame_for_frame_like_lerobots_aggregate(tmp_path, storage):
    shards = _shards(tmp_path, storage)
    assert len(shards) == 3
    frames = concat_shards(shards, tmp_path / "ours")
    aggregate_datasets(["clothflat/unit"] * len(shards), "clothflat/unit", roots=shards, aggr_root=tmp_path / "lerobot")
    ours = LeRobotDataset("clothflat/unit", root=tmp_path / "ours", video_backend="pyav")
    theirs = LeRobotDataset("clothflat/unit", root=tmp_path / "lerobot", video_backend="pyav")
    assert frames == len(ours) == len(theirs) and ours.meta.total_episodes == theirs.meta.total_episodes == 5
    for i in range(len(ours)):
        a, b = ours[i], theirs[i]
        for key, value in a.items():
            if isinstance(value, torch.Tensor):
                assert torch.equal(value, b[key]), (i, key)
    for key in ("action", "observation.nc", "index", "episode_index"):
        for stat in ("min", "max", "mean"):
            assert ours.meta.stats[key][stat] == pytest.approx(theirs.meta.stats[key][stat])


def test_shards_of_different_recipes_are_refused(tmp_path):
    image = _shards(tmp_path / "a", "image")
    video = _shards(tmp_path / "b", "video")
    with pytest.raises(ValueError, match="features or fps differ"):
        concat_shards([image[0], video[1]], tmp_path / "out")
