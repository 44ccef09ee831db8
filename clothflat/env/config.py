"""Configuration of the cloth scene, the pick-and-place primitive and the camera."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np


PHYSICS = ("safe", "fast")  # the names of the physics presets (ClothConfig.for_physics)
_TYPE_NAMES = {"float": "a finite number", "int": "an integer", "bool": "true or false",
               "tuple[float, float]": "a pair of finite numbers"}


def _has_type(value, annotation: str) -> bool:
    """Whether a field's value is of its annotated type (bools are not numbers here, numbers are finite)."""
    def number(x) -> bool:
        return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_)) \
            and bool(np.isfinite(x))

    if annotation == "bool":
        return isinstance(value, (bool, np.bool_))
    if annotation == "int":
        return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))
    if annotation == "float":
        return number(value)
    if annotation == "tuple[float, float]":
        return isinstance(value, (tuple, list)) and len(value) == 2 and all(number(x) for x in value)
    return True


@dataclass(frozen=True)
class ClothConfig:
    """Every physical and rendering parameter of the environment.

    Defaults follow the MuJoCo settings measured in reference section 7; the pick-and-place numbers
    follow the authors' primitive (reference section 1) scaled to what MuJoCo needs.
    """

    # Cloth
    size: float = 0.3  # side of the square cloth (m)
    resolution: int = 16  # vertices per side
    vertex_radius: float = 0.004  # collision radius of each vertex (m)
    mass: float = 0.05  # total cloth mass (kg)
    young: float = 3e4  # Young's modulus of the 2-D elasticity plugin (Pa)
    thickness: float = 1e-3  # shell thickness (m)
    damping: float = 1e-3  # elastic damping
    friction: float = 0.8  # sliding friction, cloth and table
    edge_solref: tuple[float, float] = (0.004, 1.0)  # stiffness of the edge equality
    self_collision: bool = False  # cloth-cloth contacts (needs a longer solver; off by default)

    # Physics (reference section 7). `ClothConfig.fast()` steps at 10 ms with 10 iterations and no noslip
    # pass, 2.9x faster per action (README "Simulation speed and fidelity"); an action that diverges at
    # the main settings is re-run once at the safe_* ones (a no-op when they are the same, as by default).
    timestep: float = 0.005
    solver_iterations: int = 30
    solver_tolerance: float = 1e-4
    noslip_iterations: int = 2
    safe_timestep: float = 0.005
    safe_solver_iterations: int = 30
    safe_noslip_iterations: int = 2

    # Pick-and-place primitive
    picker_radius: float = 0.015  # a vertex within max(radius, grid spacing) of the pick point can be grasped
    grasp_tie_band: float = 0.002  # vertices this close (m) to the highest candidate count as top-most
    lift_height: float = 0.08  # height of the carry above the table (m)
    move_speed: float = 0.8  # gripper speed while lifting, carrying and lowering (m/s)
    release_height: float = 0.01  # height above the table at which the vertex is released (m)
    settle_velocity: float = 0.02  # settle ends when max |qvel| falls below this (m/s) ...
    settle_steps_still: int = 3  # ... for this many consecutive steps
    settle_time: float = 0.3  # or after this long (s)
    early_settle_exit: bool = True  # False waits the whole settle_time (the benchmark's baseline)

    # Camera (top-down, orthographic)
    image_size: int = 64
    view_half_extent: float = 0.2727  # half the side of the viewed square (m): flat cloth spans +-0.55

    # Episode
    max_steps: int = 20

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not _has_type(value, f.type):
                raise ValueError(f"ClothConfig.{f.name}={value!r} is not {_TYPE_NAMES.get(f.type, f.type)}")
        checks = {
            "size": self.size > 0,
            "vertex_radius": self.vertex_radius > 0,
            "young": self.young > 0,
            "thickness": self.thickness > 0,
            "damping": self.damping >= 0,
            "friction": self.friction >= 0,
            "edge_solref": self.edge_solref[0] > 0 and self.edge_solref[1] > 0,
            "solver_tolerance": self.solver_tolerance > 0,
            "grasp_tie_band": self.grasp_tie_band >= 0,
            "lift_height": self.lift_height > 0,
            "release_height": 0 <= self.release_height < self.lift_height,
            "settle_velocity": self.settle_velocity > 0,
            "settle_steps_still": self.settle_steps_still >= 1,
            "resolution": self.resolution >= 3,
            "mass": self.mass > 0,
            "timestep": self.timestep > 0,
            "safe_timestep": self.safe_timestep > 0,
            "solver_iterations": self.solver_iterations >= 1,
            "safe_solver_iterations": self.safe_solver_iterations >= 1,
            "noslip_iterations": self.noslip_iterations >= 0,
            "safe_noslip_iterations": self.safe_noslip_iterations >= 0,
            "image_size": self.image_size >= 8,
            "view_half_extent": self.view_half_extent > 0,
            "max_steps": self.max_steps >= 1,
            "picker_radius": self.picker_radius > 0,
            "move_speed": self.move_speed > 0,
            "settle_time": self.settle_time >= 0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"ClothConfig.{name}={getattr(self, name)!r} is out of range")

    @property
    def spacing(self) -> float:
        """Distance between neighbouring vertices of the flat grid (m)."""
        return self.size / (self.resolution - 1)

    @property
    def grasp_reach(self) -> float:
        """How far from the pick point (m) a vertex can be grasped: max(picker radius, grid spacing)."""
        return max(self.picker_radius, self.spacing)

    def flat_positions(self) -> np.ndarray:
        """Vertex xy (V, 2) of the flat cloth centred at the origin; vertex id = ix * resolution + iy."""
        axis = (np.arange(self.resolution) - (self.resolution - 1) / 2) * self.spacing
        ix, iy = np.meshgrid(axis, axis, indexing="ij")
        return np.stack([ix.ravel(), iy.ravel()], axis=1)

    @classmethod
    def fast(cls, **fields) -> "ClothConfig":
        """The fast physics preset: 10 ms steps, 10 solver iterations, no noslip pass (the safe settings stay
        the fallback). Not the default: it changes what learned policies achieve (README)."""
        return cls(**{"timestep": 0.01, "solver_iterations": 10, "noslip_iterations": 0, **fields})

    @classmethod
    def for_physics(cls, physics: str) -> "ClothConfig":
        """The default ('safe') or the fast ('fast') physics, by name; another name is refused."""
        if physics not in PHYSICS:
            raise ValueError(f"physics {physics!r}: choose one of {PHYSICS}")
        return cls.fast() if physics == "fast" else cls()

    def safe(self) -> "ClothConfig":
        """The same scene with the safe physics settings as its main ones (the defaults)."""
        return replace(self, timestep=self.safe_timestep, solver_iterations=self.safe_solver_iterations,
                       noslip_iterations=self.safe_noslip_iterations)

    def to_dict(self) -> dict:
        """Plain-data form, for metadata files."""
        return asdict(self)

    @classmethod
    def from_dict(cls, values: dict) -> "ClothConfig":
        """Build from a dict, refusing unknown keys by name."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"unknown ClothConfig field(s): {', '.join(unknown)}")
        values = dict(values)
        if isinstance(values.get("edge_solref"), list):  # JSON and YAML give lists
            values["edge_solref"] = tuple(values["edge_solref"])
        return cls(**values)

