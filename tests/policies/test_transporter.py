"""The Transporter-style imitation baseline: it learns a repeated batch, skips frames with no demonstration,
picks on the mask and acts within [-1, 1], stops on a flat mask, trains on chosen episodes through
`clothflat train` and evaluates through `clothflat eval`; bad fields are named; the preset builds small."""

import json

import numpy as np
import pytest
import torch

from clothflat.cli import main
from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.planning import on_mask
from clothflat.planning.cem import pixel_index
from clothflat.policies import TransporterConfig, TransporterPolicy
from clothflat.policies.transporter.modeling_transporter import pixel_grid
from clothflat.training.flags import parse_train_flags
from clothflat.training.stock import selected_episodes
from clothflat.training.train import train

TINY = dict(width=4, levels=2)
KEYS = ("rgb", "depth", "mask")


def _policy(**overrides):
    torch.manual_seed(0)
    return TransporterPolicy(TransporterConfig(device="cpu", **{**TINY, **overrides}))


def _batch(dataset, size=8):
    return cache_batch(build_cache(dataset, progress=False), size, 1, np.random.default_rng(0), KEYS)


def test_pixel_index_and_grid_agree_with_on_mask():
    cells = pixel_grid(8, 8).flatten(1).T
    assert torch.equal(pixel_index(cells, 8, 8), torch.arange(64))
    mask = torch.zeros(8, 8, dtype=torch.bool)
    mask[2, 5] = True
    assert on_mask(cells[[2 * 8 + 5]], mask).item() and int(on_mask(cells, mask).sum()) == 1
    assert pixel_index(torch.tensor([[1.0, 1.0], [-1.0, -1.0]]), 8, 8).tolist() == [63, 0]


def test_loss_falls_on_a_repeated_batch_and_skips_what_is_no_demonstration(dataset):
    batch = _batch(dataset)
    for key in ("next.stop", "next.mispick", "observation.is_terminal"):
        batch[key][:] = False
    policy = _policy(augment=False).train()
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-3)
    losses = []
    for _ in range(25):
        loss, info = policy(batch)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < losses[0] - 1.0 and info["demonstrations"] == 1.0, losses
    for i, key in enumerate(("next.stop", "next.mispick", "observation.is_terminal")):
        batch[key][i] = True
    assert policy(batch)[1]["demonstrations"] == 5 / 8
    batch["next.stop"][:] = True
    loss, info = policy(batch)  # nothing to imitate: zero, and still a graph
    loss.backward()
    assert float(loss.detach()) == 0.0 and info["demonstrations"] == 0.0


def test_picks_on_the_mask_within_bounds_and_stops_on_a_flat_mask(env):
    policy = _policy(stop_nc=None).eval()
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(4):
        mask = np.zeros((64, 64), bool)
        r, c = rng.integers(0, 60, 2)
        mask[r:r + 4, c:c + 4] = True
        action = policy.select_action(observation_to_lerobot({**obs, "mask": mask}))[0]
        assert action.shape == (4,) and bool(action.abs().max() <= 1)
        assert on_mask(action[None, :2], torch.from_numpy(mask)).item() and not policy.stopped
    policy.config.stop_nc, policy.config.stop_mask_scale = 0.5, 16.0 / 0.6  # 16 pixels read as NC 0.6
    action = policy.select_action(observation_to_lerobot({**obs, "mask": mask}))[0]
    assert policy.stopped and not on_mask(action[None, :2], torch.from_numpy(mask)).item()


def test_trains_on_chosen_episodes_and_evaluates(dataset, tmp_path):
    out = tmp_path / "run"
    flags = ["--config_path=policies/transporter-cpu.json", f"--dataset.root={dataset}",
             "--episode_policies=[corner-pull]", *(f"--policy.{k}={v}" for k, v in TINY.items()),
             f"--output_dir={out}", "--steps=3", "--batch_size=4", "--log_freq=1", "--save_freq=3"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 3 and all(np.isfinite(r["loss"]) and r["pick"] > 0 for r in log)
    saved = json.loads((out / "checkpoints" / "last" / "pretrained_model" / "train_config.json").read_text())
    assert saved["episode_policies"] == ["corner-pull"] and selected_episodes(dataset, ["corner-pull"])
    assert main(["eval", "--policy", str(out), "--episodes", "1", "--steps", "2", "--out", str(tmp_path / "e")]) == 0
    result = json.loads((tmp_path / "e" / "result.json").read_text())
    actions = np.array([a for episode in result["episodes"] for a in episode["actions"]])
    assert len(result["episodes"]) == 1 and np.all(np.abs(actions) <= 1)
    with pytest.raises(ValueError, match="nobody"):
        train(parse_train_flags([*flags[:2], "--episode_policies=[nobody]", f"--output_dir={tmp_path / 'r2'}"]),
              progress=False)


def test_bad_fields_are_named():
    for field, value in (("width", 0), ("levels", -1), ("inputs", "ir"), ("pick_sigma", float("nan")),
                         ("stop_nc", 1.5), ("mask_pick", "yes"), ("stop_mask_scale", 0)):
        with pytest.raises(ValueError, match=field):
            TransporterConfig(device="cpu", **{field: value})
    with pytest.raises(ValueError, match="--policy.width=0"):
        parse_train_flags(["--config_path=policies/transporter-cpu.json", "--dataset.root=x", "--policy.width=0"])
    with pytest.raises(ValueError, match="episode_policies"):
        parse_train_flags(["--dataset.root=x", "--policy.type=transporter", "--episode_policies=[\"\"]"])


def test_the_preset_builds_small():
    preset = json.loads(open("policies/transporter-cpu.json").read())
    policy = preset["policy"]
    assert policy.pop("type") == "transporter" and preset["episode_policies"] == ["oracle"]
    model = TransporterPolicy(TransporterConfig(device="cpu", **policy))
    params = sum(p.numel() for p in model.parameters())
    assert 100_000 < params and 2 * params < 2 * 2 ** 20  # float16 weights under 2 MiB
