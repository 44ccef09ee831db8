"""`clothflat train`'s flags, parsed with draccus: any registered policy type, presets, errors that name the flag."""

import json
import os

import pytest
import torch
from lerobot.configs.policies import PreTrainedConfig

from clothflat.policies.planet_clothpick import PlaNetClothPickConfig
from clothflat.training.flags import TrainConfig, parse_train_flags


def test_defaults_to_planet_clothpick_on_the_cpu():
    cfg = parse_train_flags(["--dataset.root=d", "--steps=7", "--policy.deter=32", "--resume=true"])
    assert isinstance(cfg, TrainConfig) and isinstance(cfg.policy, PlaNetClothPickConfig)
    assert (cfg.dataset_root, cfg.steps, cfg.resume, cfg.policy.deter, cfg.policy.device) == ("d", 7, True, 32, "cpu")
    assert isinstance(TrainConfig().policy, PlaNetClothPickConfig)


def test_any_registered_policy_type_is_chosen_by_its_name():
    assert "act" in PreTrainedConfig.get_known_choices()
    cfg = parse_train_flags(["--dataset.root=d", "--policy.type=act", "--policy.chunk_size=5",
                             "--policy.n_action_steps=5"])
    assert cfg.policy.type == "act" and cfg.policy.chunk_size == 5
    with pytest.raises(ValueError, match="--policy.type=nope.*planet_clothpick"):
        parse_train_flags(["--dataset.root=d", "--policy.type=nope"])


def test_config_path_presets_load_and_flags_override_them():
    cfg = parse_train_flags(["--config_path=policies/cpu-small.json", "--dataset.root=d", "--steps=5",
                             "--policy.embedding=256"])
    preset = json.load(open("policies/cpu-small.json"))
    assert cfg.batch_size == preset["batch_size"] and cfg.steps == 5
    assert cfg.policy.type == "planet_clothpick" and cfg.policy.embedding == 256
    assert cfg.policy.population == preset["policy"]["population"] and cfg.policy.head == preset["policy"]["head"]
    record = cfg.to_dict()
    assert record["policy"]["type"] == "planet_clothpick" and json.dumps(record)


def test_lerobot_flags_are_accepted():
    cfg = parse_train_flags(["--dataset.root=d", "--dataset.repo_id=x/y", "--job_name=j", "--wandb.enable=false"])
    assert cfg.dataset_root == "d"


@pytest.mark.parametrize("flag, message", [
    ("--policy.bogus=1", r"--policy\.bogus=1: unknown flag"),
    ("--bogus=2", r"--bogus=2: unknown flag"),
    ("--steps=many", r"--steps=many: .*int"),
    ("--resume=maybe", r"--resume=maybe: .*bool"),
    ("--policy.deter=x", r"--policy\.deter=x: .*int"),
    ("--policy.mask_source=sky", r"--policy\.mask_source=sky: .*mask_source"),
    ("steps=3", r"expected --name=value"),
    ("--steps=0", r"steps=0 must be an integer >= 1"),
    ("--batch_size=-3", r"batch_size=-3 must be an integer >= 1"),
    ("--log_freq=0", r"log_freq=0 must be an integer >= 1"),
    ("--save_freq=0", r"save_freq=0 must be an integer >= 1"),
    ("--seed=-1", r"seed=-1 must be an integer >= 0"),
    ("--policy.inputs=thermal", r"--policy\.inputs=thermal: .*unknown image key 'thermal'"),
    ("--policy.outputs=rgb+x", r"--policy\.outputs=rgb\+x: .*unknown image key 'x'"),
    ("--time_budget_s=-5", r"time_budget_s=-5.0 must be >= 0"),
])
def test_errors_name_the_flag_and_value(flag, message):
    with pytest.raises(ValueError, match=message):
        parse_train_flags(["--dataset.root=d", flag])
    with pytest.raises(ValueError, match=message):  # a flag's value is blamed on the flag, not on the preset
        parse_train_flags(["--dataset.root=d", "--config_path=policies/cpu-tiny.json", flag])


def test_config_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"steps": 3, "bogus": 1}))
    with pytest.raises(ValueError, match=f"config file {bad}.*bogus"):
        parse_train_flags(["--dataset.root=d", f"--config_path={bad}"])
    with pytest.raises(ValueError, match="dataset.root"):
        parse_train_flags(["--steps=3"])
    for content, fragment in (("[1, 2]", "a JSON mapping"), ('{"policy": [1, 2]}', "'policy' must be a mapping"),
                              ("{ nope", "is not valid JSON")):
        bad.write_text(content)
        with pytest.raises(ValueError, match=f"--config_path={bad}: .*{fragment}"):
            parse_train_flags(["--dataset.root=d", f"--config_path={bad}"])


@pytest.mark.skipif(torch.cuda.is_available(), reason="a CUDA device is here: cuda is a valid choice")
def test_cuda_without_a_cuda_device_is_refused_not_swapped_for_the_cpu():
    with pytest.raises(ValueError, match="--policy.device=cuda: torch finds no CUDA device"):
        parse_train_flags(["--dataset.root=d", "--policy.device=cuda"])


def test_a_resume_may_change_only_the_run_length_and_logging():
    from clothflat.training.train import resume_changes

    saved = parse_train_flags(["--dataset.root=data/x", "--steps=4", "--policy.hidden=32"]).to_dict()
    same_run = parse_train_flags([f"--dataset.root={os.path.abspath('data/x')}", "--steps=9", "--log_freq=3",
                                  "--policy.hidden=32", "--resume=true"]).to_dict()
    assert resume_changes(saved, same_run) == []  # a dataset path spelled otherwise is the same folder
    other = parse_train_flags(["--dataset.root=data/y", "--steps=9", "--batch_size=8", "--policy.hidden=32"])
    assert resume_changes(saved, other.to_dict()) == ["dataset_root='data/x' -> 'data/y'", "batch_size=16 -> 8"]


def test_a_resume_without_a_preset_starts_from_the_run_s_own_settings(tmp_path):
    out = tmp_path / "run"
    saved = out / "checkpoints" / "last" / "pretrained_model" / "train_config.json"
    saved.parent.mkdir(parents=True)
    first = parse_train_flags(["--dataset.root=data/x", f"--output_dir={out}", "--steps=4", "--policy.hidden=24"])
    saved.write_text(json.dumps(first.to_dict()))
    resumed = parse_train_flags([f"--output_dir={out}", "--resume=true", "--steps=9"])  # no --dataset.root needed
    assert (resumed.dataset_root, resumed.policy.hidden, resumed.steps, resumed.resume) == ("data/x", 24, 9, True)
    with pytest.raises(ValueError, match="dataset.root"):  # without --resume nothing is read from the run
        parse_train_flags([f"--output_dir={out}", "--steps=9"])
