"""Categorical latents (DreamerV2 style) in the shared RSSM: one-hot samples with straight-through
gradients, the categorical KL balancing, the fast planner path, and training."""

import numpy as np
import pytest
import torch
from torch.distributions import Categorical, kl_divergence

from clothflat.data.cache import build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.planet_clothpick.rssm import Transition, balanced_kl
from tests.policies.test_levers import TINY


def _transition():
    torch.manual_seed(0)
    return Transition(deter=16, stoch=4, hidden=16, action=4, embedding=32, min_std=0.1, latent="categorical",
                      classes=5)


def test_categorical_states_are_one_hot_with_straight_through_gradients():
    t = _transition()
    h, _ = t.initial(3, "cpu")
    state = t.posterior(h, torch.randn(3, 32))
    assert state.z.shape == (3, 20) and state.mean.shape == (3, 4, 5) and state.std.shape == (3, 0)
    groups = state.z.detach().view(3, 4, 5)
    assert torch.allclose(groups.sum(-1), torch.ones(3, 4)) and set(groups.unique().tolist()) <= {0.0, 1.0}
    mode = t.posterior(h, torch.randn(3, 32), sample=False)
    assert torch.equal(mode.z.detach().view(3, 4, 5).argmax(-1), mode.mean.argmax(-1))
    (state.z * torch.randn(3, 20)).sum().backward()
    assert float(t.posterior_out.weight.grad.abs().sum()) > 0  # through the one-hot sample


def test_categorical_kl_matches_torch_and_balances():
    t = _transition()
    h, _ = t.initial(6, "cpu")
    post, prior = t.posterior(h, torch.randn(6, 32)), t.prior(h)
    loss, value = balanced_kl(post, prior, alpha=0.8, free_nats=0.0)
    expected = kl_divergence(Categorical(logits=post.mean), Categorical(logits=prior.mean)).sum(-1).mean()
    assert float(value) == pytest.approx(float(expected.detach()), rel=1e-5) and float(value) > 0
    same, _ = balanced_kl(post, post, alpha=0.8, free_nats=0.0)
    assert float(same.detach()) == pytest.approx(0.0, abs=1e-6)


def test_categorical_fast_scorer_matches_the_plain_rollout(env):
    torch.manual_seed(0)
    policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", head="nc", latent="categorical", classes=4,
                                                         action_local=True, **TINY)).eval()
    obs, _ = env.reset(seed=2)
    encoded = policy.encode_observation(observation_to_lerobot(obs))
    state = policy.posterior(encoded)
    actions = torch.rand(30, 1, 4, generator=torch.Generator().manual_seed(1)) * 2 - 1
    model = policy.model
    inputs = model.action_input(actions, encoded)
    rolled = model.transition.imagine(state.h.expand(30, -1), state.z.expand(30, -1), inputs, sample=False)
    assert torch.allclose(policy.scorer(state, encoded).head(actions), model.head(rolled.features())[:, 0],
                          atol=1e-5)


def test_categorical_world_model_trains(dataset):
    torch.manual_seed(0)
    policy = PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", head="nc", latent="categorical", classes=4,
                                                         **TINY)).train()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-3)
    cache = build_cache(dataset, progress=False)
    losses = []
    for step in range(25):
        loss, terms = policy(cache_batch(cache, 4, 4, np.random.default_rng(step), ("rgb",)))
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(terms["observation"])
        assert np.isfinite(terms["kl_value"])
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])


@pytest.mark.parametrize("bad, match", [({"latent": "mixture"}, "latent='mixture'"), ({"classes": 1}, "classes=1")])
def test_bad_latent_fields_are_named(bad, match):
    with pytest.raises(ValueError, match=match):
        PlaNetClothPickConfig(device="cpu", **bad)
