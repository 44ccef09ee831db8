"""The expert flattening policy on the true vertex positions, acting in pixel space (the oracle)."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.base import Expert
from clothflat.experts.geometry import Pose, boundary_ids, find_pick, fit_pose


class OraclePolicy(Expert):
    """Flatten by moving corners, then edge points, then any vertex, to the flat layout's targets.

    Each step: fit the flat square's pose (rotation or reflection, centre within `max_shift` of the view
    centre) to the current corners; targets are the layout scaled by `scale` about that centre. The corner
    farthest from its (unscaled) target, or covered, moves first; the pick point is searched within
    `search_radius` for one whose grasp takes the corner or a grid neighbour (the top layer wins), and
    the grasped vertex goes to its own target. With every corner within `corner_tol`, boundary vertices
    off by more than `edge_tol` follow, then any graspable vertex. At NC >= `stop_nc` with all corners
    visible (or with nothing left to move) it returns a no-op: a mis-pick far from the cloth.
    """

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0, scale: float = 1.08,
                 search_radius: float = 0.03, max_shift: float = 0.04, stop_nc: float = 0.99,
                 tol: float = 0.006, corner_weight: float = 1.5, reveal_rings: int = 3):
        super().__init__(seed, config, noise)
        self.scale = scale
        self.search_radius = search_radius
        self.max_shift = max_shift
        self.stop_nc = stop_nc
        self.tol = tol
        self.corner_weight = corner_weight
        self.reveal_rings = reveal_rings
        self.edges = np.setdiff1d(boundary_ids(self.config.resolution), self.corner_ids)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        vertices = np.asarray(info["vertices"])
        move = self.plan(vertices, info["nc"], np.asarray(info["corners_visible"], dtype=bool))
        return self.noop(vertices) if move is None else self.act(*move)

    def done(self, nc: float, visible: np.ndarray) -> bool:
        """The stop rule: flat enough with every corner in sight."""
        return nc >= self.stop_nc and bool(np.all(visible))

    def pose(self, vertices: np.ndarray) -> Pose:
        """The flat layout's pose fitted to the current corners."""
        return fit_pose(vertices[self.corner_ids, :2], self.flat[self.corner_ids], self.max_shift)

    def plan(self, vertices: np.ndarray, nc: float, visible: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """(pick, place) in world xy, or None for the no-op."""
        if self.done(nc, visible):
            return None
        pose = self.pose(vertices)
        error = np.linalg.norm(vertices[:, :2] - pose.targets(self.flat), axis=1)
        places = pose.targets(self.flat, self.scale)
        boundary = np.r_[self.corner_ids, self.edges]
        urgency = error[boundary] * np.r_[np.full(4, self.corner_weight), np.ones(len(self.edges))]
        inner = np.setdiff1d(np.arange(len(vertices)), boundary)
        passes = [(boundary[np.argsort(-urgency)][np.sort(urgency)[::-1] > self.tol], 1),
                  (self.corner_ids[~visible], self.reveal_rings),  # dig out buried corners
                  (inner[np.argsort(-error[inner])][np.sort(error[inner])[::-1] > self.tol], 1)]
        for group, rings in passes:
            for v in group:
                pick = find_pick(vertices, int(v), self.config, self.search_radius, rings)
                if pick is not None:
                    return pick.xy, places[pick.vertex]
        return None
