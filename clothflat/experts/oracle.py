"""The expert flattening policy on the true vertex positions, acting in pixel space (the oracle)."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.base import Expert
from clothflat.experts.geometry import Pose, boundary_ids, find_pick, fit_pose


class OraclePolicy(Expert):
    """Flatten by moving boundary vertices (corners first), then any vertex, to the flat layout's targets.

    Each step fits the flat square's pose to the current corners: rotation or reflection (the cloth may
    lie flipped; covered corners weigh `covered_weight` in that choice; `angle_step` > 0 snaps the angle,
    pi / 2 keeping the square axis-aligned) and a centre within `max_shift` of the view centre. A vertex's place point is its flat position scaled by `scale` about that centre,
    plus `overshoot` times its remaining displacement (the cloth springs back). Boundary vertices off
    their unscaled target by more than `tol` are tried in order of error, corners weighted by
    `corner_weight`; the pick point is searched within `search_radius` for one whose grasp takes the
    vertex or a grid neighbour (the top layer wins), and the grasped vertex goes to its own place point.
    Then covered corners are dug out through vertices up to `reveal_rings` grid steps away, then interior
    vertices follow. A vertex whose last move gained less than `min_gain` of its error is tried last for
    `tabu_steps` steps (something else holds it back). At NC >= `stop_nc` with all corners visible, or
    with nothing left to move, it stops: a no-op far from the cloth (`stopped`).
    """

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0, scale: float = 1.08,
                 search_radius: float = 0.03, max_shift: float = 0.04, stop_nc: float = 0.99, tol: float = 0.006,
                 corner_weight: float = 1.5, reveal_rings: int = 3, min_gain: float = 0.3, tabu_steps: int = 3,
                 overshoot: float = 0.4, covered_weight: float = 2.0, angle_step: float = 0.0):
        super().__init__(seed, config, noise)
        self.scale = scale
        self.search_radius = search_radius
        self.max_shift = max_shift
        self.stop_nc = stop_nc
        self.tol = tol
        self.corner_weight = corner_weight
        self.reveal_rings = reveal_rings
        self.min_gain = min_gain
        self.tabu_steps = tabu_steps
        self.overshoot = overshoot
        self.covered_weight = covered_weight
        self.angle_step = angle_step
        self.edges = np.setdiff1d(boundary_ids(self.config.resolution), self.corner_ids)
        self.reset()

    def reset(self) -> None:
        """Forget the last move and the vertices set aside."""
        self._last: tuple[int, float] | None = None  # (grasped vertex, its error before the move)
        self._tabu: dict[int, int] = {}  # vertex -> steps left

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        vertices = np.asarray(info["vertices"])
        move = self.plan(vertices, info["nc"], np.asarray(info["corners_visible"], dtype=bool),
                         info.get("picked_vertex", -1))
        return self.noop(vertices) if move is None else self.act(*move)

    def done(self, nc: float, visible: np.ndarray) -> bool:
        """The stop rule: flat enough with every corner in sight."""
        return nc >= self.stop_nc and bool(np.all(visible))

    def pose(self, vertices: np.ndarray, visible: np.ndarray | None = None) -> Pose:
        """The flat layout's pose fitted to the current corners; in choosing between the rotation and the
        reflection, covered corners (hard to move) weigh `covered_weight` times as much."""
        weights = None if visible is None else np.where(visible, 1.0, self.covered_weight)
        return fit_pose(vertices[self.corner_ids, :2], self.flat[self.corner_ids], self.max_shift, weights,
                        self.angle_step)

    def plan(self, vertices: np.ndarray, nc: float, visible: np.ndarray,
             picked: int = -1) -> tuple[np.ndarray, np.ndarray] | None:
        """(pick, place) in world xy, or None for the no-op; `picked` is the vertex the last step took."""
        pose = self.pose(vertices, visible)
        error = np.linalg.norm(vertices[:, :2] - pose.targets(self.flat), axis=1)
        self._remember(error, picked)
        if self.done(nc, visible):
            return None
        places = pose.targets(self.flat, self.scale) + self.overshoot * (pose.targets(self.flat) - vertices[:, :2])
        for allow_tabu in (False, True):
            for group, rings in self._candidates(error, visible):
                for v in group:
                    if v in self._tabu and not allow_tabu:
                        continue
                    pick = find_pick(vertices, int(v), self.config, self.search_radius, rings)
                    if pick is not None and (allow_tabu or pick.vertex not in self._tabu):
                        self._last = (pick.vertex, float(error[pick.vertex]))
                        return pick.xy, places[pick.vertex]
        return None

    def _candidates(self, error: np.ndarray, visible: np.ndarray) -> list[tuple[np.ndarray, int]]:
        """Vertex groups to try in turn, each in order of urgency, with the grid rings a grasp may reach."""
        boundary = np.r_[self.corner_ids, self.edges]
        urgency = error[boundary] * np.r_[np.full(4, self.corner_weight), np.ones(len(self.edges))]
        inner = np.setdiff1d(np.arange(len(error)), boundary)
        return [(boundary[np.argsort(-urgency)][np.sort(urgency)[::-1] > self.tol], 1),
                (self.corner_ids[~visible], self.reveal_rings),
                (inner[np.argsort(-error[inner])][np.sort(error[inner])[::-1] > self.tol], 1)]

    def _remember(self, error: np.ndarray, picked: int) -> None:
        """Age the set-aside vertices; set aside the last one moved if the move barely helped."""
        self._tabu = {v: k - 1 for v, k in self._tabu.items() if k > 1}
        if self._last is not None and picked == self._last[0]:
            v, before = self._last
            if before - error[v] < self.min_gain * before:
                self._tabu[v] = self.tabu_steps
        self._last = None
