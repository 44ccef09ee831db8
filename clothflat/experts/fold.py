"""Expert folding policies: flatten (oracle), fold by a short pick-and-place sequence, flatten again."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.base import Expert
from clothflat.experts.geometry import find_pick
from clothflat.experts.oracle import OraclePolicy


def fold_steps(variant: str, n: int) -> list[tuple[tuple[int, int], tuple[float, float]]]:
    """The fold as ((ix, iy) of the vertex to carry, (ix, iy) grid point of the flat layout to put it on).

    Grid x (ix) runs along world +x, grid y (iy) along world +y of the unrotated flat layout; "left"
    carries the +x half onto the -x half, "up" the -y half onto the +y half.
    """
    m = n - 1
    third = round(m / 3)
    mid = (m + 1) // 2
    corners = [(0, 0), (0, m), (m, 0), (m, m)]  # the env's corner order
    opposite = {0: 3, 1: 2, 2: 1, 3: 0}
    steps = {
        "half-left": [((m, 0), (0, 0)), ((m, m), (0, m))],
        "half-right": [((0, 0), (m, 0)), ((0, m), (m, m))],
        "half-up": [((0, 0), (0, m)), ((m, 0), (m, m))],
        "half-down": [((0, m), (0, 0)), ((m, m), (m, 0))],
        "corners-centre": [(c, (m / 2, m / 2)) for c in corners],
        "quarter": [((m, 0), (0, 0)), ((m, m), (0, m)), ((m, m), (0, 0)), ((mid, m), (mid, 0))],
        "thirds": [((m, 0), (m - 2 * third, 0)), ((m, m), (m - 2 * third, m)),
                   ((0, 0), (2 * third, 0)), ((0, m), (2 * third, m))],
        "double-diagonal": [((0, 0), (m, m)), ((0, m), (m, 0))],
    }
    for k in range(4):
        steps[f"diagonal-{k}"] = [(corners[k], corners[opposite[k]])]
    if variant not in steps:
        raise ValueError(f"unknown fold {variant!r}; choose one of {sorted(steps)}")
    return steps[variant]


FOLDS = ("half-left", "half-right", "half-up", "half-down", "diagonal-0", "diagonal-1", "diagonal-2",
         "diagonal-3", "corners-centre", "quarter", "thirds", "double-diagonal")


class FoldPolicy(Expert):
    """Flatten with the oracle until NC >= `fold_nc` with all corners visible, then fold (`fold_steps`),
    then flatten again with the oracle.

    Fold targets are fixed when the fold starts, from the oracle's pose fit of the flat cloth; each carried
    vertex is picked with the occlusion-aware search (it or a grid neighbour); a step whose vertex
    cannot be grasped is skipped.
    """

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0,
                 variant: str = "half-left", fold_nc: float = 0.97, **oracle):
        super().__init__(seed, config, noise)
        self.variant = variant
        self.fold_nc = fold_nc
        self.oracle = OraclePolicy(seed, self.config, **oracle)
        n = self.config.resolution
        self.steps = [(ix * n + iy, np.array(dest, dtype=float)) for (ix, iy), dest in fold_steps(variant, n)]
        self.reset()

    def reset(self) -> None:
        """Back to the first phase."""
        self.oracle.reset()
        self.phase = "flatten"
        self._queue: list[tuple[int, np.ndarray]] = []

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        vertices = np.asarray(info["vertices"])
        visible = np.asarray(info["corners_visible"], dtype=bool)
        if self.phase == "flatten" and info["nc"] >= self.fold_nc and visible.all():
            self.phase, self._queue = "fold", self._plan_fold(vertices, visible)
        while self.phase == "fold" and self._queue:
            vertex, place = self._queue.pop(0)
            pick = find_pick(vertices, vertex, self.config, self.oracle.search_radius)
            if pick is not None:
                return self.act(pick.xy, place)
        if self.phase == "fold":
            self.phase = "unfold"
            self.oracle.reset()
        move = self.oracle.plan(vertices, info["nc"], visible, info.get("picked_vertex", -1))
        return self.noop(vertices) if move is None else self.act(*move)

    def _plan_fold(self, vertices: np.ndarray, visible: np.ndarray) -> list[tuple[int, np.ndarray]]:
        """World place points of the fold steps, from the current pose of the flat layout."""
        n = self.config.resolution
        pose = self.oracle.pose(vertices, visible)
        axis = (np.arange(n) - (n - 1) / 2) * self.config.spacing
        return [(v, pose.targets(np.interp(dest, np.arange(n), axis))) for v, dest in self.steps]
