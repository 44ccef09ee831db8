"""The planner's fast path scores candidates as the plain path does: all views in one pass against one view
after another (float tolerance), and bfloat16 against float32 (bfloat16's tolerance). Speed itself is
measured by benchmarks/bench_planner.py --shipped, not here."""

import pytest
import torch

from clothflat.data.augment import VIEWS, transform_action
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import OneStepScorer, mlp_weights
from tests.policies.test_views import _actions, batch  # noqa: F401 - batch is a fixture

SHIPPED_LIKE = dict(cnn_depth=8, embedding=256, deter=32, stoch=8, hidden=32, sequence_length=4, population=300,
                    iterations=6, head="nc", head_layers=5, action_local=True, views=8, planner_objective="gain",
                    large_move_cost=0.03, stop_gain=1.0, stop_mask_scale=1340.0)


def _policy(**overrides):
    torch.manual_seed(0)
    return PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **{**SHIPPED_LIKE, **overrides})).eval()


def _belief(policy, batch):
    encoded = policy.encode_observation(batch, policy.config.views)
    return policy.posterior(encoded), encoded


def _plain_scores(policy, state, encoded, actions):
    """The plain path: each view's own single-belief scorer, one after another, then the mean."""
    per_view = [policy.scorer(state.row(g), encoded.row(g))(a) for g, a in enumerate(policy.in_views(actions))]
    return torch.stack(per_view).mean(0)


@pytest.mark.parametrize("overrides", [{}, {"latent": "categorical", "classes": 4}, {"planner_objective": "paper", "large_move_cost": 0.0},
                                       {"views": 1}])
@torch.no_grad()
def test_one_pass_over_the_views_scores_as_one_view_after_another(batch, overrides):
    policy = _policy(**overrides)
    state, encoded = _belief(policy, batch)
    actions = _actions(200)
    fast = policy.view_scorer(state, encoded)(actions)
    assert fast.shape == (200,) and fast.dtype == torch.float32
    assert torch.allclose(fast, _plain_scores(policy, state, encoded, actions), atol=1e-6)


@torch.no_grad()
def test_view_heads_of_the_stop_rule_are_each_views_own(batch):
    policy = _policy()
    state, encoded = _belief(policy, batch)
    actions = _actions(5)
    heads = policy.view_heads(state, encoded, actions)
    assert heads.shape == (8, 5, 2)
    for g, a in enumerate(policy.in_views(actions)):
        alone = OneStepScorer(policy.model, state.row(g), encoded.row(g), None).head(a)
        assert torch.allclose(heads[g], alone, atol=1e-6)


@torch.no_grad()
def test_bf16_scores_are_float32_close_to_fp32_and_keep_their_order(batch):
    fp32, bf16 = _policy(), _policy(planner_dtype="bf16")
    state, encoded = _belief(fp32, batch)
    actions = _actions(500)
    exact = fp32.view_scorer(state, encoded)(actions)
    rough = bf16.view_scorer(state, encoded)(actions)
    assert rough.dtype == torch.float32
    assert float((rough - exact).abs().max()) < 0.02 * float(exact.abs().max())
    assert float(torch.corrcoef(torch.stack([rough, exact]))[0, 1]) > 0.99
    assert len(torch.unique(rough)) > 0.9 * len(rough)  # float32 outputs: scores rarely tie


@torch.no_grad()
def test_bf16_plans_on_the_cloth_deterministically(batch):
    policy = _policy(planner_dtype="bf16", stop_gain=None)
    first = policy.select_action(batch)
    policy.reset()
    assert torch.equal(first, policy.select_action(batch))
    assert first.dtype == torch.float32 and first.shape == (1, 4) and bool(first.abs().max() <= 1)


def test_mlp_weights_casts_all_but_the_last_layer_and_refuses_other_heads():
    policy = _policy()
    weights = mlp_weights(policy.model.head, torch.bfloat16)
    assert len(weights) == 5 and {w.dtype for w, _ in weights[:-1]} == {torch.bfloat16}
    assert weights[-1][0].dtype == torch.float32
    with pytest.raises(ValueError, match="linear layers and ReLUs"):
        mlp_weights(torch.nn.Sequential(torch.nn.Linear(2, 2), torch.nn.Tanh(), torch.nn.Linear(2, 1)), torch.bfloat16)


@pytest.mark.parametrize("horizon", [1, 2])
@torch.no_grad()
def test_view_screen_scores_the_first_views_best_in_all_views_and_refuses_the_rest(batch, horizon):
    local = {"action_local": horizon == 1}
    full, screening = _policy(horizon=horizon, **local), _policy(horizon=horizon, view_screen=40, **local)
    state, encoded = _belief(full, batch)
    actions = _actions(200)
    if horizon == 2:
        actions = torch.cat([actions, _actions(200, seed=1)], dim=1)
    exact = full.view_scorer(state, encoded)(actions)
    screened = screening.view_scorer(state, encoded)(actions)
    first = full.scorer(state.row(0), encoded.row(0))(actions)  # the first view (the observation as seen)
    kept = torch.isfinite(screened)
    assert int(kept.sum()) == 40
    assert set(torch.nonzero(kept)[:, 0].tolist()) == set(torch.topk(first, 40).indices.tolist())
    assert torch.allclose(screened[kept], exact[kept], atol=1e-6)
    assert not bool(torch.isfinite(screened[~kept]).any()) and bool((screened[~kept] < 0).all())
    few = actions[:30]  # no more samples than it keeps: the full score itself
    assert torch.allclose(screening.view_scorer(state, encoded)(few), exact[:30], atol=1e-6)


@torch.no_grad()
def test_view_screen_plans_on_the_cloth_deterministically_and_refuses_fewer_than_the_elites(batch):
    policy = _policy(view_screen=40, elite_fraction=0.05, stop_gain=None)
    first = policy.select_action(batch)
    samples, elites = policy.last_plan_trace[-1]
    assert len(elites) == 15 and len(samples) > 40  # 300 x 0.05 elites, chosen among the screened 40
    policy.reset()
    assert torch.equal(first, policy.select_action(batch))
    with pytest.raises(ValueError, match="view_screen=10 keeps fewer samples than CEM's 15 elites"):
        PlaNetClothPickConfig(**{**SHIPPED_LIKE, "elite_fraction": 0.05, "view_screen": 10})
    with pytest.raises(ValueError, match="view_screen=-1 must be an integer"):
        PlaNetClothPickConfig(**{**SHIPPED_LIKE, "view_screen": -1})


@pytest.mark.parametrize("views", [2, 4, 8])
def test_in_views_is_transform_action_in_each_view_exactly(views):
    policy = _policy(views=views)
    for shape in [(300, 4), (5, 3, 4)]:
        actions = torch.rand(*shape, generator=torch.Generator().manual_seed(views)) * 2 - 1
        expected = torch.stack([transform_action(actions, *view) for view in VIEWS[:views]])
        assert torch.equal(policy.in_views(actions), expected)
