"""SAC from pixels (DrQ-SAC, CURL-SAC): the losses reach only their own parameters, the critic learns,
save/load act identically, actions are valid, bad fields are named, the presets build."""

import json

import numpy as np
import pytest
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.eval.runner import make_actor
from clothflat.policies import PixelSACConfig, PixelSACPolicy
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

TINY = dict(filters=4, feature_dim=8, hidden=16)


def _policy(**overrides):
    torch.manual_seed(0)
    return PixelSACPolicy(PixelSACConfig(device="cpu", **{**TINY, **overrides})).train()


def _grads(policy, batch):
    policy.zero_grad(set_to_none=True)
    torch.manual_seed(1)
    loss, info = policy(dict(batch))
    loss.backward()
    return {name: p.grad for name, p in policy.named_parameters()}, info


@pytest.mark.parametrize("variant", ["drq", "curl"])
def test_each_loss_reaches_only_its_own_parameters(dataset, variant):
    batch = cache_batch(build_cache(dataset), 8, 2, np.random.default_rng(0), ("rgb",))
    policy = _policy(variant=variant)
    grads, info = _grads(policy, batch)
    assert all(grads[n] is None for n in grads if n.startswith("target."))  # targets only follow
    assert grads["log_temperature"] is not None and all(
        grads[n] is not None and grads[n].abs().sum() > 0 for n in grads if n.startswith(("actor.", "critic.")))
    assert {"critic", "actor", "temperature_loss"} <= set(info) and ("curl" in info) == (variant == "curl")
    # the actor's loss reaches neither the critic nor the encoder: without it their gradients are the same
    actor = policy.actor
    policy.actor = type(actor)(8, 16)
    policy.actor.load_state_dict(actor.state_dict())
    policy.actor.requires_grad_(False)
    frozen_actor, _ = _grads(policy, batch)
    for name in grads:
        if name.startswith("critic."):
            assert torch.allclose(grads[name], frozen_actor[name]), name


def test_targets_follow_the_online_networks_by_their_rates(dataset):
    policy = _policy(critic_tau=0.5, encoder_tau=0.25)
    with torch.no_grad():
        for p in policy.critic.parameters():
            p.add_(1.0)
    before = {n: p.clone() for n, p in policy.target.named_parameters()}
    policy._follow_targets()
    for name, p in policy.target.named_parameters():
        online = dict(policy.critic.named_parameters())[name]
        tau = 0.25 if name.startswith("encoder.") else 0.5
        assert torch.allclose(p, before[name] + tau * (online - before[name])), name


def test_sac_trains_and_acts_identically_after_loading(dataset, env, tmp_path):
    flags = [f"--dataset.root={dataset}", "--policy.type=pixel_sac", "--policy.device=cpu",
             *(f"--policy.{k}={v}" for k, v in TINY.items()), f"--output_dir={tmp_path / 'run'}",
             "--steps=40", "--batch_size=16", "--log_freq=10", "--save_freq=40"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert log[-1]["critic"] < log[0]["critic"] and all(np.isfinite(r["loss"]) for r in log)
    folder = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    obs, info = env.reset(seed=4)
    a = np.asarray(make_actor(str(folder), 0)(obs, info))
    loaded = PixelSACPolicy.from_pretrained(folder).eval()
    b = loaded.select_action(observation_to_lerobot(obs))[0].numpy()
    assert a.shape == (4,) and np.all(np.abs(a) <= 1) and np.array_equal(a, b)


def test_bad_sac_fields_are_named():
    for field, value in (("variant", "ppo"), ("discount", 1.5), ("hidden", 0), ("temperature_lr", float("nan"))):
        with pytest.raises(ValueError, match=field):
            PixelSACConfig(device="cpu", **{field: value})


def test_the_sac_presets_build():
    for name in ("drq-sac", "drq-sac-cpu", "curl-sac", "curl-sac-cpu"):
        policy = json.loads(open(f"policies/{name}.json").read())["policy"]
        assert policy.pop("type") == "pixel_sac"
        assert PixelSACConfig(device="cpu", **policy).variant == name.split("-")[0]
