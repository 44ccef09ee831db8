"""Geometry shared by the scripted experts: grasp prediction, the occlusion-aware pick search, the flat
pose fit, pixel <-> world actions and mask sampling.

World points are table xy in metres; actions are pixel space [-1, 1] (see `clothflat.env.camera`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothflat.env.camera import pixel_to_world, world_to_pixel
from clothflat.env.cloth import grasp_vertex
from clothflat.env.config import ClothConfig


def corner_ids(n: int) -> np.ndarray:
    """Vertex ids of the four corners, in the env's order (as `info["corners_*"]`)."""
    return np.array([0, n - 1, n * (n - 1), n * n - 1])


def boundary_ids(n: int) -> np.ndarray:
    """Vertex ids on the border of the grid (corners included)."""
    ix, iy = np.divmod(np.arange(n * n), n)
    return np.flatnonzero((ix == 0) | (iy == 0) | (ix == n - 1) | (iy == n - 1))


def grid_neighbours(v: int, n: int) -> list[int]:
    """The (up to 8) grid neighbours of vertex v, 4-neighbours first."""
    ix, iy = divmod(int(v), n)
    steps = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]
    return [(ix + dx) * n + iy + dy for dx, dy in steps if 0 <= ix + dx < n and 0 <= iy + dy < n]


def round_trip(xy: np.ndarray, half_extent: float) -> np.ndarray:
    """World points as the env will see them after the float32 action: world -> pixel -> float32 -> world."""
    px = np.clip(world_to_pixel(xy, half_extent), -1.0, 1.0).astype(np.float32)
    return pixel_to_world(px, half_extent)


def grasp_many(vertices: np.ndarray, points: np.ndarray, reach: float, tie_band: float) -> np.ndarray:
    """`grasp_vertex` for many world points (P, 2) at once: vertex ids (P,), -1 for a mis-pick."""
    dist = np.linalg.norm(vertices[None, :, :2] - points[:, None, :], axis=2)
    near = dist <= reach
    top_z = np.where(near, vertices[None, :, 2], -np.inf).max(axis=1)
    top = near & (vertices[None, :, 2] >= top_z[:, None] - tie_band)
    ids = np.argmin(np.where(top, dist, np.inf), axis=1)
    return np.where(near.any(axis=1), ids, -1)


@dataclass
class Pick:
    """A pick point (world xy) and the vertex the gripper will take there."""

    xy: np.ndarray
    vertex: int


def find_pick(vertices: np.ndarray, vertex: int, config: ClothConfig, radius: float = 0.03,
              rings: int = 1, step: float = 0.0025) -> Pick | None:
    """A pick point whose grasp takes `vertex` or, failing that, a vertex at most `rings` grid steps from it.

    The top layer wins a grasp, so a covered vertex is often reachable from a point beside its cover.
    Points are searched within `radius` (plus one grid spacing per ring) of the vertex; the grasp nearest
    the vertex in the grid wins, then the point nearest the grasped vertex. None: nothing in reach works.
    """
    c = config
    n = c.resolution
    reach = radius + max(rings - 1, 0) * c.spacing
    offsets = np.arange(-reach, reach + step / 2, step)
    ox, oy = np.meshgrid(offsets, offsets, indexing="ij")
    disc = np.hypot(ox, oy) <= reach + 1e-9
    centre = vertices[vertex, :2]
    points = round_trip(np.r_[centre[None], centre + np.stack([ox[disc], oy[disc]], axis=1)], c.view_half_extent)
    taken = grasp_many(vertices, points, c.grasp_reach, c.grasp_tie_band)
    grid_step = np.abs(np.stack(divmod(np.maximum(taken, 0), n), 1) - np.array(divmod(int(vertex), n)))
    ring, manhattan = grid_step.max(axis=1), grid_step.sum(axis=1)
    gap = np.linalg.norm(points - vertices[np.maximum(taken, 0), :2], axis=1)
    within = np.linalg.norm(points - centre, axis=1) <= radius + np.maximum(ring - 1, 0) * c.spacing + 1e-9
    ok = (taken >= 0) & (ring <= rings) & within
    if not ok.any():
        return None
    best = np.flatnonzero(ok)[np.lexsort((gap[ok], manhattan[ok], ring[ok]))[0]]
    got = grasp_vertex(vertices, points[best], c.grasp_reach, c.grasp_tie_band)  # the env's own rule
    return Pick(points[best], int(got)) if got == taken[best] else None


@dataclass
class Pose:
    """A rigid placement of the flat layout: world = centre + flat @ rotation.T (rotation may reflect)."""

    rotation: np.ndarray  # (2, 2)
    centre: np.ndarray  # (2,)

    def targets(self, flat: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """World xy of flat-layout points (..., 2), scaled about the centre."""
        return self.centre + scale * flat @ self.rotation.T


def fit_pose(points: np.ndarray, flat: np.ndarray, max_shift: float = 0.04, weights: np.ndarray | None = None,
             angle_step: float = 0.0) -> Pose:
    """Least-squares rotation and rotation-with-reflection (Kabsch) of `flat` onto `points` (K, 2).

    Of the two, the one with the smaller residual weighted by `weights` (default equal) wins. A positive
    `angle_step` (radians) snaps the rotation angle to its multiples (pi / 2: an axis-aligned square). The
    centre is the points' mean, pulled to within `max_shift` of the origin (the view centre).
    """
    w = np.ones(len(points)) if weights is None else np.asarray(weights, dtype=float)
    mean, flat_mean = points.mean(axis=0), flat.mean(axis=0)
    u, _, vt = np.linalg.svd((flat - flat_mean).T @ (points - mean))
    best, best_err = None, np.inf
    for sign in (1.0, -1.0):
        reflect = np.diag([1.0, sign])
        rot = vt.T @ reflect @ u.T
        if angle_step > 0:  # whether rot reflects is its determinant's sign (the SVD's signs decide, not `sign`)
            kind = np.diag([1.0, np.sign(np.linalg.det(rot))])
            proper = rot @ kind
            angle = np.round(np.arctan2(proper[1, 0], proper[0, 0]) / angle_step) * angle_step
            rot = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]]) @ kind
        err = w @ np.sum((mean + (flat - flat_mean) @ rot.T - points) ** 2, axis=1)
        if err < best_err - 1e-12:
            best, best_err = rot, err
    shift = np.linalg.norm(mean)
    centre = mean if shift <= max_shift else mean * (max_shift / shift)
    return Pose(best, centre - flat_mean @ best.T)


def noop_point(vertices: np.ndarray, config: ClothConfig) -> np.ndarray:
    """A pixel-space point whose pick is a mis-pick (no vertex in reach): the view border point farthest
    from the cloth."""
    t = np.linspace(-1.0, 1.0, 9)
    border = np.concatenate([np.stack([t, np.full_like(t, s)], 1) for s in (-1, 1)]
                            + [np.stack([np.full_like(t, s), t], 1) for s in (-1, 1)])
    world = pixel_to_world(border, config.view_half_extent)
    gap = np.linalg.norm(world[:, None, :] - vertices[None, :, :2], axis=2).min(axis=1)
    return border[int(np.argmax(gap))]


def to_action(pick_xy: np.ndarray, place_xy: np.ndarray, config: ClothConfig) -> np.ndarray:
    """Pixel-space action (4,) float64, clipped to [-1, 1], from world pick and place points."""
    h = config.view_half_extent
    return np.clip(np.r_[world_to_pixel(pick_xy, h), world_to_pixel(place_xy, h)], -1.0, 1.0)


def sample_in_mask(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray | None:
    """A uniformly random pixel-space point inside a uniformly chosen mask pixel (None: empty mask)."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return None
    k = rng.integers(len(rows))
    u = rng.uniform(0.001, 0.999, 2)  # keep clear of the pixel's edges under float32 rounding
    size = mask.shape[0]
    return np.array([(cols[k] + u[0]) * 2 / size - 1, (rows[k] + u[1]) * 2 / size - 1])
