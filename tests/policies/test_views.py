"""The view ensemble: scoring a candidate under the image symmetries that training augments with."""

import pytest
import torch

from clothflat.data.augment import VIEWS, transform_action, transform_image
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy

TINY = dict(cnn_depth=8, embedding=256, deter=32, stoch=8, hidden=32, sequence_length=4, population=300,
            iterations=6, head="nc", action_local=True)


def _policy(**overrides):
    torch.manual_seed(0)
    return PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **{**TINY, **overrides})).eval()


def _transformed(batch: dict, k: int, flip: bool) -> dict:
    return {key: transform_image(v, k, flip) if key.startswith("observation.images.") else v
            for key, v in batch.items()}


def _actions(n=64, seed=0):
    return torch.rand(n, 1, 4, generator=torch.Generator().manual_seed(seed)) * 2 - 1


@pytest.fixture
def batch(env):
    obs, _ = env.reset(seed=4)
    return observation_to_lerobot(obs)


@torch.no_grad()
def test_views_encode_the_transformed_observation_and_score_the_mean(batch):
    policy = _policy(views=4)
    encoded = policy.encode_observation(batch, 4)
    assert encoded.embed.shape[:2] == (4, 1) and all(m.shape[0] == 4 for m in encoded.maps)
    score = policy.view_scorer(policy.posterior(encoded), encoded)
    actions = _actions()
    expected = []
    for k, flip in VIEWS[:4]:
        alone = policy.encode_observation(_transformed(batch, k, flip))
        expected.append(policy.scorer(policy.posterior(alone), alone)(transform_action(actions, k, flip)))
    expected = torch.stack(expected)
    assert torch.allclose(score(actions), expected.mean(0), atol=1e-5)
    assert float(expected.std(0).max()) > 1e-4  # the views disagree: the ensemble is not a no-op
    pessimist = _policy(views=4, view_pessimism=2.0)
    low = pessimist.view_scorer(pessimist.posterior(encoded), encoded)(actions)
    assert torch.allclose(low, expected.mean(0) - 2.0 * expected.std(0, unbiased=False), atol=1e-5)


@pytest.mark.parametrize("symmetry", [(1, False), (0, True), (3, True)])
@torch.no_grad()
def test_all_eight_views_make_the_score_invariant_to_the_symmetries(batch, symmetry):
    policy = _policy(views=8)
    actions = _actions()

    def scores(b, a):
        encoded = policy.encode_observation(b, 8)
        return policy.view_scorer(policy.posterior(encoded), encoded)(a)

    original = scores(batch, actions)
    moved = scores(_transformed(batch, *symmetry), transform_action(actions, *symmetry))
    assert torch.allclose(original, moved, atol=1e-5)
    single = _policy(views=1)
    enc, enc_moved = single.encode_observation(batch), single.encode_observation(_transformed(batch, *symmetry))
    one = single.scorer(single.posterior(enc), enc)(actions)
    one_moved = single.scorer(single.posterior(enc_moved), enc_moved)(transform_action(actions, *symmetry))
    assert not torch.allclose(one, one_moved, atol=1e-4)  # one view alone is not invariant


def test_view_ensemble_acts_deterministically_with_one_belief_per_view(batch):
    policy = _policy(views=4)
    first = [policy.select_action(batch) for _ in range(2)]
    assert policy._belief.h.shape[0] == 4 and policy._last_input.shape[0] == 4
    policy.reset()
    again = [policy.select_action(batch) for _ in range(2)]
    assert all(torch.equal(a, b) for a, b in zip(first, again))
    assert all(a.shape == (1, 4) and bool((a.abs() <= 1).all()) for a in first)


def test_one_view_plans_exactly_as_without_the_ensemble(batch):
    plain, one = _policy(), _policy(views=1, view_pessimism=3.0)  # pessimism has no spread to act on
    assert all(torch.equal(plain.select_action(batch), one.select_action(batch)) for _ in range(2))


def test_stop_rule_reads_the_mean_over_views(batch):
    policy = _policy(views=4, stop_gain=0.005, stop_nc=0.9)
    last = policy.model.head[-1]
    with torch.no_grad():  # every view predicts NC 0.99 and no mis-pick: nothing gains
        last.weight.zero_()
        last.bias.copy_(torch.tensor([0.99, -20.0]))
    policy.select_action(batch)
    assert policy.stopped
