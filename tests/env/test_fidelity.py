"""Physics v2's cloth-cloth contact: layers stay apart, folds stack; v1 lets the cloth pass through itself."""

import numpy as np
import pytest

from clothflat.env import ClothConfig
from clothflat.env.cloth import ClothSim
from clothflat.env.crumple import crumple
from clothflat.env.fidelity import close_pairs, fold, layer_drag


@pytest.fixture(scope="module")
def sims():
    return {name: ClothSim(ClothConfig.for_physics(name)) for name in ("v2", "v1")}


def test_close_pairs_counts_only_non_neighbours_closer_than_the_factor():
    config = ClothConfig()
    flat = np.c_[config.flat_positions(), np.full(config.resolution ** 2, config.vertex_radius)]
    assert close_pairs(flat, config.resolution, config.vertex_radius) == 0
    stacked = flat.copy()
    stacked[-1] = stacked[0] + [0, 0, 1.4 * config.vertex_radius]  # the far corner just above the first
    assert close_pairs(stacked, config.resolution, config.vertex_radius) == 1
    assert close_pairs(stacked, config.resolution, config.vertex_radius, factor=1.3) == 0
    stacked[1] = stacked[0]  # a grid neighbour on vertex 0 is no pass-through; it and the corner are a pair
    assert close_pairs(stacked, config.resolution, config.vertex_radius) == 2


def test_a_hard_crumple_passes_through_itself_at_v1_and_not_at_v2(sims):
    pairs = {}
    for name, sim in sims.items():
        crumple(sim, np.random.default_rng([0, 3]))
        pairs[name] = close_pairs(sim.vertices(), sim.config.resolution, sim.config.vertex_radius)
    assert pairs["v2"] == 0 and pairs["v1"] >= 5, pairs


def test_a_half_fold_stacks_at_v2_and_sinks_into_the_lower_half_at_v1(sims):
    r = ClothConfig().vertex_radius
    v2, v1 = fold(sims["v2"], "half"), fold(sims["v1"], "half")
    assert v2["grasped"] and v1["grasped"]
    assert v2["height"] >= 2 * r and v2["close_pairs"] == 0
    assert v1["close_pairs"] >= 10 and v2["over_below"] > v1["over_below"] + r / 2
    diagonal = fold(sims["v2"], "diagonal")
    assert diagonal["close_pairs"] == 0 and diagonal["over_below"] >= 2 * r


def test_layers_of_a_fold_slide_but_the_lower_one_barely_follows(sims):
    slide = layer_drag(sims["v2"])
    assert 0 < slide["top"] < 1 and abs(slide["lower"]) < slide["top"]


def test_the_same_seed_gives_the_same_v2_episode_byte_for_byte():
    runs = []
    for _ in range(2):
        sim = ClothSim(ClothConfig.for_physics("v2"))
        crumple(sim, np.random.default_rng(11))
        v = sim.vertices()
        sim.pick_and_place(v[0, :2], v[0, :2] + 0.05)
        runs.append(sim.get_state().tobytes())
    assert runs[0] == runs[1]
