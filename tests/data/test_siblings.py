"""Sibling recipes: candidate actions simulated from one root state, stored as one LeRobot episode each."""

import copy
import json

import numpy as np
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from clothflat.data.cache import build_cache, cache_batch, sibling_batch
from clothflat.data.generate import generate
from clothflat.data.lerobot_io import read_episode_table
from clothflat.data.recipe import RecipeError, parse_recipe
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train
from tests.conftest import SMALL_RECIPE
from tests.policies.test_levers import TINY

SIBLINGS = {"candidates": 4, "lead_steps": 2, "noisy": 1, "noise": 0.1}


def _sibling_recipe(**siblings):
    data = copy.deepcopy(SMALL_RECIPE)
    data.update(name="unit-siblings", siblings={**SIBLINGS, **siblings})
    data["groups"][0]["episodes"] = 3
    return data


@pytest.fixture(scope="module")
def sibling_dataset(tmp_path_factory):
    return generate(parse_recipe(_sibling_recipe()), tmp_path_factory.mktemp("sib") / "unit-siblings",
                    progress=False)


def test_a_sibling_episode_is_a_root_and_its_candidates_outcomes(sibling_dataset):
    ds = LeRobotDataset("clothflat/unit-siblings", root=sibling_dataset, video_backend="pyav")
    meta = json.loads((sibling_dataset / "meta" / "clothflat.json").read_text())
    assert meta["layout"] == "siblings"
    assert ds.meta.total_episodes == 4 and len(ds) == 4 * (SIBLINGS["candidates"] + 1)
    first = [ds[i] for i in range(SIBLINGS["candidates"] + 1)]
    assert not bool(first[0]["observation.is_terminal"]) and float(first[0]["action"].abs().sum()) == 0
    assert all(bool(f["observation.is_terminal"]) for f in first[1:])
    record = read_episode_table(sibling_dataset)[0]
    assert record["initial_nc"] == pytest.approx(float(first[0]["observation.nc"]), abs=1e-6)
    outcomes = np.array([float(f["observation.nc"]) for f in first[1:]])
    assert record["final_nc"] == pytest.approx(outcomes.max(), abs=1e-6)
    # every candidate starts from the root: a mis-pick leaves the root's NC, anything else changes it; the
    # oracle's stop (a no-op on cloth it calls flat) leaves it too, and is a stop, not a mis-pick
    for i in range(len(ds)):
        frame = ds[i]
        if bool(frame["observation.is_terminal"]):
            root_nc = float(ds[i - int(frame["frame_index"])]["observation.nc"])
            unchanged = float(frame["observation.nc"]) == root_nc
            stop = bool(frame["next.stop"])
            assert bool(frame["next.mispick"]) == (unchanged and not stop)


def test_same_recipe_same_sibling_bytes(sibling_dataset, tmp_path):
    again = generate(parse_recipe(_sibling_recipe()), tmp_path / "again", workers=2, progress=False)
    for name in ("data/chunk-000/file-000.parquet", "meta/clothflat_episodes.jsonl"):
        assert (again / name).read_bytes() == (sibling_dataset / name).read_bytes()


def test_sibling_batch_gathers_roots_and_candidates(sibling_dataset):
    cache = build_cache(sibling_dataset, progress=False)
    batch = sibling_batch(cache, 5, np.random.default_rng(0), ("rgb", "mask"))
    k = SIBLINGS["candidates"]
    assert batch["siblings.observation.images.rgb"].shape == (5, 1, 3, 64, 64)
    assert batch["siblings.observation.images.mask"].shape == (5, 1, 1, 64, 64)
    assert batch["siblings.action"].shape == (5, k, 4) and batch["siblings.observation.nc"].shape == (5, k)
    assert batch["siblings.next.mispick"].dtype == torch.bool
    assert float(batch["siblings.action"].abs().sum()) > 0  # candidates, not the root's zero action
    root_nc = batch["siblings.root_nc"]
    assert root_nc.shape == (5,) and bool(((root_nc > 0) & (root_nc <= 1)).all())
    assert not torch.equal(root_nc[:, None].expand(5, k), batch["siblings.observation.nc"])  # before, not after
    again = sibling_batch(cache, 5, np.random.default_rng(0), ("rgb", "mask"))
    assert all(torch.equal(batch[key], again[key]) for key in batch)


def test_training_reads_siblings_and_refuses_swapped_layouts(dataset, sibling_dataset, tmp_path):
    flags = ["--policy.device=cpu", "--policy.head=nc", "--policy.ranking_scale=10", "--steps=2", "--batch_size=2",
             "--sibling_groups=3", "--log_freq=1", *(f"--policy.{k}={v}" for k, v in TINY.items())]
    train(parse_train_flags([f"--dataset.root={dataset}", f"--siblings_root={sibling_dataset}",
                             f"--output_dir={tmp_path / 'ok'}", *flags]), progress=False)
    log = [json.loads(line) for line in (tmp_path / "ok" / "train_log.jsonl").read_text().splitlines()]
    assert all(np.isfinite(r["ranking"]) and r["ranking"] > 0 and np.isfinite(r["sibling_nc"]) for r in log)
    with pytest.raises(ValueError, match="holds sibling groups"):
        train(parse_train_flags([f"--dataset.root={sibling_dataset}", f"--output_dir={tmp_path / 'a'}", *flags]),
              progress=False)
    with pytest.raises(ValueError, match="is not a sibling dataset"):
        train(parse_train_flags([f"--dataset.root={dataset}", f"--siblings_root={dataset}",
                                 f"--output_dir={tmp_path / 'b'}", *flags]), progress=False)
    with pytest.raises(ValueError, match="max_episodes=99"):
        train(parse_train_flags([f"--dataset.root={dataset}", "--max_episodes=99", f"--output_dir={tmp_path / 'c'}",
                                 *flags]), progress=False)
    with pytest.raises(ValueError, match="sibling_groups=0"):
        parse_train_flags([f"--dataset.root={dataset}", "--sibling_groups=0"])


def _fit_one_batch(sibling_dataset, updates: int, **fields) -> list[dict]:
    """Adam on one batch of sequences and sibling groups for a TINY nc-head policy whose only losses are
    those `fields` switch on; each update's loss terms, with the total as `total`."""
    torch.manual_seed(0)
    off = dict(observation_scale=0, kl_scale=0, reward_scale=0, prior_reward_scale=0, overshooting_kl_scale=0)
    policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", head="nc", **TINY, **off, augment=False,
                                                         **fields)).train()
    cache = build_cache(sibling_dataset, progress=False)
    batch = {**cache_batch(cache, 2, 2, np.random.default_rng(0), ("rgb",)),
             **sibling_batch(cache, 4, np.random.default_rng(1), ("rgb",))}
    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-3)
    steps = []
    for _ in range(updates):
        loss, terms = policy(batch)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        steps.append({**terms, "total": float(loss.detach())})
    return steps


@pytest.mark.parametrize("kind", ["pairwise", "listwise"])
def test_the_ranking_loss_orders_one_groups_candidates(sibling_dataset, kind):
    """A few updates on the ranking loss alone order one batch's candidates as the simulator does."""
    losses = [t["ranking"] for t in _fit_one_batch(sibling_dataset, 60, action_local=True, ranking_scale=1,
                                                     ranking_loss=kind)]
    assert losses[-1] < 0.5 * losses[0]


def test_the_pick_map_learns_every_candidates_nc_change_from_sibling_groups(sibling_dataset):
    steps = _fit_one_batch(sibling_dataset, 40, pick_map_scale=1)
    assert all(t["total"] == pytest.approx(t["pick_map"] + t["sibling_pick_map"], rel=1e-4) for t in steps)
    losses = [t["sibling_pick_map"] for t in steps]
    assert losses[0] > 0 and losses[-1] < 0.5 * losses[0]
    assert "sibling_pick_map" not in _fit_one_batch(sibling_dataset, 1, ranking_scale=1)[0]  # no map, no term


def test_sibling_recipes_keep_other_recipes_hashes():
    plain = parse_recipe(SMALL_RECIPE)
    assert "siblings" not in plain.to_dict()
    sibling = parse_recipe(_sibling_recipe())
    assert parse_recipe(sibling.to_dict()) == sibling and sibling.content_hash() != plain.content_hash()


@pytest.mark.parametrize("field, value, named", [
    ("candidates", 1, "siblings.candidates"), ("lead_steps", -1, "siblings.lead_steps"),
    ("noisy", 4, "siblings.noisy"), ("noise", 0.0, "siblings.noise"), ("noise", "x", "siblings.noise"),
    ("extra", 1, "siblings.extra"),
])
def test_bad_sibling_fields_are_named(field, value, named):
    with pytest.raises(RecipeError, match=named.replace(".", r"\.")):
        parse_recipe(_sibling_recipe(**{field: value}))


def test_the_shipped_recipe_trains_to_the_same_weights_from_the_same_seed(dataset, sibling_dataset, tmp_path):
    # what the model card's `--steps=N` claim rests on: action-local, listwise siblings, same seed -> same bytes
    flags = [f"--dataset.root={dataset}", f"--siblings_root={sibling_dataset}", "--policy.device=cpu",
             "--policy.head=nc", "--policy.action_local=true", "--policy.ranking_scale=10",
             "--policy.ranking_loss=listwise", "--steps=3", "--batch_size=2", "--sibling_groups=3",
             *(f"--policy.{k}={v}" for k, v in TINY.items())]
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("c", 1)):
        train(parse_train_flags([*flags, f"--seed={seed}", f"--output_dir={tmp_path / name}"]), progress=False)
        runs[name] = PlaNetClothPickPolicy.from_pretrained(tmp_path / name / "checkpoints" / "last" / "pretrained_model")
    a, b, c = (runs[k].state_dict() for k in "abc")
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert not all(torch.equal(a[k], c[k]) for k in a)  # the seed is what fixes them
