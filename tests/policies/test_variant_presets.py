"""The CPU presets of the paper's input/output variants (policies/<variant>-cpu.json): each loads, trains a
few updates on the tiny dataset and acts with the environment's mask, and with its own decoded mask where
it decodes one."""

import json
from pathlib import Path

import pytest
import torch

from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.planning import on_mask
from clothflat.policies.planet_clothpick import PlaNetClothPickPolicy
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

POLICIES = Path(__file__).resolve().parents[2] / "policies"
VARIANTS = {"rgb2rgb": ("rgb", "rgb"), "d2d": ("depth", "depth"), "rgbd2rgbd": ("rgbd", "rgbd"),
            "rgb2mask": ("rgb", "mask"), "d2mask": ("depth", "mask"), "d2rgb": ("depth", "rgb")}
BEST_RECIPE = "rgb2mask"  # the shipped model's recipe: the variants differ from it only in inputs and outputs


def _without_io(preset: dict) -> dict:
    return {**preset, "policy": {k: v for k, v in preset["policy"].items() if k not in ("inputs", "outputs")}}


def test_the_variant_presets_differ_only_in_inputs_and_outputs():
    best = json.loads((POLICIES / f"{BEST_RECIPE}-cpu.json").read_text())
    for name, (inputs, outputs) in VARIANTS.items():
        preset = json.loads((POLICIES / f"{name}-cpu.json").read_text())
        assert (preset["policy"]["inputs"], preset["policy"]["outputs"]) == (inputs, outputs)
        assert _without_io(preset) == _without_io(best)
    shipped = json.loads((POLICIES.parent / "clothflat" / "pretrained" / "cpu-small" / "config.json").read_text())
    # the shipped model is the preset's recipe and acting, with the view screen since 0.9.0 (the variants plan without)
    # and, since the 8,280-update model's second shipping, the stop rule at 0.95 (chosen held-out, not a variant's)
    assert {k: shipped[k] for k in best["policy"]} == {**best["policy"], "population": 250, "stop_nc": 0.95}
    assert (shipped["view_screen"], best["policy"].get("view_screen", 0)) == (50, 0)


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_a_variant_preset_trains_and_acts(name, dataset, env, tmp_path):
    flags = [f"--config_path={POLICIES / f'{name}-cpu.json'}", f"--dataset.root={dataset}",
             f"--output_dir={tmp_path / 'run'}", "--policy.device=cpu", "--steps=2", "--batch_size=2",
             "--log_freq=1", "--save_freq=2", "--time_budget_s=0", "--policy.sequence_length=4"]
    train(parse_train_flags(flags), progress=False)
    policy = PlaNetClothPickPolicy.from_pretrained(tmp_path / "run" / "checkpoints" / "last" / "pretrained_model")
    policy.eval()
    assert (policy.config.inputs, policy.config.outputs) == VARIANTS[name] and policy.config.views == 8
    sources = ["env", "model"] if "mask" in VARIANTS[name][1] else ["env"]
    obs, _ = env.reset(seed=3)
    for source in sources:
        policy.config.mask_source = source
        policy.config.stop_gain = None  # an untrained head may ask to stop; the plan itself is under test
        policy.reset()
        action = policy.select_action(observation_to_lerobot(obs))
        assert action.shape == (1, 4) and torch.isfinite(action).all() and action.abs().max() <= 1
        if source == "env":
            assert bool(on_mask(action[:, :2], torch.from_numpy(obs["mask"]))[0])
