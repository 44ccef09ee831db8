"""SLAC: its KL, gradient separation between the ELBO and SAC, training, save/load, both controllers."""

import json

import numpy as np
import pytest
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.eval.runner import make_actor
from clothflat.planning import on_mask
from clothflat.policies import SLACConfig, SLACPolicy
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images
from clothflat.policies.planet_clothpick.world_model import to_model_images
from clothflat.policies.slac.modeling_slac import gaussian_kl
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train

TINY = dict(z1=4, z2=8, hidden=16, cnn_depth=4, embedding=32, sac_hidden=16, sequence_length=4, population=64,
            iterations=3, optimizer_lr=1e-3)


def test_gaussian_kl_matches_torch():
    q = (torch.tensor([[0.3, -1.0]]), torch.tensor([[0.5, 2.0]]))
    p = (torch.tensor([[0.0, 0.5]]), torch.tensor([[1.0, 1.5]]))
    normal = torch.distributions.Normal
    expected = torch.distributions.kl_divergence(normal(*q), normal(*p)).sum(-1)
    assert torch.allclose(gaussian_kl(q, p), expected)


def test_sac_losses_do_not_reach_the_latent_model(dataset):
    batch = cache_batch(build_cache(dataset), 4, TINY["sequence_length"], np.random.default_rng(0), ("rgb",))
    torch.manual_seed(0)
    policy = SLACPolicy(SLACConfig(device="cpu", **TINY)).train()
    torch.manual_seed(1)
    loss, info = policy(dict(batch))
    loss.backward()
    full = {n: p.grad.clone() for n, p in policy.model.named_parameters()}
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in policy.actor.parameters())
    assert all(p.grad is not None for p in policy.critic.parameters())
    assert all(p.grad is None for p in policy.target.parameters())
    assert {"observation", "kl", "reward", "critic", "actor", "temperature_loss"} <= set(info)
    # the ELBO alone, from the same random stream, gives the same gradient to the latent model
    policy.zero_grad(set_to_none=True)
    actions = batch["action"].float()
    inputs = (to_model_images(batch_images(batch, ("rgb",)))["rgb"], actions,
              batch["next.reward"].float().reshape(actions.shape[:2]),
              ~batch["action_is_pad"].bool().reshape(actions.shape[:2]))
    torch.manual_seed(1)
    terms, _, _ = policy.model.loss(*inputs)
    (terms["observation"] + terms["kl"] + terms["reward"]).backward()
    for name, p in policy.model.named_parameters():
        assert torch.allclose(p.grad, full[name]), name


def test_slac_trains_saves_and_acts_with_both_controllers(dataset, env, tmp_path):
    flags = [f"--dataset.root={dataset}", "--policy.type=slac", "--policy.device=cpu",
             *(f"--policy.{k}={v}" for k, v in TINY.items()), f"--output_dir={tmp_path / 'run'}",
             "--steps=30", "--batch_size=8", "--log_freq=10", "--save_freq=30"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert log[-1]["observation"] < 0.8 * log[0]["observation"]
    assert all(np.isfinite([r["loss"], r["critic"], r["kl"]]).all() for r in log)
    folder = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    obs, info = env.reset(seed=2)
    for controller in ("actor", "cem"):
        first = [np.asarray(make_actor(str(folder), 0, controller=controller)(obs, info)) for _ in range(2)]
        assert first[0].shape == (4,) and np.all(np.abs(first[0]) <= 1) and np.array_equal(*first)
        if controller == "cem":
            assert on_mask(torch.from_numpy(first[0][None, :2]), torch.from_numpy(obs["mask"]))[0]
    projected = np.asarray(make_actor(str(folder), 0, mask_pick=True)(obs, info))
    assert on_mask(torch.from_numpy(projected[None, :2]), torch.from_numpy(obs["mask"]))[0]
    policy = SLACPolicy.from_pretrained(folder).eval()
    batch = observation_to_lerobot(obs)
    a1 = policy.select_action(batch)
    first = torch.cat(policy._belief, -1)
    policy.select_action(batch)  # the second step filters from the first belief and action
    assert a1.shape == (1, 4) and not torch.equal(torch.cat(policy._belief, -1), first)
    policy.reset()
    assert torch.equal(policy.select_action(batch), a1)


def test_a_stop_is_a_terminal_with_terminal_at_stop(dataset):
    batch = cache_batch(build_cache(dataset), 4, TINY["sequence_length"], np.random.default_rng(0), ("rgb",))
    batch["action_is_pad"][:] = False
    batch["next.stop"][:] = True
    other = dict(batch, **{"observation.images.rgb": batch["observation.images.rgb"].clone()})
    other["observation.images.rgb"][:, -1] = torch.rand_like(other["observation.images.rgb"][:, -1])
    for terminal in (True, False):
        torch.manual_seed(0)
        policy = SLACPolicy(SLACConfig(device="cpu", terminal_at_stop=terminal, **TINY)).train()
        critics = []
        for images in (batch, other):
            torch.manual_seed(1)
            critics.append(policy(dict(images))[1]["critic"])
        # the last frame reaches the critic only through the last step's bootstrap, which a terminal skips
        assert (critics[0] == critics[1]) == terminal, terminal


def test_bad_slac_fields_are_named():
    for field, value in (("controller", "sky"), ("z2", 0), ("sequence_length", 1), ("discount", -0.1),
                         ("sac_lr", 0.0), ("terminal_at_stop", "no"), ("mask_pick", None)):
        with pytest.raises(ValueError, match=field):
            SLACConfig(device="cpu", **{field: value})


def test_the_slac_presets_build():
    for name in ("slac", "slac-cpu"):
        policy = json.loads(open(f"policies/{name}.json").read())["policy"]
        assert policy.pop("type") == "slac"
        assert SLACConfig(device="cpu", **policy).z2 == 256
