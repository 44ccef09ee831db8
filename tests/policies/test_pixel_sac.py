"""SAC and IQL from pixels (DrQ-SAC, CURL-SAC, IQL): the losses reach only their own parameters, the critic
learns, save/load act identically, actions are valid, a stop is a terminal with `terminal_at_stop`, picks are
projected onto the mask with `mask_pick`, bad fields are named, the presets build."""

import json

import numpy as np
import pytest
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.eval.runner import make_actor
from clothflat.planning import on_mask, onto_mask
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


def test_iql_losses_reach_their_own_parameters_and_no_temperature(dataset):
    batch = cache_batch(build_cache(dataset), 8, 2, np.random.default_rng(0), ("rgb",))
    policy = _policy(variant="iql")
    grads, info = _grads(policy, batch)
    assert {"critic", "value", "actor", "advantage", "q"} <= set(info) and "temperature_loss" not in info
    assert grads["log_temperature"] is None and all(grads[n] is None for n in grads if n.startswith("target."))
    assert all(grads[n] is not None and grads[n].abs().sum() > 0 for n in grads if n.startswith(("actor.", "value.")))
    # the value and actor losses read detached features: without them the encoder's gradient is the critic's
    policy.value.requires_grad_(False), policy.actor.requires_grad_(False)
    critic_only, _ = _grads(policy, batch)
    for name in grads:
        if name.startswith("critic.encoder."):
            assert torch.allclose(grads[name], critic_only[name]), name


@pytest.mark.parametrize("variant", ["drq", "iql"])
def test_a_stop_is_a_terminal_with_terminal_at_stop(dataset, variant):
    batch = cache_batch(build_cache(dataset), 8, 2, np.random.default_rng(0), ("rgb",))
    batch["action_is_pad"][:] = False
    batch["next.stop"][:] = True
    other = dict(batch, **{"observation.images.rgb": batch["observation.images.rgb"].clone()})
    other["observation.images.rgb"][:, 1] = torch.rand_like(other["observation.images.rgb"][:, 1])
    for terminal in (True, False):
        policy = _policy(variant=variant, terminal_at_stop=terminal)
        torch.manual_seed(1)
        critic = policy(dict(batch))[1]["critic"]
        torch.manual_seed(1)
        critic_other = policy(other)[1]["critic"]
        # the next frame reaches the target only through the bootstrap, which a terminal does not take
        assert (critic == critic_other) == terminal, (variant, terminal)


def test_picks_are_projected_onto_the_mask_with_the_drag_kept(env):
    mask = torch.zeros(8, 8, dtype=torch.bool)
    mask[2, 5] = True  # the pixel whose centre is (0.375, -0.375)
    action = torch.tensor([[0.9, -0.9, 0.5, 0.0], [0.375, -0.375, -0.5, 0.5]])
    projected = onto_mask(action, mask)
    assert torch.allclose(projected[0], torch.tensor([0.375, -0.375, -0.025, 0.525]))
    assert torch.equal(projected[1], action[1]) and torch.equal(onto_mask(action, torch.zeros(8, 8, dtype=bool)), action)
    policy = _policy(mask_pick=True).eval()
    obs, _ = env.reset(seed=4)
    picked = policy.select_action(observation_to_lerobot(obs))
    assert on_mask(picked[:, :2], torch.from_numpy(obs["mask"])).item() and bool(picked.abs().max() <= 1)


def test_the_critic_chooses_the_best_of_the_actor_and_on_cloth_candidates(env, monkeypatch):
    policy = _policy(mask_pick=True, critic_candidates=16, critic_drag=0.3).eval()
    obs, _ = env.reset(seed=4)
    batch = observation_to_lerobot(obs)
    mask = torch.from_numpy(obs["mask"])
    seen = []

    def q(features, action):  # Q = the place's x: the critic wants the cloth dragged right
        seen.append(action.clone())
        return action[:, 2:3], action[:, 2:3] + 1.0

    monkeypatch.setattr(policy.critic, "q", q)
    policy.reset()
    chosen = policy.select_action(batch)
    shown = seen[-1]
    assert len(shown) == 17 and torch.equal(chosen[0], shown[shown[:, 2].argmax()])
    drags = shown[1:, 2:] - shown[1:, :2]
    assert bool(on_mask(shown[:, :2], mask).all()) and bool(shown.abs().max() <= 1)
    assert bool(drags.abs().max() <= 0.3 + 1e-6)
    policy.reset()
    assert torch.equal(policy.select_action(batch), chosen)  # the same stream after a reset
    policy.config.critic_candidates = 0
    assert torch.equal(policy.select_action(batch), shown[:1])  # the actor's own (projected) action


def test_bad_sac_fields_are_named():
    for field, value in (("variant", "ppo"), ("discount", 1.5), ("hidden", 0), ("temperature_lr", float("nan")),
                         ("expectile", 1.5), ("iql_beta", 0), ("terminal_at_stop", "yes"), ("mask_pick", 1),
                         ("critic_candidates", -1), ("critic_drag", 3.0)):
        with pytest.raises(ValueError, match=field):
            PixelSACConfig(device="cpu", **{field: value})


def test_the_sac_presets_build():
    for name in ("drq-sac", "drq-sac-cpu", "curl-sac", "curl-sac-cpu", "iql-cpu"):
        policy = json.loads(open(f"policies/{name}.json").read())["policy"]
        assert policy.pop("type") == "pixel_sac"
        config = PixelSACConfig(device="cpu", **policy)
        assert config.variant == name.split("-")[0]
        assert config.terminal_at_stop == config.mask_pick == (config.variant == "iql")  # IQL: the fair protocol
