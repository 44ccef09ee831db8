import numpy as np
import pytest

from clothflat.env import ClothConfig, load_states
from clothflat.env.camera import pixel_to_index, pixel_to_world
from clothflat.env.cloth import grasp_vertex
from clothflat.experts import FOLDS, NOISE, POLICIES, make_policy
from clothflat.experts.corner import harris_corners
from clothflat.experts.geometry import find_pick, fit_pose, grasp_many

CONFIG = ClothConfig()


@pytest.fixture(scope="module")
def bank():
    return load_states("eval")


@pytest.fixture(scope="module")
def observations(env, bank):
    """(obs, info) of the flat cloth and of one crumpled eval state per tier 2-4."""
    out = [env.reset(options={"state": {"physics": env.sim.flat_state}})]
    for tier in (2, 3, 4):
        out.append(env.reset(options={"state": bank[int(np.flatnonzero(bank.tier == tier)[0])]}))
    return out


def _actions(name, observations, seed=3, calls=2):
    policy = make_policy(name, seed=seed)
    policy.reset()
    return np.array([policy(obs, info) for obs, info in observations for _ in range(calls)])


def test_registry_names_every_policy_of_the_brief():
    expected = {"random", "corner-pull", "mask-random", "corner", "oracle", "noisy-oracle", "wrinkle", "mix",
                "small-drag"} | {f"fold-{v}" for v in FOLDS} | {f"noisy-fold-{v}" for v in FOLDS}
    assert set(POLICIES) == expected and len(FOLDS) == 12
    with pytest.raises(ValueError, match="unknown policy"):
        make_policy("no-such-policy")
    with pytest.raises(ValueError, match="unknown fold"):
        make_policy("fold-half-left", variant="sideways")


@pytest.mark.parametrize("name", sorted(POLICIES))
def test_policy_gives_valid_actions_and_is_seeded(name, observations):
    a = _actions(name, observations)
    assert a.dtype == np.float32 and a.shape == (2 * len(observations), 4)
    assert np.all(np.isfinite(a)) and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(a, _actions(name, observations))  # same seed, same actions
    policy = make_policy(name, seed=3)
    policy.reset()
    first = policy(*observations[1])
    policy.reset()  # reset clears the phase: the episode starts over
    if name not in ("random", "mask-random", "corner", "small-drag", "mix") and "noisy" not in name:
        np.testing.assert_array_equal(policy(*observations[1]), first)


@pytest.mark.parametrize("name", ["random", "mask-random", "corner", "small-drag", "mix", "noisy-oracle"])
def test_random_policies_depend_on_the_seed(name, observations):
    assert not np.array_equal(_actions(name, observations, seed=1), _actions(name, observations, seed=2))


@pytest.mark.parametrize("name", ["mask-random", "small-drag"])
def test_picks_lie_on_the_mask(name, observations):
    policy = make_policy(name, seed=0)
    for obs, info in observations:
        picks = np.array([policy(obs, info)[:2] for _ in range(40)])
        rows, cols = pixel_to_index(picks, obs["mask"].shape[0]).T
        assert obs["mask"][rows, cols].all()


def test_small_drag_places_near_the_pick(observations):
    policy = make_policy("small-drag", seed=0)
    a = np.array([policy(*observations[2]) for _ in range(200)])
    step = a[:, 2:] - a[:, :2]
    assert 0.05 < np.std(step) < 0.15 and np.abs(step).max() < 0.6


def test_noisy_oracle_stays_within_the_noise_of_the_oracle(observations):
    clean, noisy = _actions("oracle", observations), _actions("noisy-oracle", observations)
    diff = np.abs(noisy.astype(np.float64) - clean)
    assert diff.max() <= NOISE + 1e-6 and diff.mean() > NOISE / 10


def test_oracle_stops_on_the_flat_cloth_with_a_mispick(observations):
    obs, info = observations[0]
    action = make_policy("oracle")(obs, info)
    assert action[0] == action[2] and action[1] == action[3]
    pick = pixel_to_world(action[:2], CONFIG.view_half_extent)
    assert grasp_vertex(info["vertices"], pick, CONFIG.grasp_reach, CONFIG.grasp_tie_band) is None


def test_oracle_flattens_a_crumpled_state(env, bank):
    start = int(np.flatnonzero(bank.tier == 4)[0])
    obs, info = env.reset(options={"state": bank[start]})
    nc0 = info["nc"]
    policy = make_policy("oracle")
    for _ in range(8):
        flat = info["success"]
        obs, _, _, _, info = env.step(policy(obs, info))
        assert info["mispick"] == flat  # every pick grasps the cloth, until the stop rule's no-op
    assert info["nc"] - nc0 >= 0.2 and info["nc"] > 0.8


def test_fold_policy_folds_the_flat_cloth_and_unfolds_it(env):
    obs, info = env.reset(options={"state": {"physics": env.sim.flat_state}})
    policy = make_policy("fold-half-left")
    nc = [info["nc"]]
    for _ in range(6):
        obs, _, _, _, info = env.step(policy(obs, info))
        nc.append(info["nc"])
    assert min(nc[:3]) < 0.65  # two pick-and-places fold it in half
    assert policy.phase == "unfold" and nc[-1] > min(nc) + 0.2


def test_harris_finds_the_four_corners_of_the_flat_mask(observations):
    obs, info = observations[0]
    found = harris_corners(obs["mask"])
    true = pixel_to_index(info["corners_pixel"], obs["mask"].shape[0])
    assert 4 <= len(found) <= 8
    gaps = np.abs(found[:, None, :] - true[None, :, :]).max(axis=2)
    assert gaps.min(axis=0).max() <= 2  # every true corner within 2 pixels of a detection


def test_wrinkle_stops_when_flat_and_pulls_the_cloth_otherwise(observations):
    policy = make_policy("wrinkle")
    flat = policy(*observations[0])
    assert flat[0] == flat[2] and flat[1] == flat[3]
    obs, info = observations[3]
    a = policy(obs, info)
    pick = pixel_to_world(a[:2], CONFIG.view_half_extent)
    assert grasp_vertex(info["vertices"], pick, CONFIG.grasp_reach, CONFIG.grasp_tie_band) is not None
    assert np.linalg.norm(a[2:] - a[:2]) > 0.05


def test_mix_switches_between_policies(observations):
    policy = make_policy("mix", seed=5)
    active = set()
    for _ in range(40):
        policy(*observations[2])
        active.add(policy.active_name)
    assert len(active) >= 4 and active <= set(POLICIES)  # the data pipeline records the acting policy by name


def test_grasp_many_matches_the_env_grasp_rule(observations):
    rng = np.random.default_rng(0)
    vertices = observations[3][1]["vertices"]
    points = rng.uniform(-0.2, 0.2, (300, 2))
    expected = [grasp_vertex(vertices, p, CONFIG.grasp_reach, CONFIG.grasp_tie_band) for p in points]
    got = grasp_many(vertices, points, CONFIG.grasp_reach, CONFIG.grasp_tie_band)
    np.testing.assert_array_equal(got, [-1 if e is None else e for e in expected])


def test_fit_pose_recovers_a_reflected_rotated_shifted_square():
    flat = CONFIG.flat_positions()[[0, 15, 240, 255]]
    angle = 0.7
    rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]) @ np.diag([1.0, -1.0])
    points = np.array([0.02, -0.01]) + flat @ rot.T
    pose = fit_pose(points, flat, max_shift=0.04)
    np.testing.assert_allclose(pose.targets(flat), points, atol=1e-9)
    far = fit_pose(points + 0.1, flat, max_shift=0.04)
    assert np.linalg.norm(far.centre) == pytest.approx(0.04)
    snapped = fit_pose(points, flat, angle_step=np.pi / 2)  # 0.7 rad snaps to 0: an axis-aligned square
    np.testing.assert_allclose(np.abs(snapped.rotation), np.eye(2), atol=1e-9)
    assert np.linalg.det(snapped.rotation) == pytest.approx(-1.0)


def test_find_pick_reaches_a_covered_corner_from_beside_its_cover():
    n = CONFIG.resolution
    vertices = np.c_[CONFIG.flat_positions(), np.full(n * n, 0.004)]
    cover = n + 1  # the corner's diagonal neighbour, laid over the corner 5 mm inside it
    vertices[cover] = [vertices[0, 0] + 0.005, vertices[0, 1] + 0.005, 0.012]
    assert grasp_vertex(vertices, vertices[0, :2], CONFIG.grasp_reach, CONFIG.grasp_tie_band) == cover
    pick = find_pick(vertices, 0, CONFIG, radius=0.03)
    assert pick is not None and pick.vertex == 0
    assert grasp_vertex(vertices, pick.xy, CONFIG.grasp_reach, CONFIG.grasp_tie_band) == 0
