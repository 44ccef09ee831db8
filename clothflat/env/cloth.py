"""The MuJoCo cloth scene: model building, the grasp, the pick-and-place primitive and state get/set."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothflat.env.camera import CAMERA_HEIGHT, CAMERA_NAME, mujoco
from clothflat.env.config import ClothConfig
from clothflat.env.coverage import coverage_area

STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
)
PARK_POSITION = (0.0, 0.0, 0.5)  # where the picker waits between actions
POSITION_LIMIT = 5.0  # a vertex this far from the origin (m) means the simulation diverged


class SimulationDiverged(RuntimeError):
    """The physics produced NaN, a bad-acceleration warning, runaway positions or a MuJoCo fatal error."""


@dataclass
class PickPlaceResult:
    """What one pick-and-place did."""

    mispick: bool
    vertex: int  # grasped vertex id, -1 on a mis-pick
    sim_steps: int
    safe_rerun: bool = False  # the action diverged at the fast settings and was re-run at the safe ones


def build_xml(config: ClothConfig) -> str:
    """MJCF of the table, the top-down camera, the mocap gripper and the flexcomp cloth."""
    c = config
    n = c.resolution
    selfcollide = "auto" if c.self_collision else "none"
    return f"""
<mujoco model="clothflat">
  <option timestep="{c.timestep}" integrator="Euler" solver="CG" iterations="{c.solver_iterations}"
          tolerance="{c.solver_tolerance}" cone="elliptic" noslip_iterations="{c.noslip_iterations}"
          ccd_iterations="{c.ccd_iterations}" ccd_tolerance="{c.ccd_tolerance}"/>
  <visual>
    <global offwidth="{max(c.image_size, 640)}" offheight="{max(c.image_size, 640)}"/>
    <quality shadowsize="0"/>
    <headlight ambient="0.15 0.15 0.15" diffuse="0.1 0.1 0.1" specular="0 0 0"/>
    <map znear="0.01" zfar="2"/>
  </visual>
  <worldbody>
    <light name="key" pos="0.3 -0.3 1.2" dir="-0.25 0.25 -1" directional="true" diffuse="0.55 0.55 0.55"
           specular="0.1 0.1 0.1" castshadow="false"/>
    <light name="fill" pos="0 0 1.5" dir="0 0 -1" directional="true" diffuse="0.2 0.2 0.2"
           specular="0 0 0" castshadow="false"/>
    <geom name="table" type="plane" size="2 2 0.1" rgba="0.25 0.27 0.3 1" friction="{c.friction}"/>
    <camera name="{CAMERA_NAME}" pos="0 0 {CAMERA_HEIGHT}" projection="orthographic"
            fovy="{2 * c.view_half_extent}"/>
    <body name="gripper" mocap="true" pos="{' '.join(map(str, PARK_POSITION))}"/>
    <flexcomp name="cloth" type="grid" dim="2" count="{n} {n} 1" spacing="{c.spacing} {c.spacing} {c.spacing}"
              pos="0 0 {c.vertex_radius}" mass="{c.mass}" radius="{c.vertex_radius}" rgba="0.85 0.45 0.2 1">
      <contact selfcollide="{selfcollide}" condim="{c.cloth_condim}" friction="{c.friction}"/>
      <edge equality="true" solref="{c.edge_solref[0]} {c.edge_solref[1]}"/>
      <elasticity young="{c.young}" thickness="{c.thickness}" elastic2d="bend" damping="{c.damping}"/>
    </flexcomp>
  </worldbody>
  <equality>
    <connect name="grasp" body1="cloth_0" body2="gripper" anchor="0 0 0" active="false"/>
  </equality>
</mujoco>
"""


def grasp_vertex(vertices: np.ndarray, xy: np.ndarray, reach: float, tie_band: float) -> int | None:
    """The grasp rule: the top-most vertex within `reach` of world point `xy` (None: a mis-pick).

    Candidates within `tie_band` of the highest count as top-most; of those the nearest in xy wins.
    """
    dist = np.linalg.norm(vertices[:, :2] - np.asarray(xy)[None, :], axis=1)
    near = dist <= reach
    if not near.any():
        return None
    top = near & (vertices[:, 2] >= vertices[near, 2].max() - tie_band)
    return int(np.flatnonzero(top)[np.argmin(dist[top])])


class ClothSim:
    """A cloth on a table with one mocap picker; all positions are world metres."""

    def __init__(self, config: ClothConfig | None = None):
        self.config = config or ClothConfig()
        self.model = mujoco.MjModel.from_xml_string(build_xml(self.config))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.vertex_bodies = m.flex_vertbodyid.copy()
        self.triangles = m.flex_elem.reshape(-1, 3).copy()
        adr = m.jnt_qposadr[m.body_jntadr[self.vertex_bodies]]
        self._qpos_index = adr[:, None] + np.arange(3)[None, :]  # slide joints x, y, z per vertex
        self._body_pos0 = m.body_pos[self.vertex_bodies].copy()
        self._grasp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "grasp")
        self._mocap = m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "gripper")]
        n = self.config.resolution
        self.corner_ids = np.array([0, n - 1, n * (n - 1), n * n - 1])
        self.divergences = 0
        self.safe_reruns = 0
        self.settle(self.config.settle_time)
        self.canonicalise()
        self.flat_state = self.get_state()
        self.flat_coverage = coverage_area(self.vertices(), self.triangles)

    # --- geometry -------------------------------------------------------------------------------
    def vertices(self) -> np.ndarray:
        """Current vertex positions (V, 3), read from qpos so they are exact after any step."""
        return self.data.qpos[self._qpos_index] + self._body_pos0

    def vertex_qpos(self) -> np.ndarray:
        """The joint positions of the vertices (V * 3,): with `canonicalise`, all of a resting state."""
        return self.data.qpos.copy()

    def set_vertex_qpos(self, qpos: np.ndarray) -> None:
        """Restore a resting state from `vertex_qpos` exactly."""
        qpos = np.asarray(qpos, dtype=np.float64)
        if qpos.shape != (self.model.nq,):
            raise ValueError(f"resting state must be {self.model.nq} finite joint positions, got shape {qpos.shape}")
        if not np.all(np.isfinite(qpos)):
            raise ValueError(f"resting state holds {int((~np.isfinite(qpos)).sum())} non-finite joint positions")
        if np.abs(qpos).max(initial=0.0) > POSITION_LIMIT:  # the same bound that flags a diverged simulation
            far = int((np.abs(qpos) > POSITION_LIMIT).sum())
            raise ValueError(f"resting state holds {far} joint positions beyond {POSITION_LIMIT} m "
                             f"(largest {np.abs(qpos).max():.3g}): not a cloth on this table")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.canonicalise()

    def set_vertices(self, positions: np.ndarray) -> None:
        """Place the vertices at `positions` (V, 3) with zero velocity."""
        self.data.qpos[self._qpos_index] = np.asarray(positions, dtype=np.float64) - self._body_pos0
        self.canonicalise()

    def coverage(self) -> float:
        """Area (m^2) of the cloth's projection on the table."""
        return coverage_area(self.vertices(), self.triangles)

    # --- state ----------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """The full integration state (positions, velocities, warm start, mocap, equality flags, time)."""
        state = np.empty(mujoco.mj_stateSize(self.model, STATE_SPEC))
        mujoco.mj_getState(self.model, self.data, state, STATE_SPEC)
        return state

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from `get_state` exactly."""
        state = np.asarray(state, dtype=np.float64)
        size = mujoco.mj_stateSize(self.model, STATE_SPEC)
        if state.shape != (size,):
            raise ValueError(f"state has shape {state.shape}, expected ({size},) for this cloth configuration")
        if not np.all(np.isfinite(state)):
            raise ValueError("state contains NaN or infinite values")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        self.data.eq_active[self._grasp] = 0
        mujoco.mj_forward(self.model, self.data)

    def canonicalise(self) -> None:
        """Zero velocities, warm start and time and park the picker: a resting state is its positions alone."""
        self.release()
        self.data.mocap_pos[self._mocap] = PARK_POSITION
        self.data.qvel[:] = 0.0
        self.data.qacc_warmstart[:] = 0.0
        self.data.time = 0.0
        mujoco.mj_forward(self.model, self.data)

    def sync(self) -> None:
        """Recompute derived quantities (positions of bodies, contacts) before rendering."""
        mujoco.mj_forward(self.model, self.data)

    # --- grasp and motion -----------------------------------------------------------------------
    def find_grasp_vertex(self, xy: np.ndarray) -> int | None:
        """The vertex the picker takes at world point `xy`, or None (a mis-pick); see `grasp_vertex`."""
        c = self.config
        return grasp_vertex(self.vertices(), xy, c.grasp_reach, c.grasp_tie_band)

    def grasp(self, vertex: int) -> None:
        """Attach the picker to `vertex` where it lies."""
        m, d = self.model, self.data
        d.mocap_pos[self._mocap] = self.vertices()[vertex]
        m.eq_obj1id[self._grasp] = self.vertex_bodies[vertex]
        m.eq_data[self._grasp, :6] = 0.0
        d.eq_active[self._grasp] = 1

    def release(self) -> None:
        """Let go of the grasped vertex."""
        self.data.eq_active[self._grasp] = 0

    def move_to(self, target: np.ndarray, speed: float) -> int:
        """Move the picker in a straight line to `target` (3,) at `speed`; returns physics steps."""
        start = self.data.mocap_pos[self._mocap].copy()
        target = np.asarray(target, dtype=np.float64)
        steps = max(1, int(np.ceil(np.linalg.norm(target - start) / (speed * self.model.opt.timestep))))
        for k in range(1, steps + 1):
            self.data.mocap_pos[self._mocap] = start + (target - start) * (k / steps)
            self._step()
        self._check_finite()
        return steps

    def _step(self) -> None:
        """One physics step; MuJoCo running out of constraint memory (a contact burst) counts as diverging."""
        try:
            mujoco.mj_step(self.model, self.data)
        except mujoco.FatalError as err:
            raise SimulationDiverged(f"MuJoCo stopped: {err}") from err

    def settle(self, max_time: float) -> int:
        """Step until the cloth is still (max |qvel| below the threshold for a few steps) or `max_time`."""
        c = self.config
        still = 0
        steps = int(round(max_time / self.model.opt.timestep))
        for k in range(1, steps + 1):
            self._step()
            if not c.early_settle_exit:
                continue
            still = still + 1 if np.abs(self.data.qvel).max() < c.settle_velocity else 0
            if still >= c.settle_steps_still:
                steps = k
                break
        self._check_finite()
        return steps

    def pick_and_place(self, pick_xy: np.ndarray, place_xy: np.ndarray) -> PickPlaceResult:
        """Grasp at `pick_xy`, lift, carry to `place_xy`, lower, release, settle (world metres).

        An action that diverges is re-run once from the state before it at the safe physics settings;
        if that diverges too, the state is restored and SimulationDiverged raised.
        """
        vertex = self.find_grasp_vertex(pick_xy)
        if vertex is None:
            return PickPlaceResult(mispick=True, vertex=-1, sim_steps=0)
        before = self.get_state()
        try:
            return PickPlaceResult(False, vertex, self._carry(vertex, place_xy))
        except SimulationDiverged:
            self.set_state(before)
            if self.config.safe() == self.config:  # already at the safe settings: nothing to re-run at
                self.divergences += 1
                raise
        self.safe_reruns += 1
        self._use_physics(self.config.safe())
        try:
            return PickPlaceResult(False, vertex, self._carry(vertex, place_xy), safe_rerun=True)
        except SimulationDiverged:
            self.divergences += 1
            self.set_state(before)
            raise
        finally:
            self._use_physics(self.config)

    def _carry(self, vertex: int, place_xy: np.ndarray) -> int:
        """The motion of one pick-and-place from the grasp to the settled release; returns physics steps."""
        c = self.config
        warnings = self._warning_count()
        self.grasp(vertex)
        start = self.vertices()[vertex]
        lift = max(c.lift_height, start[2] + 0.01)
        steps = self.move_to([start[0], start[1], lift], c.move_speed)
        steps += self.move_to([place_xy[0], place_xy[1], lift], c.move_speed)
        steps += self.move_to([place_xy[0], place_xy[1], c.release_height], c.move_speed)
        self.release()
        steps += self.settle(c.settle_time)
        if self._warning_count() != warnings:
            raise SimulationDiverged("MuJoCo reported a bad acceleration, position or velocity")
        return steps

    def _use_physics(self, config: ClothConfig) -> None:
        """Switch the step size and solver iterations of the compiled model."""
        opt = self.model.opt
        opt.timestep, opt.iterations, opt.noslip_iterations = (
            config.timestep, config.solver_iterations, config.noslip_iterations)

    def _warning_count(self) -> int:
        return int(sum(self.data.warning[w].number for w in _DIVERGENCE_WARNINGS))

    def _check_finite(self) -> None:
        q = self.data.qpos
        if not np.all(np.isfinite(q)) or np.abs(q).max() > POSITION_LIMIT:
            raise SimulationDiverged("cloth positions became NaN or ran away")
