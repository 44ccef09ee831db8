"""Seeded crumpling of the flat cloth into a fresh initial state (after the authors' recipe)."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from clothflat.env.cloth import ClothSim, SimulationDiverged


@dataclass(frozen=True)
class CrumpleConfig:
    """How a crumpled start is made: lift one vertex and drop it, optionally dragging it first.

    An intensity u ~ U(0, 1)^`intensity_power` per instance sets the lift height and the drag distance,
    so gentle disturbances (high NC, tiers 0-1) and hard ones (tiers 3-4) are both sampled.
    """

    min_lift: float = 0.01  # lift height at intensity 0 (m)
    max_lift: float = 0.4  # lift height at intensity 1 (m), the authors' drop height
    intensity_power: float = 0.75  # >1 favours gentle disturbances, <1 hard ones
    drag_probability: float = 0.7
    max_drag: float = 0.45  # drag distance at intensity 1 (m), at a height of `drag_height`
    drag_height: float = 0.1
    lift_speed: float = 0.8  # m/s
    flip_probability: float = 0.5
    drop_time: float = 1.0  # settle cap after the drop (s)

    def to_dict(self) -> dict:
        """Plain-data form, for metadata files."""
        return asdict(self)

    @classmethod
    def for_physics(cls, physics: str) -> "CrumpleConfig":
        """The crumple that goes with a physics preset's name: the defaults, tuned at v2 so that every tier
        is populated (docs/physics-v2.md), and for v1 ('v1', 'v1-fast') the crumple its bank was made with."""
        return cls(**V1_CRUMPLE) if physics.startswith("v1") else cls()


# The crumple of physics v1 (clothflat 0.6 and before): at v2 it left the cloth flatter (6 of 100 states in
# tier 4, against 30 at v1).
V1_CRUMPLE = {"intensity_power": 1.0, "max_drag": 0.3, "drag_probability": 0.7, "drag_height": 0.1}


MAX_ATTEMPTS = 10


def crumple(sim: ClothSim, rng: np.random.Generator, config: CrumpleConfig | None = None) -> dict:
    """Crumple the cloth from flat; returns the parameters drawn. The result is at rest (canonical).

    A draw whose simulation diverges is discarded and the next one from the same `rng` is taken, so the
    result stays a function of the seed.
    """
    for attempt in range(MAX_ATTEMPTS):
        try:
            config = config or CrumpleConfig.for_physics(sim.config.physics)
            return {**_crumple_once(sim, rng, config), "attempt": attempt}
        except SimulationDiverged:
            sim.divergences += 1
    raise SimulationDiverged(f"crumpling diverged {MAX_ATTEMPTS} times in a row")


def _crumple_once(sim: ClothSim, rng: np.random.Generator, c: CrumpleConfig) -> dict:
    sim.set_state(sim.flat_state)
    intensity = float(rng.uniform() ** c.intensity_power)
    vertex = int(rng.integers(len(sim.vertices())))
    lift = c.min_lift + intensity * (c.max_lift - c.min_lift)
    start = sim.vertices()[vertex]
    sim.grasp(vertex)
    sim.move_to([start[0], start[1], start[2] + lift], c.lift_speed)
    drag = bool(rng.uniform() < c.drag_probability)
    if drag:
        angle = rng.uniform(0, 2 * np.pi)
        dist = intensity * c.max_drag
        target = start[:2] + dist * np.array([np.cos(angle), np.sin(angle)])
        height = min(start[2] + lift, c.drag_height) if intensity > 0.25 else start[2] + lift
        sim.move_to([target[0], target[1], height], c.lift_speed)
    sim.release()
    sim.settle(c.drop_time)
    rotation = float(rng.uniform(0, 2 * np.pi))
    flip = bool(rng.uniform() < c.flip_probability)
    sim.set_vertices(_recentre_rotate_flip(sim.vertices(), rotation, flip))
    sim.settle(c.drop_time)
    sim.canonicalise()
    return {"vertex": vertex, "intensity": intensity, "lift": lift, "drag": drag, "rotation": rotation, "flip": flip}


def _recentre_rotate_flip(verts: np.ndarray, rotation: float, flip: bool) -> np.ndarray:
    """Move the centroid over the origin, rotate about z, and optionally turn the cloth over (about x)."""
    v = verts.copy()
    v[:, :2] -= v[:, :2].mean(axis=0)
    if flip:
        low, high = v[:, 2].min(), v[:, 2].max()
        v[:, 1] = -v[:, 1]
        v[:, 2] = low + high - v[:, 2]
    cos, sin = np.cos(rotation), np.sin(rotation)
    x, y = v[:, 0].copy(), v[:, 1].copy()
    v[:, 0], v[:, 1] = cos * x - sin * y, sin * x + cos * y
    return v
