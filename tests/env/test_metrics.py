import numpy as np
import pytest

from clothflat.env.coverage import (
    corners_visible,
    is_success,
    mask_nc_scale,
    normalised_coverage,
    normalised_improvement,
    rasterise,
)
from clothflat.env.rewards import get_reward, paper_reward


def test_rasterised_square_has_its_area():
    square = np.array([[[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1]], [[-0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]]])
    area = rasterise(square).sum() * 0.0025**2
    assert area == pytest.approx(0.04, rel=0.02)


def test_overlapping_triangles_count_once_and_winding_does_not_matter():
    tri = np.array([[[0.0, 0.0], [0.1, 0.0], [0.0, 0.1]]])
    once = rasterise(tri).sum()
    assert rasterise(np.concatenate([tri, tri[:, ::-1]])).sum() == once
    assert once * 0.0025**2 == pytest.approx(0.005, rel=0.05)


def test_nc_and_ni_follow_the_definitions():
    assert normalised_coverage(0.045, 0.09) == pytest.approx(0.5)
    assert normalised_coverage(0.1, 0.09) == 1.0
    assert normalised_improvement(0.75, 0.5) == pytest.approx(0.25 / 0.501)
    # already flat at the start: no room to improve, NI stays in [0, 1]
    assert normalised_improvement(1.0, 1.0) == 0.0
    assert normalised_improvement(0.99, 1.0) == 0.0
    # negative progress is clipped to 0
    assert normalised_improvement(0.3, 0.5) == 0.0
    assert normalised_improvement(1.0, 0.4) == pytest.approx(0.6 / 0.601)


def test_paper_reward_rules_override_in_order():
    a = np.array([0.1, 0.1, 0.2, 0.2])
    assert paper_reward(0.5, 0.6, a) == pytest.approx(0.1)
    assert paper_reward(0.5, 0.5, a) == -0.5  # mis-pick: no change
    assert paper_reward(0.5, 0.6, np.array([0.71, 0, 0, 0])) == -0.5  # large action
    assert paper_reward(0.99, 0.9, a) == -0.5  # unflattening
    assert paper_reward(0.9, 0.985, a) == 0.5  # bonus
    assert paper_reward(0.9, 0.985, np.array([0.0, 0.0, 0.9, 0.0])) == 0.5  # bonus overrides the penalty
    assert paper_reward(1.0, 1.0, a) == 0.5  # no change at full coverage is no mis-pick
    assert get_reward("nc")(0.5, 0.6, a) == pytest.approx(0.6)
    assert get_reward("coverage_delta")(0.5, 0.6, a) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="bogus"):
        get_reward("bogus")


def test_corner_under_another_layer_is_not_visible():
    # a square of two triangles at height 0.01, and a corner vertex below it at height 0.004
    verts = np.array([[-0.1, -0.1, 0.01], [0.1, -0.1, 0.01], [0.1, 0.1, 0.01], [-0.1, 0.1, 0.01],
                      [0.0, 0.0, 0.004], [0.3, 0.3, 0.004], [0.25, 0.3, 0.004]])
    tris = np.array([[0, 1, 2], [0, 2, 3], [4, 5, 6]])
    visible = corners_visible(verts, tris, np.array([4, 5, 0]), view_half_extent=0.27)
    assert visible.tolist() == [False, False, True]  # 4 covered, 5 outside the view, 0 on top
    assert is_success(0.995, np.array([True, True])) and not is_success(0.995, np.array([True, False]))


def test_mask_nc_scale_is_the_median_pixels_per_nc_near_flat():
    nc = np.array([0.3, 0.92, 0.95, 1.0])
    pixels = np.array([600.0, 0.92 * 1300, 0.95 * 1350, 1330.0])
    assert mask_nc_scale(pixels, nc) == pytest.approx(1330.0)  # the crumpled state (2000 px / NC) is left out
    assert mask_nc_scale(pixels, nc, min_nc=0.0) == pytest.approx((1330 + 1350) / 2)
    with pytest.raises(ValueError, match="min_nc=0.99"):
        mask_nc_scale(pixels[:3], nc[:3], min_nc=0.99)
    with pytest.raises(ValueError, match="same shape"):
        mask_nc_scale(pixels, nc[:2])
