"""Task v3: the paper's camera framing, where the paper's reward agrees with the expert; the close framing
of clothflat 0.x stays selectable as task v2; models and data are tied to the framing they were made at."""

import json
import warnings

import numpy as np
import pytest

from clothflat.data.lerobot_io import EpisodeRecord
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.config import DEFAULT_PHYSICS, FRAMINGS, task_framing
from clothflat.env.rewards import LARGE_ACTION, paper_reward
from clothflat.env.states import packaged_bank
from clothflat.eval.runner import check_model_task, rollout
from clothflat.experts import make_policy

HIDDEN_SEEDS = (910001, 910002)  # crumples no bank uses (banks: seeds 0 to 2027)


def test_the_default_task_is_v3_at_the_papers_framing():
    config = ClothConfig()
    assert DEFAULT_PHYSICS == "v3" and config.physics == "v3" and config.framing == "paper"
    half_side = config.size / 2 / config.view_half_extent  # the flat cloth's half side in pixel space
    assert abs(half_side - 0.31) <= 0.03  # the authors' 0.4 m fabric under their camera: about 0.31
    close = ClothConfig.for_physics("v2")
    assert close.framing == "close" and close.view_half_extent == FRAMINGS["close"]
    assert close.size / 2 / close.view_half_extent > 0.5  # today's framing before 1.0: 0.55
    # the physics of v3 is v2's: only the camera differs
    assert {k: v for k, v in close.to_dict().items() if k != "view_half_extent"} == \
        {k: v for k, v in config.to_dict().items() if k != "view_half_extent"}
    assert ClothConfig.for_physics("v1").framing == "close" and task_framing(None) == "close"


def test_an_unknown_task_is_refused_by_name():
    with pytest.raises(ValueError, match="physics 'v9': choose one of v3, v3-fast, v2"):
        ClothConfig.for_physics("v9")


def test_task_v3_plays_v2s_states():
    assert packaged_bank("v3") == packaged_bank("v2") == packaged_bank("v2-fast")
    assert packaged_bank("v1") != packaged_bank("v3")


def test_the_oracle_moves_inside_the_workspace_rule_and_earns_the_papers_reward():
    """On crumples no bank uses (one the oracle fails on, one it flattens): at the close framing 79% of these
    moves pass 0.7 and their mean paper reward is -0.25 (docs/environment.md)."""
    env = ClothFlattenEnv()
    rewards, largest, flat_reach = [], 0.0, 0.0
    for seed in HIDDEN_SEEDS:
        oracle = make_policy("oracle", seed=seed, config=env.config)
        obs, info = env.reset(seed=seed)
        for _ in range(10):
            before = info["nc"]
            action = oracle(obs, info)
            obs, _, _, _, info = env.step(action)
            if not oracle.stopped:
                largest = max(largest, float(np.abs(action).max()))
                rewards.append(float(paper_reward(before, info["nc"], action)))
            if info["nc"] >= 0.95:
                flat_reach = max(flat_reach, float(np.abs(info["corners_pixel"]).max()))
    env.close()
    assert len(rewards) >= 10 and largest < LARGE_ACTION
    assert np.mean(rewards) > 0
    assert 0 < flat_reach < LARGE_ACTION  # a flattened cloth lies inside the rule's workspace


def test_an_experts_stop_is_stored_as_a_stop_not_a_mispick():
    bank = load_states("eval")
    flat = int(np.argmax(bank.initial_nc))
    env = ClothFlattenEnv()
    obs, info = env.reset(options={"state": bank[flat]})
    oracle = make_policy("oracle", seed=0, config=env.config)
    action = oracle(obs, info)
    assert oracle.stopped
    out, reward, _, _, step_info = env.step(action)
    assert step_info["mispick"]  # the env sees a pick that grasps nothing ...
    record = EpisodeRecord(("mask",), obs, info)
    record.add(out, action, reward, step_info, 0, stop=oracle.stopped)
    arrays = record.arrays()
    assert arrays["stop"].tolist() == [True] and arrays["mispick"].tolist() == [False]  # ... the data a stop
    episode = rollout(env, make_policy("oracle", seed=0, config=env.config), bank[flat], 5)
    assert episode["stop"] == 0 and episode["mispick"] == []  # and evaluation: stopped, no mis-pick
    env.close()


def _model(tmp_path, task):
    folder = tmp_path / f"model-{task}"
    folder.mkdir(exist_ok=True)
    config = {"type": "planet_clothpick"} | ({} if task is None else {"trained_task": task})
    (folder / "config.json").write_text(json.dumps(config))
    return folder


def test_a_model_of_the_other_framing_is_refused_and_one_without_a_task_is_warned_about(tmp_path):
    with pytest.raises(ValueError, match=r"trained at task v2, close framing; task v3 is seen at the paper framing.*--task v2"):
        check_model_task(_model(tmp_path, "v2"), "v3")
    with pytest.raises(ValueError, match=r"trained at task v3, paper framing; task v2 .*--task v3"):
        check_model_task(_model(tmp_path, "v3"), "v2")
    with pytest.raises(ValueError, match="no task \\(a checkpoint from before clothflat 1.0"):
        check_model_task(_model(tmp_path, None), "v3")
    with pytest.warns(UserWarning, match="records no task"):
        check_model_task(_model(tmp_path, None), "v2")
    with pytest.warns(UserWarning, match="records task v1; evaluating it at task v2"):
        check_model_task(_model(tmp_path, "v1"), "v2")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_model_task(_model(tmp_path, "v3"), "v3")  # its own task: silent


def test_training_records_the_task_of_its_data_and_refuses_siblings_of_the_other_framing(dataset, tmp_path):
    import shutil

    from clothflat.data.lerobot_io import CLOTHFLAT_META
    from clothflat.training.train import dataset_task

    assert dataset_task(dataset) == "v3"
    close = tmp_path / "close"
    shutil.copytree(dataset, close)
    meta = json.loads((close / CLOTHFLAT_META).read_text())
    meta["cloth_config"] = ClothConfig.for_physics("v2").to_dict()
    (close / CLOTHFLAT_META).write_text(json.dumps(meta))
    assert dataset_task(close) == "v2"
    with pytest.raises(ValueError, match=r"--siblings_root=.*close was made at task v2 \(close framing\), "
                                         r"--dataset.root=.* at task v3 \(paper framing\)"):
        dataset_task(dataset, close)
