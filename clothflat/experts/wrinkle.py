"""The Wrinkle heuristic (Sun et al. 2013, as in Seita et al. 2020) on the true vertex positions."""

from __future__ import annotations

import numpy as np

from clothflat.env.config import ClothConfig
from clothflat.experts.base import Expert
from clothflat.experts.geometry import boundary_ids, find_pick, grid_neighbours


def largest_wrinkle(heights: np.ndarray, n: int, min_height: float) -> np.ndarray:
    """Vertex ids of the largest wrinkle: the grid-connected set of vertices raised above `min_height`
    with the largest summed height (empty when nothing is raised)."""
    raised = set(np.flatnonzero(heights > min_height).tolist())
    best, best_mass = [], 0.0
    while raised:
        stack, part = [raised.pop()], []
        while stack:
            v = stack.pop()
            part.append(v)
            for u in grid_neighbours(v, n):
                if u in raised:
                    raised.remove(u)
                    stack.append(u)
        mass = float(heights[part].sum())
        if mass > best_mass:
            best, best_mass = part, mass
    return np.array(sorted(best), dtype=int)


class WrinklePolicy(Expert):
    """Pull perpendicular to the largest wrinkle, from the cloth boundary.

    The wrinkle is the largest ridge of raised vertices (`largest_wrinkle`); its direction is the
    principal axis of their xy positions, weighted by height. The pick is the graspable boundary vertex
    where the perpendicular through the ridge's centre leaves the cloth (within `min_alignment` |cos|
    of it, farthest out, pulled away from the cloth's centroid); the place lies
    `pull_gain` x the ridge height (clipped to [`min_pull`, `max_pull`]) further out along that
    perpendicular. Without a ridge it pulls the boundary vertex nearest the cloth's centre outwards.
    At NC >= `stop_nc` it returns a no-op.
    """

    def __init__(self, seed: int = 0, config: ClothConfig | None = None, noise: float = 0.0,
                 stop_nc: float = 0.97, min_height: float = 0.008, pull_gain: float = 3.0,
                 min_pull: float = 0.03, max_pull: float = 0.1, min_alignment: float = 0.8):
        super().__init__(seed, config, noise)
        self.stop_nc = stop_nc
        self.min_height = min_height
        self.pull_gain = pull_gain
        self.min_pull = min_pull
        self.max_pull = max_pull
        self.min_alignment = min_alignment
        self.boundary = boundary_ids(self.config.resolution)

    def __call__(self, obs: dict, info: dict) -> np.ndarray:
        vertices = np.asarray(info["vertices"])
        if info["nc"] >= self.stop_nc:
            return self.noop(vertices)
        heights = vertices[:, 2] - self.config.vertex_radius
        ridge = largest_wrinkle(heights, self.config.resolution, self.min_height)
        xy = vertices[:, :2]
        if len(ridge) >= 2:
            w = heights[ridge] / heights[ridge].sum()
            centre = w @ xy[ridge]
            spread = (xy[ridge] - centre).T @ ((xy[ridge] - centre) * w[:, None])
            axis = np.linalg.eigh(spread)[1][:, -1]
            normal = np.array([-axis[1], axis[0]])
            pull = np.clip(self.pull_gain * heights[ridge].max(), self.min_pull, self.max_pull)
        else:
            centre = xy.mean(axis=0)
            normal = None
            pull = self.min_pull
        for v, direction in self._pull_points(xy, centre, normal):
            pick = find_pick(vertices, v, self.config, 0.02)
            if pick is not None:
                return self.act(pick.xy, xy[pick.vertex] + pull * direction)
        return self.noop(vertices)

    def _pull_points(self, xy: np.ndarray, centre: np.ndarray, normal: np.ndarray | None):
        """Boundary vertices to pull, best first, each with its unit pull direction (always away from the
        cloth's centroid, so a pull spreads the cloth)."""
        rel = xy[self.boundary] - centre
        dist = np.linalg.norm(rel, axis=1) + 1e-9
        outward = xy[self.boundary] - xy.mean(axis=0)
        if normal is None:  # no ridge: the boundary vertex nearest the centre, outwards
            return [(int(self.boundary[i]), outward[i] / np.linalg.norm(outward[i] + 1e-12))
                    for i in np.argsort(dist)]
        along = rel @ normal
        direction = np.where((along >= 0)[:, None], normal, -normal)
        alignment = np.abs(along) / dist  # |cos| of the angle between (vertex - ridge) and the perpendicular
        # where the perpendicular through the ridge leaves the cloth: well aligned, far out, pulled outwards
        score = np.abs(along) / dist.max() - 2.0 * (alignment < self.min_alignment) \
            - 4.0 * (np.sum(direction * outward, axis=1) <= 0)
        return [(int(self.boundary[i]), direction[i]) for i in np.argsort(-score)]
