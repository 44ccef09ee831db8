"""The VSF baseline (CDNA video prediction, CEM on the predicted mask): its kernels move pixels, the mask-only
last step equals the full prediction's mask, it learns a repeated batch and ignores transitions past an
episode's end, plans on the mask within [-1, 1] and stops on a flat mask, trains through `clothflat train`
and evaluates through `clothflat eval`; bad fields are named."""

import json

import numpy as np
import pytest
import torch

from clothflat.cli import main
from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.planning import on_mask
from clothflat.policies import VSFConfig, VSFPolicy
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import no_op_action, observed_mask
from clothflat.policies.vsf.modeling_vsf import apply_kernels
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

TINY = dict(width=4, kernels=2, population=16, iterations=2)
KEYS = ("rgb", "depth", "mask")


def _policy(**overrides):
    torch.manual_seed(0)
    return VSFPolicy(VSFConfig(device="cpu", **{**TINY, **overrides}))


def test_a_kernel_with_one_weight_beside_its_centre_shifts_the_frame_by_one_pixel():
    frame = torch.zeros(2, 3, 8, 8)
    frame[:, :, 4, 4] = 1.0
    kernels = torch.zeros(2, 2, 3, 3)
    kernels[:, 0, 1, 1] = 1.0  # identity
    kernels[:, 1, 1, 0] = 1.0  # takes the pixel to the left: the image moves one pixel right
    moved = apply_kernels(frame, kernels)
    assert moved.shape == (2, 2, 3, 8, 8)
    assert torch.equal(moved[:, 0], frame)
    assert moved[:, 1, :, 4, 5].eq(1).all() and float(moved[:, 1].sum()) == 6.0


def test_the_score_counts_the_cloth_pixels_of_the_full_prediction():
    policy = _policy().eval()
    frame = torch.rand(1, 5, 64, 64) - 0.5
    actions = torch.rand(6, 2, 4) * 2 - 1
    with torch.no_grad():
        full = policy.rollout(frame.expand(6, -1, -1, -1), actions)[:, -1, policy.mask_channel]
        scored = policy.coverage_scorer(frame)(actions)
    expected = (full + 0.5 > 0.5).sum(dim=(1, 2)).float()
    assert (scored - expected).abs().max() <= 2 and expected.std() > 0  # pixels within rounding of 0.5 may differ


def test_loss_falls_on_a_repeated_batch_and_ignores_frames_past_the_episode(dataset):
    batch = cache_batch(build_cache(dataset, progress=False), 8, 3, np.random.default_rng(0), KEYS)
    batch["action_is_pad"][:] = False
    batch["observation.is_terminal"][:] = False
    policy = _policy().train()
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        loss, info = policy(batch)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.5 * losses[0] and info["transitions"] == 1.0, losses
    batch["action_is_pad"][:4, 1] = True  # the first four windows end after frame 0: nothing of theirs counts
    _, info = policy(batch)
    assert info["transitions"] == 0.5
    before = float(policy(batch)[0].detach())
    batch["observation.images.rgb"][:4, 1:] = 0.0  # what lies past their end cannot change the loss
    assert float(policy(batch)[0].detach()) == pytest.approx(before, rel=1e-6)


def test_plans_on_the_mask_within_bounds_and_stops_on_a_flat_mask(env):
    policy = _policy(stop_nc=None).eval()
    obs, _ = env.reset(seed=5)
    first = policy.select_action(observation_to_lerobot(obs))[0]
    mask = torch.from_numpy(obs["mask"])
    assert first.shape == (4,) and bool(first.abs().max() <= 1)
    assert policy.stopped or on_mask(first[None, :2], mask).item()
    policy.reset()
    assert torch.equal(policy.select_action(observation_to_lerobot(obs))[0], first)  # same seed, same plan
    policy.config.stop_nc, policy.config.stop_mask_scale = 0.5, float(mask.sum()) / 0.6  # the mask reads NC 0.6
    action = policy.select_action(observation_to_lerobot(obs))[0]
    assert policy.stopped and not on_mask(action[None, :2], mask).item()
    with pytest.raises(ValueError, match="observation.images.mask"):
        policy.select_action({k: v for k, v in observation_to_lerobot(obs).items() if "mask" not in k})


def test_a_plan_is_carried_out_only_when_it_is_predicted_to_cover_more_than_doing_nothing(env, monkeypatch):
    policy = _policy(stop_nc=None).eval()
    obs, _ = env.reset(seed=5)
    batch = observation_to_lerobot(obs)
    no_op = no_op_action(observed_mask(batch), "cpu")
    for gain in (0.05, 0.0, -0.05):  # every move is predicted to cover `gain` of NC more than doing nothing
        monkeypatch.setattr(policy, "coverage_scorer", lambda frame, gain=gain: lambda actions: torch.where(
            (actions[:, 0] == no_op).all(-1), 100.0, 100.0 + gain * policy.config.stop_mask_scale))
        policy.reset()
        action = policy.select_action(batch)
        assert policy.predicted_gain == pytest.approx(gain, abs=1e-6) and policy.stopped == (gain < 0), gain
        assert torch.equal(action, no_op) == (gain < 0) and bool(action.abs().max() <= 1)
    policy.config.no_op_candidate = False  # doing nothing is no candidate: the plan is carried out
    policy.reset()
    action = policy.select_action(batch)
    assert not policy.stopped and policy.predicted_gain == pytest.approx(-0.05, abs=1e-6)
    assert not torch.equal(action, no_op)
    policy.config.stop_nc = 0.0  # the mask's stop rule: no plan made, no gain predicted
    policy.select_action(batch)
    assert policy.stopped and policy.predicted_gain is None


def test_random_shooting_returns_the_best_sample(env, monkeypatch):
    policy = _policy(stop_nc=None, no_op_candidate=False, iterations=1, population=512, planner_returns="best")
    obs, _ = env.reset(seed=5)
    seen = []

    def scorer(frame):  # scores each sample by its place's x; records what it was shown
        def score(actions):
            seen.append(actions.clone())
            return actions[:, 0, 2] * 100
        return score

    monkeypatch.setattr(policy, "coverage_scorer", scorer)
    action = policy.eval().select_action(observation_to_lerobot(obs))[0]
    samples = seen[0][:, 0]
    assert len(samples) > 1 and torch.equal(action, samples[samples[:, 2].argmax()])
    policy.config.planner_returns = "mean"  # the elites' mean is no sample
    seen.clear()
    policy.reset()
    assert not (policy.select_action(observation_to_lerobot(obs)) == seen[0][:, 0]).all(1).any()


def test_trains_and_evaluates(dataset, tmp_path):
    out = tmp_path / "run"
    flags = ["--config_path=policies/vsf-cpu.json", f"--dataset.root={dataset}",
             *(f"--policy.{k}={v}" for k, v in TINY.items()), f"--output_dir={out}", "--steps=3", "--batch_size=4",
             "--log_freq=1", "--save_freq=3"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 3 and all(np.isfinite(r["loss"]) and r["mask_mse"] > 0 for r in log)
    assert main(["eval", "--policy", str(out), "--episodes", "1", "--steps", "2", "--out", str(tmp_path / "e"),
                 "--planner", "population=8"]) == 0
    result = json.loads((tmp_path / "e" / "result.json").read_text())
    actions = np.array([a for episode in result["episodes"] for a in episode["actions"]])
    assert len(result["episodes"]) == 1 and np.all(np.abs(actions) <= 1)


def test_bad_fields_are_named():
    for field, value in (("width", 0), ("kernels", 0), ("kernel_size", 4), ("inputs", "rgbd"), ("inputs", "ir"),
                         ("sequence_length", 1), ("population", 1), ("elite_fraction", 1.5), ("stop_nc", 1.5),
                         ("mask_pick", "yes"), ("mask_weight", float("nan")), ("no_op_candidate", 1),
                         ("planner_returns", "max")):
        with pytest.raises(ValueError, match=field):
            VSFConfig(device="cpu", **{field: value})
    with pytest.raises(ValueError, match="--policy.kernels=0"):
        parse_train_flags(["--config_path=policies/vsf-cpu.json", "--dataset.root=x", "--policy.kernels=0"])


def test_the_preset_builds_at_the_sizes_its_page_states():
    preset = json.loads(open("policies/vsf-cpu.json").read())["policy"]
    assert preset.pop("type") == "vsf"
    config = VSFConfig(device="cpu", **preset)
    params = sum(p.numel() for p in VSFPolicy(config).parameters())
    assert (config.kernels, config.population, config.horizon) == (10, 200, 1) and 1e6 < params < 2e6
