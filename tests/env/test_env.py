import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import clothflat  # noqa: F401  (registers the env)
from clothflat.env import ClothConfig, ClothFlattenEnv, load_states
from clothflat.env.camera import pixel_to_index, pixel_to_world, world_to_pixel
from clothflat.env.cloth import SimulationDiverged


def _flat(env):
    return env.reset(options={"state": {"physics": env.sim.flat_state}})


def _physics_equal(a, b):
    return np.array_equal(a["physics"], b["physics"])


def test_registered_env_passes_gymnasium_checker():
    env = gym.make("clothflat/ClothFlatten-v0")
    check_env(env.unwrapped, skip_render_check=False)
    assert env.action_space.shape == (4,) and env.action_space.dtype == np.float32
    env.close()


def test_flat_cloth_has_full_coverage_and_stays_inside_the_border_band(env):
    obs, info = _flat(env)
    assert info["nc"] == pytest.approx(1.0, abs=0.01)
    assert info["corners_visible"].all() and info["success"]
    # at task v3 the flat cloth spans about +-0.31 of pixel space (the paper's framing), well inside the band
    # |a| >= 0.7 that the paper's reward punishes (at the close framing of v2: +-0.55)
    assert np.abs(info["corners_pixel"]).max() == pytest.approx(0.31, abs=0.02)
    rows, cols = np.nonzero(obs["mask"])
    assert (cols.max() - cols.min() + 1) / obs["mask"].shape[1] == pytest.approx(0.31, abs=0.05)


def test_same_seed_gives_identical_observation_bytes():
    a, b = ClothFlattenEnv(), ClothFlattenEnv()
    try:
        oa, ia = a.reset(seed=7)
        ob, ib = b.reset(seed=7)
        for key in ("rgb", "depth", "mask"):
            assert oa[key].tobytes() == ob[key].tobytes()
        action = np.array([0.1, -0.2, 0.3, 0.3])
        oa, *_ = a.step(action)
        ob, *_ = b.step(action)
        assert oa["rgb"].tobytes() == ob["rgb"].tobytes()
        oc, _ = a.reset(seed=8)
        assert oc["depth"].tobytes() != ob["depth"].tobytes()
    finally:
        a.close()
        b.close()


def test_observations_have_the_declared_layout(env):
    obs, _ = env.reset(seed=1)
    assert obs["rgb"].shape == (64, 64, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (64, 64, 1) and obs["depth"].dtype == np.float32
    assert obs["mask"].dtype == bool
    table_depth = 1.0  # camera 1 m above the table
    assert obs["depth"][~obs["mask"]].max() == pytest.approx(table_depth, abs=1e-3)
    assert obs["depth"][obs["mask"]].min() < table_depth - 0.003


def test_mispick_leaves_the_state_bit_identical(env):
    env.reset(seed=2)
    before = env.get_state()
    _, reward, _, _, info = env.step(np.array([-0.99, -0.99, 0.5, 0.5]))
    assert info["mispick"] and info["picked_vertex"] == -1 and info["sim_steps"] == 0
    assert _physics_equal(before, env.get_state())
    assert reward == -0.5  # the paper's mis-pick penalty


def test_picked_vertex_lands_near_the_place_point(env):
    _, info = _flat(env)
    corner = info["corners_pixel"][0]
    place = corner * 0.6
    _, _, _, _, info = env.step(np.r_[corner, place])
    assert not info["mispick"]
    landed = env.sim.vertices()[info["picked_vertex"]]
    target = pixel_to_world(place, env.config.view_half_extent)
    assert np.linalg.norm(landed[:2] - target) < 0.03


def test_every_projected_vertex_falls_on_the_mask(env):
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        px = world_to_pixel(env.sim.vertices()[:, :2], env.config.view_half_extent)
        in_view = np.abs(px).max(axis=1) < 1
        rows, cols = pixel_to_index(px[in_view], obs["mask"].shape[0]).T
        assert obs["mask"][rows, cols].all()


@pytest.mark.parametrize("actions", [100, pytest.param(500, marks=pytest.mark.slow)])
def test_random_actions_keep_the_simulation_finite(env, actions):
    from clothflat.experts.geometry import sample_in_mask

    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    ncs = []
    for step in range(actions):
        if step % 20 == 0:
            obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        # picks on the cloth (at task v3 it covers a tenth of the view) and places anywhere in the view
        obs, reward, _, _, info = env.step(np.r_[sample_in_mask(obs["mask"], rng), rng.uniform(-1, 1, 2)])
        assert np.isfinite(env.sim.vertices()).all() and np.isfinite(obs["depth"]).all() and np.isfinite(reward)
        ncs.append(info["nc"])
    assert 0.0 <= min(ncs) and max(ncs) <= 1.0
    assert len(set(np.round(ncs, 4))) > 2 * (actions // 20)  # the cloth really moved, not just at each crumple


@pytest.mark.parametrize(
    "action, fragment",
    [
        ([0.1, 0.2, np.nan, 0.0], "nan"),
        ([0.1, 0.2, np.inf, 0.0], "inf"),
        ([1.5, 0.0, 0.0, 0.0], "1.5"),
        ([0.0, 0.0, 0.0, -1.01], "-1.01"),
        ([0.0, 0.0, 0.0], "shape"),
        (["0.1", "0.2", "0.3", "0.4"], "real numbers"),
        ([True, False, True, False], "real numbers"),
        ([1j, 0, 0, 0], "real numbers"),
        ({"pick": 1}, "real numbers"),
    ],
)
def test_bad_actions_raise_and_leave_the_state_unchanged(env, action, fragment):
    env.reset(seed=4)
    before = env.get_state()
    with pytest.raises(ValueError, match=fragment):
        env.step(action)
    assert _physics_equal(before, env.get_state()) and env.get_state()["step"] == before["step"]


def test_restoring_a_state_reproduces_the_next_observation(env):
    env.reset(seed=5)
    env.step(np.array([0.0, 0.0, 0.2, -0.2]))
    saved = env.get_state()
    action = np.array([0.05, 0.05, -0.3, 0.1])
    o1, r1, _, _, i1 = env.step(action)
    env.reset(seed=99)
    o2, _ = env.reset(options={"state": saved})
    o2, r2, _, _, i2 = env.step(action)
    for key in ("rgb", "depth", "mask"):
        assert o1[key].tobytes() == o2[key].tobytes()
    assert (r1, i1["nc"], i1["step"]) == (r2, i2["nc"], i2["step"])


def test_divergence_restores_the_pre_action_state(env, monkeypatch):
    env.reset(seed=6)
    before = env.get_state()

    def explode(max_time):
        env.sim.data.qpos[0] = np.nan
        env.sim._check_finite()

    monkeypatch.setattr(env.sim, "settle", explode)
    count = env.unstable_count
    obs, _, _, _, info = env.step(np.array([0.0, 0.0, 0.1, 0.1]))
    assert info["sim_unstable"] and env.unstable_count == count + 1
    assert _physics_equal(before, env.get_state())
    assert np.isfinite(obs["depth"]).all()
    with pytest.raises(SimulationDiverged):
        env.sim.pick_and_place(np.zeros(2), np.ones(2) * 0.1)


def test_an_action_diverging_at_the_fast_settings_is_rerun_at_the_safe_ones(monkeypatch):
    env = ClothFlattenEnv(ClothConfig.for_physics("v2-fast"))
    env.reset(seed=6)
    start = env.get_state()
    action = np.array([0.0, 0.0, 0.3, 0.2])
    real_settle = env.sim.settle

    def explode_when_fast(max_time):
        if env.sim.model.opt.timestep == env.config.timestep:
            env.sim.data.qpos[0] = np.nan
        return real_settle(max_time)

    monkeypatch.setattr(env.sim, "settle", explode_when_fast)
    reruns = env.sim.safe_reruns
    obs, _, _, _, info = env.step(action)
    assert info["sim_safe_rerun"] and not info["sim_unstable"] and env.sim.safe_reruns == reruns + 1
    opt = env.sim.model.opt
    assert (opt.timestep, opt.iterations, opt.noslip_iterations) == (
        env.config.timestep, env.config.solver_iterations, env.config.noslip_iterations)
    # the re-run is exactly the action simulated at the safe settings from the same state
    safe = ClothFlattenEnv(env.config.safe())
    try:
        safe.reset(options={"state": start})
        obs_safe, _, _, _, info_safe = safe.step(action)
        assert not info_safe["sim_safe_rerun"] and info_safe["sim_steps"] == info["sim_steps"]
        assert np.array_equal(safe.sim.vertices(), env.sim.vertices())
        assert obs_safe["rgb"].tobytes() == obs["rgb"].tobytes()
    finally:
        safe.close()
        env.close()


def test_a_mujoco_fatal_error_counts_as_diverging_and_the_action_is_rerun(monkeypatch):
    """MuJoCo running out of constraint memory (seen once on a contact burst at the fast settings) raises
    mujoco.FatalError from mj_step: the action is re-run at the safe settings instead of killing the run."""
    import mujoco

    env = ClothFlattenEnv(ClothConfig.for_physics("v2-fast"))
    env.reset(seed=6)
    real_step, calls = mujoco.mj_step, []

    def overflow_once_when_fast(model, data):
        if model.opt.timestep == env.config.timestep and not calls:
            calls.append(1)
            raise mujoco.FatalError("mj_stackAlloc: out of memory, stack overflow")
        return real_step(model, data)

    monkeypatch.setattr(mujoco, "mj_step", overflow_once_when_fast)
    reruns = env.sim.safe_reruns
    _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.3, 0.2]))
    assert calls and info["sim_safe_rerun"] and not info["sim_unstable"] and env.sim.safe_reruns == reruns + 1
    env.close()


def test_the_default_task_is_v3_at_v2s_physics_and_the_presets_have_names():
    default = ClothConfig.for_physics("v2")  # v3's physics; the framing is tested in test_task.py
    assert ClothConfig() == ClothConfig.for_physics("v3") and ClothConfig().physics == "v3" and default.self_collision
    v1, v1_fast, v2_fast = (ClothConfig.for_physics(name) for name in ("v1", "v1-fast", "v2-fast"))
    assert not v1.self_collision and (v1.timestep, v1.solver_iterations, v1.noslip_iterations) == (0.005, 30, 2)
    assert (v1_fast.timestep, v1_fast.solver_iterations, v1_fast.noslip_iterations) == (0.01, 10, 0)
    assert v1.safe() == v1 and v1_fast.safe() == v1  # the fast presets fall back to their own version's settings
    assert v2_fast.self_collision and v2_fast.timestep > default.timestep and v2_fast.safe() == default.safe()
    names = ("v3", "v3-fast", "v2", "v2-fast", "v1", "v1-fast")
    assert tuple(ClothConfig.for_physics(n).physics for n in names) == names
    # the names results recorded before the physics had versions
    assert ClothConfig.for_physics("safe") == v1 and ClothConfig.for_physics("fast") == v1_fast
    assert ClothConfig(timestep=0.02).physics == "custom"
    with pytest.raises(ValueError, match="'quick': choose one of v3, v3-fast, v2, v2-fast, v1, v1-fast"):
        ClothConfig.for_physics("quick")
    with pytest.raises(ValueError, match="cloth_condim"):
        ClothConfig(cloth_condim=2)
    for field in ("safe_timestep", "solver_iterations", "safe_noslip_iterations"):
        with pytest.raises(ValueError, match=field):
            ClothConfig(**{field: -1})


def test_episode_truncates_after_max_steps():
    env = ClothFlattenEnv(max_steps=2)
    try:
        env.reset(seed=0)
        truncs = [env.step(np.array([0.9, 0.9, 0.9, 0.9]))[3] for _ in range(2)]
        assert truncs == [False, True]
    finally:
        env.close()


def test_configuration_changes_the_cloth():
    env = ClothFlattenEnv(ClothConfig(resolution=10, size=0.25, image_size=32))
    try:
        obs, info = env.reset(seed=0)
        assert env.sim.vertices().shape == (100, 3) and obs["rgb"].shape == (32, 32, 3)
        assert env.sim.flat_coverage == pytest.approx(0.25**2, rel=0.02)
    finally:
        env.close()
    with pytest.raises(ValueError, match="resolution"):
        ClothConfig(resolution=1)
    with pytest.raises(ValueError, match="bogus"):
        ClothConfig.from_dict({"bogus": 1})


@pytest.mark.parametrize("field, value, fragment", [
    ("image_size", 64.5, "not an integer"), ("max_steps", True, "not an integer"),
    ("resolution", "25", "not an integer"), ("size", float("inf"), "not a finite number"),
    ("self_collision", "yes", "not true or false"), ("edge_solref", (1.0,), "not a pair"),
    ("grasp_tie_band", -1.0, "out of range"), ("release_height", 0.2, "out of range"),
])
def test_a_cloth_config_value_of_the_wrong_type_or_range_is_named(field, value, fragment):
    with pytest.raises(ValueError, match=rf"ClothConfig\.{field}=.*{fragment}"):
        ClothConfig(**{field: value})
    assert ClothConfig.from_dict({**ClothConfig().to_dict(), "edge_solref": [0.01, 1]}).edge_solref == (0.01, 1)


def test_a_diverging_crumple_is_redrawn_from_the_same_seed(monkeypatch):
    from clothflat.env import crumple as crumple_module
    from clothflat.env.cloth import ClothSim

    sim = ClothSim()
    real = crumple_module._crumple_once
    calls = []

    def first_fails(sim_, rng, c):
        calls.append(1)
        if len(calls) == 1:
            rng.uniform()
            raise SimulationDiverged("test")
        return real(sim_, rng, c)

    monkeypatch.setattr(crumple_module, "_crumple_once", first_fails)
    params = crumple_module.crumple(sim, np.random.default_rng(3))
    assert params["attempt"] == 1 and sim.divergences == 1 and np.isfinite(sim.vertices()).all()


def test_a_stored_state_of_the_wrong_shape_or_not_finite_is_refused_by_what_is_wrong(env):
    qpos = np.asarray(load_states("eval")[0]["qpos"], dtype=np.float64)
    env.reset(options={"state": {"qpos": qpos}})
    with pytest.raises(ValueError, match="got shape"):
        env.reset(options={"state": {"qpos": qpos[:-1]}})
    poisoned = qpos.copy()
    poisoned[[3, 7]] = np.nan
    with pytest.raises(ValueError, match="2 non-finite joint positions"):
        env.reset(options={"state": {"qpos": poisoned}})
    far = qpos.copy()
    far[5] = 1e9  # finite, but a vertex a million kilometres off the table
    with pytest.raises(ValueError, match=r"1 joint positions beyond 5.0 m \(largest 1e\+09\)"):
        env.reset(options={"state": {"qpos": far}})
    env.reset(options={"state": {"qpos": qpos}})  # the env is still usable after a refusal
    assert np.array_equal(env.sim.vertex_qpos(), qpos)


@pytest.mark.parametrize("field, value, message", [
    ("fps", 0, "env.fps=0: an integer >= 1"), ("episode_length", 0, "env.episode_length=0"),
    ("image_size", -1, "env.image_size=-1: an integer >= 8"), ("task", "Other-v0", "one task is 'ClothFlattenPixels-v0'"),
    ("physics", "v9", "env.physics='v9': choose one of v3, v3-fast, v2, v2-fast, v1, v1-fast"),
])
def test_the_lerobot_env_config_refuses_bad_fields_by_name(field, value, message):
    from clothflat.env.lerobot_env import ClothFlattenEnvConfig

    assert ClothFlattenEnvConfig().gym_kwargs == {"config": ClothConfig(max_steps=20, image_size=64)}
    assert ClothFlattenEnvConfig(physics="v1").gym_kwargs["config"].physics == "v1"
    with pytest.raises(ValueError, match=message):
        ClothFlattenEnvConfig(**{field: value})
