"""The Dreamer baseline: returns, gradient separation, training, save/load, both controllers, config checks."""

import json

import numpy as np
import pytest
import torch

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.eval.runner import make_actor
from clothflat.planning import on_mask
from clothflat.policies import DreamerConfig, DreamerPolicy, PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.dreamer.modeling_dreamer import lambda_returns
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train
from tests.policies.test_planet_clothpick import TINY

DREAMER = dict(TINY, actor_hidden=16, value_hidden=16, imagination_horizon=3)


def _dreamer(**overrides):
    torch.manual_seed(0)
    return DreamerPolicy(DreamerConfig(device="cpu", **{**DREAMER, **overrides}))


def test_lambda_returns_interpolate_between_one_step_and_monte_carlo():
    rewards = torch.tensor([[1.0, 2.0, 3.0]])
    values = torch.tensor([[10.0, 20.0, 30.0, 40.0]])
    one_step = lambda_returns(rewards, values, 0.5, 0.0)
    assert torch.allclose(one_step, rewards + 0.5 * values[:, 1:])
    monte_carlo = lambda_returns(rewards, values, 0.5, 1.0)
    assert torch.allclose(monte_carlo, torch.tensor([[1 + 0.5 * 2 + 0.25 * 3 + 0.125 * 40,
                                                      2 + 0.5 * 3 + 0.25 * 40, 3 + 0.5 * 40]]))


def test_actor_and_value_losses_leave_the_world_model_gradient_unchanged(dataset):
    batch = cache_batch(build_cache(dataset), 4, DREAMER["sequence_length"], np.random.default_rng(0), ("rgb",))
    dreamer = _dreamer().train()
    planet = PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **TINY)).train()
    planet.model.load_state_dict(dreamer.model.state_dict())
    for policy in (planet, dreamer):
        torch.manual_seed(3)
        loss, info = policy(dict(batch))
        loss.backward()
    for (name, a), (_, b) in zip(planet.model.named_parameters(), dreamer.model.named_parameters()):
        assert a.grad is not None and torch.equal(a.grad, b.grad), name
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in dreamer.actor.parameters())
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in dreamer.value.parameters())
    assert {"actor", "value", "imagined_return"} <= set(info)


def test_dreamer_trains_saves_and_acts_through_the_eval_runner(dataset, env, tmp_path):
    flags = [f"--dataset.root={dataset}", "--policy.type=dreamer", "--policy.device=cpu",
             *(f"--policy.{k}={v}" for k, v in DREAMER.items()), f"--output_dir={tmp_path / 'run'}",
             "--steps=30", "--batch_size=8", "--log_freq=10", "--save_freq=30"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (tmp_path / "run" / "train_log.jsonl").read_text().splitlines()]
    assert log[-1]["observation"] < 0.8 * log[0]["observation"]
    assert all(np.isfinite([r["loss"], r["actor"], r["value"]]).all() for r in log)
    folder = tmp_path / "run" / "checkpoints" / "last" / "pretrained_model"
    policy = DreamerPolicy.from_pretrained(folder).eval()
    obs, info = env.reset(seed=1)
    actions = []
    for controller in ("actor", "cem"):
        actor = make_actor(str(folder), 0, controller=controller)
        assert isinstance(actor.policy, DreamerPolicy)
        action = np.asarray(actor(obs, info))
        assert action.shape == (4,) and np.all(np.abs(action) <= 1)
        actions.append(action)
    # the actor's mode is deterministic and the loaded policy reproduces it
    policy.reset()
    mode = policy.select_action(observation_to_lerobot(obs))[0].numpy()
    assert np.array_equal(mode, actions[0])
    assert on_mask(torch.from_numpy(actions[1][None, :2]), torch.from_numpy(obs["mask"]))[0]
    projected = np.asarray(make_actor(str(folder), 0, mask_pick=True)(obs, info))
    assert on_mask(torch.from_numpy(projected[None, :2]), torch.from_numpy(obs["mask"]))[0]


def test_bad_dreamer_fields_are_named():
    for field, value in (("controller", "sky"), ("discount", 2.0), ("imagination_horizon", 0),
                         ("actor_lr", -1.0), ("action_local", True), ("mask_pick", "yes")):
        with pytest.raises(ValueError, match=field):
            DreamerConfig(device="cpu", **{field: value})


def test_the_presets_build_dreamer_models():
    for name in ("dreamer-normal", "dreamer-normal-cpu", "dreamer-categorical", "dreamer-categorical-cpu"):
        policy = json.loads(open(f"policies/{name}.json").read())["policy"]
        assert policy.pop("type") == "dreamer"
        config = DreamerConfig(device="cpu", **policy)
        assert config.latent == ("categorical" if "categorical" in name else "gaussian")
