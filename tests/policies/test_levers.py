"""The learning bar's levers: action-local and Fourier conditioning, and the stop rule."""

import numpy as np
import pytest
import torch

from clothflat.cli import key_values
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.env import load_states
from clothflat.eval.evaluate import evaluate
from clothflat.planning import on_mask
from clothflat.policies.planet_clothpick import PlaNetClothPickConfig, PlaNetClothPickPolicy
from clothflat.policies.planet_clothpick.configuration_planet_clothpick import acting_settings
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import edge_band
from clothflat.policies.pretrained import acting_words, resolve_pretrained
from clothflat.policies.planet_clothpick.rssm import conv_grid, fourier_features, sample_points
from clothflat.policies.planet_clothpick.world_model import ranking_loss

TINY = dict(cnn_depth=8, embedding=256, deter=32, stoch=8, hidden=32, sequence_length=4, population=300,
            iterations=6, overshooting_warmup=1)


def _policy(**overrides):
    torch.manual_seed(0)
    return PlaNetClothPickPolicy(PlaNetClothPickConfig(device="cpu", **{**TINY, **overrides}))


@pytest.mark.parametrize("layer, size", [(1, 31), (2, 14)])
def test_conv_grid_lands_on_the_cell_centred_on_the_pixel(layer, size):
    # cell k after `layer` 4x4 stride-2 convs is centred on input coordinate 2^layer k + c (c = 2, 5)
    centre = {1: lambda k: 2 * k + 2, 2: lambda k: 4 * k + 5}[layer]
    k = torch.arange(size, dtype=torch.float64)
    x = centre(k) / 32 - 1  # pixel-space coordinate of that input point
    assert torch.allclose(conv_grid(x, layer, size), 2 * k / (size - 1) - 1, atol=1e-9)


def test_sample_points_reads_the_cell_under_a_point():
    # a map whose value is the column index in channel 0 and the row index in channel 1
    size = 14
    cols = torch.arange(size, dtype=torch.float32).expand(size, size)
    fmap = torch.stack([cols, cols.T])[None]  # (1, 2, 14, 14)
    x, y = (4 * 3 + 5) / 32 - 1, (4 * 9 + 5) / 32 - 1  # centres of column 3 and row 9
    out = sample_points([torch.zeros(1, 1, 31, 31), fmap], torch.tensor([[[x, y]]]))
    assert out.shape == (1, 1, 3) and torch.allclose(out[0, 0, 1:], torch.tensor([3.0, 9.0]), atol=1e-5)


def test_fourier_features_shape_and_values():
    x = torch.tensor([[0.25, -0.5, 0.0, 1.0]])
    f = fourier_features(x, 3)
    assert f.shape == (1, 24)
    assert torch.allclose(f[0, 0], torch.sin(torch.tensor(0.25 * np.pi)))  # k = 0 of the first coordinate
    assert torch.allclose(f[0, 12], torch.cos(torch.tensor(0.25 * np.pi)))


@pytest.mark.parametrize("lever", [{"action_local": True}, {"action_fourier": 4},
                                   {"action_local": True, "action_fourier": 2}])
def test_conditioned_fast_scorer_matches_the_plain_transition(env, lever):
    policy = _policy(head="nc", **lever).eval()
    model = policy.model
    width = 4 + 8 * lever.get("action_fourier", 0) + (2 * 3 * 8 if lever.get("action_local") else 0)
    assert model.transition.embed_state_action.in_features == 8 + width  # stoch + action input
    obs, _ = env.reset(seed=1)
    encoded = policy.encode_observation(observation_to_lerobot(obs))
    state = policy.posterior(encoded)
    actions = torch.rand(40, 1, 4, generator=torch.Generator().manual_seed(0)) * 2 - 1
    inputs = model.action_input(actions, encoded)
    assert inputs.shape == (40, 1, width)
    assert torch.equal(inputs, model.action_input(actions, encoded))  # deterministic
    rolled = model.transition.imagine(state.h.expand(40, -1), state.z.expand(40, -1), inputs, sample=False)
    scorer = policy.scorer(state, encoded)
    assert torch.allclose(scorer.head(actions), model.head(rolled.features())[:, 0], atol=1e-5)
    if lever.get("action_local"):  # different picks read different features: the score depends on them
        moved = actions.clone()
        moved[:, 0, :2] = -moved[:, 0, :2]
        assert not torch.allclose(model.action_input(moved, encoded)[..., 4:], inputs[..., 4:])


def test_action_local_trains_the_encoder_through_the_transition(dataset):
    from clothflat.data.cache import build_cache, cache_batch

    policy = _policy(head="nc", action_local=True, observation_scale=0.0, kl_scale=0.0,
                     overshooting_kl_scale=0.0, reward_scale=0.0, prior_reward_scale=1.0).train()
    batch = cache_batch(build_cache(dataset, progress=False), 2, 4, np.random.default_rng(0), ("rgb",))
    loss, terms = policy(batch)
    loss.backward()
    # only the prior head loss is on: the encoder learns through the embedding and the action features
    assert np.isfinite(terms["prior_reward"])
    assert float(policy.model.encoder.convs[0].weight.grad.abs().sum()) > 0


def test_pick_map_learns_the_nc_change_at_the_pick_pixel(dataset):
    from clothflat.data.cache import build_cache, cache_batch

    policy = _policy(head="nc", pick_map_scale=1.0, observation_scale=0.0, kl_scale=0.0,
                     overshooting_kl_scale=0.0, reward_scale=0.0, prior_reward_scale=0.0).train()
    batch = cache_batch(build_cache(dataset, progress=False), 4, 4, np.random.default_rng(0), ("rgb",))
    loss, terms = policy(batch)
    loss.backward()
    # the pick-map loss alone trains the map's conv and, through the feature map, the encoder
    assert terms["pick_map"] > 0 and float(loss.detach()) == pytest.approx(terms["pick_map"], rel=1e-5)
    assert float(policy.model.pick_head.weight.grad.abs().sum()) > 0
    assert float(policy.model.encoder.convs[0].weight.grad.abs().sum()) > 0
    assert policy.model.transition.prior_out.weight.grad is None or \
        float(policy.model.transition.prior_out.weight.grad.abs().sum()) == 0


def test_pick_map_cells_are_the_map_read_at_their_centres(env):
    policy = _policy(pick_map_scale=1.0).eval()
    obs, _ = env.reset(seed=3)
    encoded = policy.encode_observation(observation_to_lerobot(obs))
    cells, gains = policy.model.pick_gain_cells(encoded)
    assert cells.shape == (14 * 14, 2) and gains.shape == (14 * 14,)
    read = policy.model.pick_gain(encoded, cells[None, None])  # bilinear reads at the centres: the cells' values
    assert read.shape == (1, 1, 14 * 14) and torch.allclose(read[0, 0], gains, atol=1e-5)


def test_pick_map_seeds_cem_at_the_best_cell_on_the_mask(env):
    policy = _policy(pick_map_scale=1.0, pick_seed_std=0.05, iterations=1).eval()
    obs, _ = env.reset(seed=3)
    batch = observation_to_lerobot(obs)
    mask = torch.from_numpy(obs["mask"])
    cells, gains = policy.model.pick_gain_cells(policy.encode_observation(batch))
    on = on_mask(cells, mask)
    best = cells[torch.argmax(torch.where(on, gains, torch.full_like(gains, -float("inf"))))]
    policy.reset()
    policy.select_action(batch)
    samples, _ = policy.last_plan_trace[0]
    picks = samples[:, 0, :2]
    # the first iteration samples around the seed (its mean shifted where the mask cuts the Gaussian off),
    # not over the whole view
    assert on_mask(best[None], mask)[0] and float((picks - best).abs().max()) < 5 * 0.05
    assert float(picks.std(0).max()) < 0.07
    assert float(samples[:, 0, 2:].std(0).min()) > 0.3  # the place is sampled as before


def test_pick_map_without_a_seed_std_leaves_cem_unseeded(env):
    # pick_seed_std=None: the map is trained but CEM starts from the whole view (separates the seeding's
    # effect from the map loss's)
    policy = _policy(pick_map_scale=1.0, pick_seed_std=None, iterations=1).eval()
    obs, _ = env.reset(seed=3)
    policy.reset()
    policy.select_action(observation_to_lerobot(obs))
    samples, _ = policy.last_plan_trace[0]
    assert float(samples[:, 0, :2].std(0).min()) > 0.15


@pytest.mark.parametrize("bad, match", [
    ({"action_fourier": -1}, "action_fourier=-1"),
    ({"action_local": True, "horizon": 2}, "horizon=2"),
    ({"head": "nc", "stop_gain": float("nan")}, "stop_gain=nan"),
    ({"head": "nc", "stop_gain": 3.0}, "stop_gain=3.0"),
    ({"stop_gain": 0.01}, "head='reward'"),
    ({"stop_nc": 1.5}, "stop_nc=1.5"),
    ({"head": "nc", "stop_gain": 1.0, "stop_mask_scale": 0.0}, "stop_mask_scale=0.0"),
    ({"head": "nc", "stop_gain": 1.0, "stop_mask_scale": float("nan")}, "stop_mask_scale=nan"),
    ({"head": "nc", "stop_gain": 1.0, "stop_mask_scale": True}, "stop_mask_scale=True"),
    ({"head": "nc", "ranking_scale": -1.0}, "ranking_scale=-1.0"),
    ({"head": "nc", "ranking_scale": float("inf")}, "ranking_scale=inf"),
    ({"ranking_scale": 1.0}, "head='reward'"),
    ({"head": "nc", "ranking_loss": "softmax"}, "ranking_loss='softmax'"),
    ({"head": "nc", "planner_objective": "coverage"}, "planner_objective='coverage'"),
    ({"planner_objective": "gain"}, "head='reward'"),
    ({"head": "nc", "planner_objective": "gain", "large_move_cost": -0.1}, "large_move_cost=-0.1"),
    ({"head": "nc", "planner_objective": "gain", "large_move_cost": float("nan")}, "large_move_cost=nan"),
    ({"head": "nc", "planner_objective": "gain", "large_move_cost": True}, "large_move_cost=True"),
    ({"head": "nc", "large_move_cost": 0.1}, "large_move_cost=0.1"),
    ({"large_move_nc": 1.5}, "large_move_nc=1.5"),
    ({"large_move_nc": None}, "large_move_nc=None"),
    ({"pick_map_scale": -1.0}, "pick_map_scale=-1.0"),
    ({"pick_map_scale": 1.0, "pick_seed_std": 0.0}, "pick_seed_std=0.0"),
    ({"views": 3}, "views=3"),
    ({"pick_edge": -1}, "pick_edge=-1"),
    ({"pick_edge": 2, "mask_source": "none"}, "pick_edge=2"),
    ({"views": True}, "views=True"),
    ({"view_pessimism": -1.0}, "view_pessimism=-1.0"),
    ({"view_pessimism": float("nan")}, "view_pessimism=nan"),
    ({"view_pessimism": True}, "view_pessimism=True"),
    ({"pick_map_scale": float("inf")}, "pick_map_scale=inf"),
    ({"stop_nc": True}, "stop_nc=True"),
    ({"head": "nc", "stop_gain": float("nan")}, "stop_gain=nan"),
    ({"population": True}, "population=True"),
])
def test_bad_lever_values_are_refused_by_name(bad, match):
    with pytest.raises(ValueError, match=match):
        PlaNetClothPickConfig(device="cpu", **bad)


def _head_says(policy, nc: float):
    """Make the NC head predict `nc` for every state and no mis-pick: no action gains anything."""
    last = policy.model.head[-1]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.tensor([nc, -20.0]))
    return policy


def test_stop_rule_stops_on_flat_cloth_only(env):
    obs, _ = env.reset(seed=4)
    batch = observation_to_lerobot(obs)
    flat = _head_says(_policy(head="nc", stop_gain=0.005, stop_nc=0.9).eval(), 0.99)
    action = flat.select_action(batch)
    assert flat.stopped
    mask = torch.from_numpy(obs["mask"])
    col, row = (int((action[0, i] + 1) * 32) for i in (0, 1))
    assert not bool(mask[row, col]) and torch.equal(action[0, :2], action[0, 2:])  # a no-op off the cloth
    crumpled = _head_says(_policy(head="nc", stop_gain=0.005, stop_nc=0.9).eval(), 0.5)
    crumpled.select_action(batch)
    assert not crumpled.stopped  # predicted NC below stop_nc: keep working
    off = _head_says(_policy(head="nc").eval(), 0.99)
    off.select_action(batch)
    assert not off.stopped  # the rule is off by default


def test_stop_rule_reads_the_mask_where_the_head_underrates_flat_cloth(env):
    bank = load_states("eval")
    flat = int(np.flatnonzero(bank.initial_nc >= 0.99)[0])
    obs, _ = env.reset(options={"state": bank[flat]})
    pixels = int(obs["mask"].sum())
    batch = observation_to_lerobot(obs)
    # the head says 0.5 everywhere: only the mask (pixels / scale) can say that the cloth is flat
    head_only = _head_says(_policy(head="nc", stop_gain=1.0, stop_nc=0.9).eval(), 0.5)
    head_only.select_action(batch)
    assert not head_only.stopped
    for scale, stops in ((pixels / 0.95, True), (pixels / 0.85, False)):
        policy = _head_says(_policy(head="nc", stop_gain=1.0, stop_nc=0.9, stop_mask_scale=scale).eval(), 0.5)
        policy.select_action(batch)
        assert policy.stopped == stops, (scale, pixels)
    crumpled, _ = env.reset(seed=4)  # a crumpled cloth's mask is far below 0.9 of the scale: keep working
    assert crumpled["mask"].sum() / 1340 < 0.8
    policy = _head_says(_policy(head="nc", stop_gain=1.0, stop_nc=0.9, stop_mask_scale=1340.0).eval(), 0.5)
    policy.select_action(observation_to_lerobot(crumpled))
    assert not policy.stopped
    no_mask = {k: v for k, v in batch.items() if not k.endswith(".mask")}
    with pytest.raises(ValueError, match="stop_mask_scale=1340.0 reads the cloth mask"):
        policy.select_action(no_mask)


def test_a_stop_ends_the_episode_and_is_no_mispick(tmp_path):
    policy = _head_says(_policy(head="nc", trained_task="v3"), 0.99)  # as train() records it
    policy.save_pretrained(tmp_path / "m")
    result = evaluate(str(tmp_path / "m"), episodes=2, steps=3, overrides={"stop_gain": 0.005, "stop_nc": 0.0})
    for e in result["episodes"]:
        assert e["stop"] == 0 and e["actions"] == [] and e["mispick"] == []
        assert e["nc"] == [e["nc"][0]] * 4  # the cloth is left alone
    assert result["summary"]["all"]["stop_rate"] == 1.0 and result["summary"]["all"]["mispick_rate"] == 0.0
    with pytest.raises(ValueError, match="stop_nc=2"):
        evaluate(str(tmp_path / "m"), episodes=1, steps=1, overrides={"stop_gain": 0.005, "stop_nc": 2})


class _NowAndNext(torch.nn.Module):
    """An NC head that says 0.5 for the current belief (features (1, F)) and 0.7, with no mis-pick, after any
    action (the planner's candidates, features (views, N, F))."""

    def forward(self, features):
        nc = 0.5 if features.ndim == 2 else 0.7
        return torch.tensor([nc, -30.0]).expand(*features.shape[:-1], 2)


def test_gain_objective_scores_the_expected_nc_gain_less_only_the_large_move_cost_asked_for(env):
    obs, _ = env.reset(seed=4)
    batch = observation_to_lerobot(obs)
    actions = torch.tensor([[[0.1, 0.1, 0.2, 0.2]], [[0.1, 0.1, 0.9, 0.9]]])  # the second moves past |a| = 0.7
    scores = {}
    for objective, cost, from_nc in (("paper", 0.0, 0.0), ("gain", 0.0, 0.0), ("gain", 0.15, 0.0), ("gain", 0.15, 0.5),
                                     ("gain", 0.15, 0.6)):
        policy = _policy(head="nc", planner_objective=objective, large_move_cost=cost, large_move_nc=from_nc).eval()
        policy.model.head = _NowAndNext()  # NC now 0.5
        encoded = policy.encode_observation(batch)
        scores[objective, cost, from_nc] = policy.scorer(policy.posterior(encoded), encoded)(actions)
    assert torch.allclose(scores["gain", 0.0, 0.0], torch.tensor([0.2, 0.2]), atol=1e-6)
    assert torch.allclose(scores["paper", 0.0, 0.0], torch.tensor([0.2, -0.5]), atol=1e-6)  # the large-action penalty
    for from_nc in (0.0, 0.5):  # a softer trust region, from a predicted NC on
        assert torch.allclose(scores["gain", 0.15, from_nc], torch.tensor([0.2, 0.05]), atol=1e-6)
    assert torch.allclose(scores["gain", 0.15, 0.6], torch.tensor([0.2, 0.2]), atol=1e-6)  # more crumpled than that: free


def test_a_large_move_cost_keeps_the_plan_inside_the_papers_trust_region(env):
    obs, _ = env.reset(seed=4)
    batch = observation_to_lerobot(obs)
    elite_reach, plan_reach = {}, {}
    for cost in (0.0, 0.15):
        policy = _policy(head="nc", planner_objective="gain", large_move_cost=cost, population=400).eval()
        policy.model.head = _NowAndNext()  # every action gains the same: only the cost tells them apart
        policy.reset()
        plan_reach[cost] = float(policy.select_action(batch).abs().max())
        elite_reach[cost] = [float(samples[top].abs().amax((1, 2)).max()) for samples, top in policy.last_plan_trace]
    assert plan_reach[0.15] <= 0.7 and elite_reach[0.15][-1] <= 0.7  # the first draw may hold too few inside
    assert elite_reach[0.0][0] > 0.7  # without the cost the elites come from the whole square


def test_listwise_ranking_weighs_the_top_of_a_group_and_pairwise_does_not():
    true = torch.tensor([[0.9, 0.8, 0.3, 0.2]])
    top_swapped = torch.tensor([[0.8, 0.9, 0.3, 0.2]])
    bottom_swapped = torch.tensor([[0.9, 0.8, 0.2, 0.3]])
    for kind in ("pairwise", "listwise"):
        assert float(ranking_loss(true, true, kind)) < float(ranking_loss(top_swapped, true, kind))
    pair_top, pair_bottom = (float(ranking_loss(p, true, "pairwise")) for p in (top_swapped, bottom_swapped))
    list_top, list_bottom = (float(ranking_loss(p, true, "listwise")) for p in (top_swapped, bottom_swapped))
    assert pair_top == pytest.approx(pair_bottom)  # every ordered pair counts the same
    assert list_top > list_bottom + 1.0  # a wrong favourite costs far more than a wrong last place
    ties = torch.full((2, 3), 0.5)
    assert float(ranking_loss(ties, ties, "pairwise")) == 0.0  # no pair differs by more than RANK_MIN_GAP


def test_edge_band_keeps_the_masks_outline_and_drops_its_interior():
    mask = torch.zeros(16, 16, dtype=torch.bool)
    mask[2:12, 0:10] = True  # a 10 x 10 square touching the view's left border
    band = edge_band(mask, 2)
    assert bool((band & ~mask).sum() == 0)  # inside the mask only
    assert bool(band[2, 5]) and bool(band[11, 5]) and bool(band[6, 9]) and bool(band[6, 0])  # edges, view border too
    assert not bool(band[6, 4]) and not bool(band[5, 3])  # three or more pixels inside stays out
    assert int(band.sum()) == 100 - 6 * 6  # the 10 x 10 square less its 6 x 6 core
    tiny = torch.zeros(16, 16, dtype=torch.bool)
    tiny[5, 5] = True
    assert torch.equal(edge_band(tiny, 3), tiny)
    assert torch.equal(edge_band(torch.ones(4, 4, dtype=torch.bool), 1),
                       torch.ones(4, 4, dtype=torch.bool) & ~torch.nn.functional.pad(torch.ones(2, 2), (1,) * 4).bool())


def test_pick_edge_plans_picks_on_the_outline(env):
    obs, _ = env.reset(seed=3)
    batch = observation_to_lerobot(obs)
    mask = torch.from_numpy(obs["mask"])
    band = edge_band(mask, 2)
    assert 0 < int(band.sum()) < int(mask.sum())
    policy = _policy(pick_edge=2).eval()
    policy.reset()
    policy.select_action(batch)
    samples, _ = policy.last_plan_trace[0]
    assert bool(on_mask(samples[:, 0, :2], band).all())


def test_acting_settings_carry_how_the_shipped_model_plans_and_nothing_it_learned():
    shipped = PlaNetClothPickConfig.from_pretrained(resolve_pretrained("pretrained:cpu-small"))
    acting = acting_settings(shipped)
    assert {"belief", "population", "views", "large_move_cost", "stop_gain", "view_pessimism"} <= set(acting)
    assert not {"cnn_depth", "action_local", "ranking_scale", "sequence_length", "seed"} & set(acting)
    other = PlaNetClothPickConfig(device="cpu", head="nc", **acting)
    assert acting_settings(other) == acting
    assert (other.views, other.large_move_cost) == (shipped.views, shipped.large_move_cost) != (1, 0.0)
    assert key_values(acting_words("pretrained:cpu-small").split()) == acting  # what the scripts pass to --planner
