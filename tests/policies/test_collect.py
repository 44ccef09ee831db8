"""The planner in the loop: collected episodes, their cache layout, batches, and exact resumption."""

import json

import numpy as np
import pytest
import torch

from clothflat.data.cache import cache_batch
from clothflat.policies.planet_clothpick import PlaNetClothPickPolicy
from clothflat.training.collect import PLANNER_POLICY_INDEX, PlannerEpisodes, collect_round, round_states
from clothflat.training.flags import TrainConfig, parse_train_flags
from clothflat.training.train import train
from tests.policies.test_planet_clothpick import _policy, _tiny_flags

COLLECT = ("--collect_every=2", "--collect_start=2", "--collect_episodes=2", "--collect_steps=2",
           "--collect_share=0.5")


def test_a_round_records_the_planners_episodes_in_the_cache_layout():
    policy = _policy(head="nc", inputs="rgb", outputs="rgb+mask")
    keys = ("rgb", "mask")
    records, summary = collect_round(policy, episodes=2, steps=3, seed=0, round_index=0, image_keys=keys)
    again, _ = collect_round(policy, episodes=2, steps=3, seed=0, round_index=0, image_keys=keys)
    assert summary["collected"] == 2 and 0 < summary["collect_nc0"] <= 1.05
    assert all(np.array_equal(a[k], b[k]) for a, b in zip(records, again) for k in a)  # seeded: same episodes
    assert policy.training and policy.config.stop_gain is None  # restored after the round
    buffer = PlannerEpisodes(keys)
    buffer.add(records)
    cache = buffer.cache
    assert len(cache) == 8 and cache.num_episodes == 2 and list(cache.episode_length) == [4, 4]
    assert cache.arrays["rgb"].dtype == np.uint8 and cache.arrays["mask"].shape == (8, 64, 64)
    assert np.array_equal(cache.arrays["action"][3], np.zeros(4)) and cache.arrays["is_terminal"][3]
    assert (cache.arrays["policy_index"] == PLANNER_POLICY_INDEX).all()
    np.testing.assert_allclose(cache.arrays["action"][:3], records[0]["action"], rtol=0, atol=1e-7)
    batch = cache_batch(cache, 3, 4, np.random.default_rng(0), keys)
    assert batch["observation.images.rgb"].shape == (3, 4, 3, 64, 64) and batch["action"].shape == (3, 4, 4)


def test_round_states_differ_by_round_and_repeat_by_seed():
    class Bank:
        def __len__(self):
            return 100
    assert round_states(Bank(), 5, 0, 1) == round_states(Bank(), 5, 0, 1)
    assert round_states(Bank(), 5, 0, 1) != round_states(Bank(), 5, 0, 2)
    assert len(set(round_states(Bank(), 5, 0, 3))) == 5


def test_collecting_training_resumes_exactly(dataset, tmp_path):
    common = _tiny_flags(dataset, "--batch_size=4", "--log_freq=1", "--save_freq=2", "--policy.head=nc", *COLLECT)
    train(parse_train_flags([*common, "--steps=6", f"--output_dir={tmp_path / 'a'}"]), progress=False)
    train(parse_train_flags([*common, "--steps=4", f"--output_dir={tmp_path / 'b'}"]), progress=False)
    train(parse_train_flags([*common, "--steps=6", f"--output_dir={tmp_path / 'b'}", "--resume=true"]),
          progress=False)
    # a run without collection, resumed at collect_start with it, is the collecting run (its first round is due)
    plain = [f for f in common if not f.startswith("--collect")]
    train(parse_train_flags([*plain, "--steps=2", f"--output_dir={tmp_path / 'c'}"]), progress=False)
    train(parse_train_flags([*common, "--steps=6", f"--output_dir={tmp_path / 'c'}", "--resume=true"]),
          progress=False)
    a = PlaNetClothPickPolicy.from_pretrained(tmp_path / "a" / "checkpoints" / "last" / "pretrained_model")
    for other in ("b", "c"):
        b = PlaNetClothPickPolicy.from_pretrained(tmp_path / other / "checkpoints" / "last" / "pretrained_model")
        for (name, pa), (_, pb) in zip(a.state_dict().items(), b.state_dict().items()):
            assert torch.equal(pa, pb), (other, name)
    rounds = [r for r in map(json.loads, (tmp_path / "a" / "train_log.jsonl").read_text().splitlines()) if "round" in r]
    assert [r["step"] for r in rounds] == [2, 4, 6] and all(r["collected"] == 2 for r in rounds)
    saved = np.load(tmp_path / "a" / "checkpoints" / "last" / "training_state" / "collected.npz")
    assert len(np.unique(saved["episode_index"])) == 6  # three rounds of two episodes


def test_resuming_without_the_collected_episodes_is_refused(dataset, tmp_path):
    plain = _tiny_flags(dataset, "--batch_size=4", "--save_freq=2", "--policy.head=nc")
    train(parse_train_flags([*plain, "--steps=4", f"--output_dir={tmp_path / 'c'}"]), progress=False)
    with pytest.raises(ValueError, match="collected.npz"):
        train(parse_train_flags([*plain, *COLLECT, "--steps=6", f"--output_dir={tmp_path / 'c'}", "--resume=true"]),
              progress=False)


@pytest.mark.parametrize("bad, match", [({"collect_every": -1}, "collect_every=-1"),
                                        ({"collect_share": 1.0}, "collect_share=1.0"),
                                        ({"collect_episodes": 0}, "collect_episodes=0")])
def test_bad_collect_flags_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        TrainConfig(**bad)
