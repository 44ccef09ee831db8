"""ClothFlattenEnv: the Gymnasium environment for pick-and-place cloth flattening."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from clothflat.env.camera import Camera, pixel_to_world, silhouette, world_to_pixel
from clothflat.env.cloth import ClothSim, SimulationDiverged
from clothflat.env.config import ClothConfig
from clothflat.env.coverage import corners_visible, is_success, normalised_coverage, normalised_improvement
from clothflat.env.crumple import CrumpleConfig, crumple
from clothflat.env.rewards import get_reward


def validate_action(action: Any) -> np.ndarray:
    """The action as float64 (4,), or a ValueError naming what is wrong with it."""
    raw = np.asarray(action)
    if raw.dtype.kind not in "iuf":  # numbers only: no strings, bools, complex values or objects (a dict)
        raise ValueError(f"action must be 4 real numbers (x_pick, y_pick, x_place, y_place), got {action!r}")
    a = raw.astype(np.float64)
    if a.shape != (4,):
        raise ValueError(f"action must have shape (4,) = (x_pick, y_pick, x_place, y_place), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action {a.tolist()} contains NaN or infinite values")
    if np.any(np.abs(a) > 1.0):
        raise ValueError(f"action {a.tolist()} is outside [-1, 1]")
    return a


class ClothFlattenEnv(gym.Env):
    """A square cloth on a table, flattened by pick-and-place actions in pixel space [-1, 1]^4.

    reset(seed=s) crumples a fresh instance from s; reset(options={"state": s}) restores a stored state
    (a state-bank entry or `get_state()`). Observations: rgb (H, W, 3) uint8, depth (H, W, 1) float32 in
    metres from the camera, mask (H, W) bool.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 2}

    def __init__(
        self,
        config: ClothConfig | dict | None = None,
        crumple_config: CrumpleConfig | dict | None = None,
        reward: str = "paper",
        render_mode: str | None = "rgb_array",
        **overrides: Any,
    ):
        if isinstance(config, dict):
            config = ClothConfig.from_dict(config)
        config = config or ClothConfig()
        if overrides:
            config = ClothConfig.from_dict({**config.to_dict(), **overrides})
        if isinstance(crumple_config, dict):
            crumple_config = CrumpleConfig(**crumple_config)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.config = config
        self.crumple_config = crumple_config or CrumpleConfig.for_physics(config.physics)
        self.reward_name = reward
        self._reward = get_reward(reward)
        self.render_mode = render_mode
        self.sim = ClothSim(config)
        self.camera = Camera(self.sim.model, config.image_size)
        n = config.image_size
        self.observation_space = gym.spaces.Dict(
            {
                "rgb": gym.spaces.Box(0, 255, (n, n, 3), np.uint8),
                "depth": gym.spaces.Box(0.0, 100.0, (n, n, 1), np.float32),
                "mask": gym.spaces.Box(0, 1, (n, n), np.bool_),
            }
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.unstable_count = 0
        self._step = 0
        self._nc = 1.0
        self._initial_nc = 1.0
        self._obs: dict[str, np.ndarray] | None = None

    # --- Gymnasium API --------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = options or {}
        # other keys are wrappers' own (lerobot-eval passes `lerobot_new_rollout`): ignored, as Gymnasium does
        state = options.get("state")
        if state is None:
            crumple(self.sim, self.np_random, self.crumple_config)
            self._step = 0
        else:
            self.set_state(state)
        nc = self._current_nc()
        if state is None or "physics" not in state:
            self._initial_nc = nc
        self._nc = nc
        self._obs = self._observe()
        return self._obs, self._info(mispick=False, vertex=-1, sim_steps=0, unstable=False, safe_rerun=False)

    def step(self, action):
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        a = validate_action(action)
        pick = pixel_to_world(a[:2], self.config.view_half_extent)
        place = pixel_to_world(a[2:], self.config.view_half_extent)
        unstable = safe_rerun = False
        try:
            result = self.sim.pick_and_place(pick, place)
            mispick, vertex, sim_steps, safe_rerun = result.mispick, result.vertex, result.sim_steps, result.safe_rerun
        except SimulationDiverged:
            self.unstable_count += 1
            unstable, mispick, vertex, sim_steps = True, False, -1, 0
        nc = self._current_nc()
        reward = float(self._reward(self._nc, nc, a, mispick))
        self._nc = nc
        self._step += 1
        self._obs = self._observe()
        truncated = self._step >= self.config.max_steps
        return self._obs, reward, False, truncated, self._info(mispick, vertex, sim_steps, unstable, safe_rerun)

    def render(self):
        """The current RGB observation (render_mode 'rgb_array')."""
        if self.render_mode is None or self._obs is None:
            return None
        return self._obs["rgb"].copy()

    def close(self):
        self.camera.close()

    # --- state ----------------------------------------------------------------------------------
    def get_state(self) -> dict:
        """Everything needed to continue this episode bit-exactly."""
        return {"physics": self.sim.get_state(), "step": self._step, "nc": self._nc, "initial_nc": self._initial_nc}

    def set_state(self, state: dict) -> None:
        """Restore `get_state()` or a resting state from a bank ({"qpos": ...})."""
        if not isinstance(state, dict) or not ({"physics", "qpos"} & set(state)):
            raise ValueError("state must be a dict with 'physics' (from get_state) or 'qpos' (from a state bank)")
        if "physics" in state:
            self.sim.set_state(state["physics"])
            self._step = int(state.get("step", 0))
            self._initial_nc = float(state.get("initial_nc", self._current_nc()))
        else:
            self.sim.set_vertex_qpos(state["qpos"])
            self._step = 0
        self._nc = self._current_nc()
        self._obs = self._observe()

    # --- helpers --------------------------------------------------------------------------------
    def _current_nc(self) -> float:
        return normalised_coverage(self.sim.coverage(), self.sim.flat_coverage)

    def _observe(self) -> dict[str, np.ndarray]:
        self.sim.sync()
        obs = self.camera.render(self.sim.data)
        c = self.config
        obs["mask"] = silhouette(self.sim.vertices(), self.sim.triangles, c.vertex_radius, c.view_half_extent,
                                 c.image_size)
        return obs

    def _info(self, mispick: bool, vertex: int, sim_steps: int, unstable: bool, safe_rerun: bool) -> dict:
        verts = self.sim.vertices()
        corners = verts[self.sim.corner_ids]
        visible = corners_visible(verts, self.sim.triangles, self.sim.corner_ids, self.config.view_half_extent)
        return {
            "coverage": self.sim.coverage(),
            "nc": self._nc,
            "ni": normalised_improvement(self._nc, self._initial_nc),
            "initial_nc": self._initial_nc,
            "success": is_success(self._nc, visible),
            "is_success": is_success(self._nc, visible),  # the name LeRobot's evaluation reads
            "mispick": bool(mispick),
            "picked_vertex": int(vertex),
            "sim_steps": int(sim_steps),
            "sim_unstable": bool(unstable),
            "sim_safe_rerun": bool(safe_rerun),  # diverged at the fast physics settings, re-run at the safe ones
            "unstable_count": self.unstable_count,
            "step": self._step,
            "corners_world": corners.copy(),
            "corners_pixel": world_to_pixel(corners[:, :2], self.config.view_half_extent),
            "corners_visible": visible,
            "vertices": verts,
        }
