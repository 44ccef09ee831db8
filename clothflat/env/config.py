"""Configuration of the cloth scene, the pick-and-place primitive and the camera."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np


# The task presets (ClothConfig.for_physics): physics and camera framing. Task v3 is physics v2 seen at the
# paper's framing (FRAMINGS["paper"]); v2 and v1 are the earlier tasks at the close framing, so a record that
# names "v2" or "v1" (written before framings had names) names its task correctly.
PHYSICS = ("v3", "v3-fast", "v2", "v2-fast", "v1", "v1-fast")
DEFAULT_PHYSICS = "v3"
# Half the viewed square's side (m). "paper": the flat 0.3 m cloth's half side is 0.306 in pixel space, as the
# authors' 0.4 m fabric under their 45-degree camera at 1.5 m (about 0.31); "close": clothflat before 1.0
# (0.55: the flat cloth fills 30% of the image and its corners reach the border).
FRAMINGS = {"paper": 0.49, "close": 0.2727}
# Names that results and banks recorded before the physics had versions: the old default and fast presets.
LEGACY_PHYSICS = {"safe": "v1", "fast": "v1-fast"}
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
    self_collision: bool = True  # cloth-cloth contacts: layers cannot pass through each other
    cloth_condim: int = 3  # contact dimensionality of the cloth: 3 = layers with friction (`friction`); 1 =
    # frictionless cloth-cloth contact (the table's contacts take the larger condim, so it keeps friction)

    # Physics: the defaults are physics "v2" (docs/physics-v2.md); `ClothConfig.for_physics` names the
    # others ("v1": no cloth-cloth contact, the physics before 0.7.0; "-fast": fewer, longer steps). An
    # action that diverges at the main settings is re-run once at the safe_* ones (at v1 they are the
    # same, so nothing is re-run).
    timestep: float = 0.01
    solver_iterations: int = 15
    solver_tolerance: float = 1e-4
    noslip_iterations: int = 0
    ccd_iterations: int = 35  # convex collision (cloth-cloth narrow phase) iterations, MuJoCo's default
    ccd_tolerance: float = 1e-6  # and its tolerance, MuJoCo's default
    safe_timestep: float = 0.005
    safe_solver_iterations: int = 30
    safe_noslip_iterations: int = 0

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
    view_half_extent: float = 0.49  # half the side of the viewed square (m): FRAMINGS["paper"], flat cloth +-0.31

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
            "cloth_condim": self.cloth_condim in (1, 3, 4, 6),
            "mass": self.mass > 0,
            "timestep": self.timestep > 0,
            "safe_timestep": self.safe_timestep > 0,
            "solver_iterations": self.solver_iterations >= 1,
            "safe_solver_iterations": self.safe_solver_iterations >= 1,
            "noslip_iterations": self.noslip_iterations >= 0,
            "ccd_iterations": self.ccd_iterations >= 1,
            "ccd_tolerance": self.ccd_tolerance > 0,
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
    def from_record(cls, values: dict) -> "ClothConfig":
        """A config stored in a bank, dataset or result: one written before physics v2 existed (it has no
        `cloth_condim`) ran at v1, so the fields it lacks are v1's, not today's defaults."""
        return cls.from_dict(values if "cloth_condim" in values else {**_V1, **values})

    @classmethod
    def for_physics(cls, physics: str = DEFAULT_PHYSICS, **fields) -> "ClothConfig":
        """The task preset `physics` ('v3' the default: physics v2 at the paper's framing; 'v2' and 'v1' at
        the close framing; each with a '-fast' twin; the legacy names 'safe' and 'fast' mean 'v1' and
        'v1-fast'), with other `fields` set; another name is refused."""
        return cls(**{**physics_settings(physics), **fields})

    @property
    def physics(self) -> str:
        """The name of the task preset (physics and framing) whose settings this config has, or 'custom'."""
        mine = {name: getattr(self, name) for name in TASK_FIELDS}
        return next((name for name in PHYSICS if physics_settings(name) == mine), "custom")

    @property
    def framing(self) -> str:
        """The name of the camera framing (a key of FRAMINGS), or 'custom'."""
        return next((name for name, half in FRAMINGS.items() if half == self.view_half_extent), "custom")

    def safe(self) -> "ClothConfig":
        """The same scene with its safe_* physics settings as its main ones."""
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


PHYSICS_FIELDS = ("self_collision", "cloth_condim", "timestep", "solver_iterations", "solver_tolerance",
                  "noslip_iterations", "ccd_iterations", "ccd_tolerance", "safe_timestep", "safe_solver_iterations",
                  "safe_noslip_iterations")
_V1 = {"self_collision": False, "cloth_condim": 3, "timestep": 0.005, "solver_iterations": 30,
       "solver_tolerance": 1e-4, "noslip_iterations": 2, "ccd_iterations": 35, "ccd_tolerance": 1e-6,
       "safe_timestep": 0.005, "safe_solver_iterations": 30, "safe_noslip_iterations": 2}
_V2 = {name: getattr(ClothConfig, name) for name in PHYSICS_FIELDS}  # the dataclass defaults
_V2_FAST = {**_V2, "timestep": 0.02, "solver_iterations": 6}
_V1_FAST = {**_V1, "timestep": 0.01, "solver_iterations": 10, "noslip_iterations": 0}
TASK_FIELDS = (*PHYSICS_FIELDS, "view_half_extent")
_PAPER, _CLOSE = ({"view_half_extent": FRAMINGS[name]} for name in ("paper", "close"))
_PRESETS = {"v3": {**_V2, **_PAPER}, "v3-fast": {**_V2_FAST, **_PAPER}, "v2": {**_V2, **_CLOSE},
            "v2-fast": {**_V2_FAST, **_CLOSE}, "v1": {**_V1, **_CLOSE}, "v1-fast": {**_V1_FAST, **_CLOSE}}


def physics_settings(physics: str) -> dict:
    """The physics and framing fields of the task preset `physics` (a legacy name is read as its versioned
    one)."""
    name = LEGACY_PHYSICS.get(physics, physics)
    if name not in _PRESETS:
        raise ValueError(f"physics {physics!r}: choose one of {', '.join(PHYSICS)}")
    return dict(_PRESETS[name])


def task_framing(task: str | None) -> str:
    """The camera framing of a task preset ('custom' for another name); None (a record from before tasks had
    framings) is 'close'."""
    if task is None:
        return "close"
    return ClothConfig.for_physics(task).framing if physics_name_or_none(task) else "custom"


def physics_name_or_none(physics: str) -> str | None:
    """The versioned name of a task preset, or None for a name that is none."""
    name = LEGACY_PHYSICS.get(physics, physics)
    return name if name in _PRESETS else None


def physics_name(physics: str) -> str:
    """The versioned name of a physics preset ('safe' -> 'v1'); an unknown name is refused."""
    physics_settings(physics)
    return LEGACY_PHYSICS.get(physics, physics)
