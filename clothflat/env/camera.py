"""The top-down orthographic camera: rendering and the pixel-space <-> world mapping.

Pixel space is the action space: x in [-1, 1] runs left to right along image columns and world +x,
y in [-1, 1] runs top to bottom along image rows and world -y.
"""

from __future__ import annotations

import ctypes.util
import os

import numpy as np


def _default_gl_backend() -> str:
    """EGL when Mesa's or a vendor's libEGL is present, else OSMesa (Debian's libosmesa6)."""
    if ctypes.util.find_library("EGL") or not ctypes.util.find_library("OSMesa"):
        return "egl"
    return "osmesa"


os.environ.setdefault("MUJOCO_GL", _default_gl_backend())
if os.environ["MUJOCO_GL"] in ("egl", "osmesa"):
    os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

import mujoco  # noqa: E402  (MUJOCO_GL must be set before the import)

from clothflat.env.coverage import rasterise  # noqa: E402

CAMERA_NAME = "top"
CAMERA_HEIGHT = 1.0  # metres above the table


def pixel_to_world(points: np.ndarray, half_extent: float) -> np.ndarray:
    """Map pixel-space points (..., 2) in [-1, 1] to world xy (..., 2) on the table."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([points[..., 0] * half_extent, -points[..., 1] * half_extent], axis=-1)


def world_to_pixel(xy: np.ndarray, half_extent: float) -> np.ndarray:
    """Map world xy (..., 2) to pixel space (..., 2); points outside the view fall outside [-1, 1]."""
    xy = np.asarray(xy, dtype=np.float64)
    return np.stack([xy[..., 0] / half_extent, -xy[..., 1] / half_extent], axis=-1)


def pixel_to_index(points: np.ndarray, size: int) -> np.ndarray:
    """Pixel-space points (..., 2) to integer (row, col) image indices, clipped to the image."""
    points = np.asarray(points, dtype=np.float64)
    col = np.clip(np.floor((points[..., 0] + 1) * size / 2), 0, size - 1).astype(int)
    row = np.clip(np.floor((points[..., 1] + 1) * size / 2), 0, size - 1).astype(int)
    return np.stack([row, col], axis=-1)


def silhouette(vertices: np.ndarray, triangles: np.ndarray, radius: float, half_extent: float, size: int,
               supersample: int = 4) -> np.ndarray:
    """The cloth mask (size, size) bool seen by the top-down camera, computed from the geometry.

    A pixel is on the mask when any of its `supersample`^2 sub-pixels lies under a flex triangle or
    within `radius` of a vertex (the cloth's collision thickness), so every vertex's pixel is on it.
    """
    n = size * supersample
    cell = 2 * half_extent / n
    grid = rasterise(vertices[triangles][:, :, :2], cell=cell, extent=half_extent)
    reach = int(np.ceil(radius / cell))
    offsets = np.arange(-reach, reach + 1)
    centre = np.floor((vertices[:, :2] + half_extent) / cell).astype(int)
    ix = centre[:, 0, None, None] + offsets[None, :, None]
    iy = centre[:, 1, None, None] + offsets[None, None, :]
    near = ((ix + 0.5) * cell - half_extent - vertices[:, 0, None, None]) ** 2 + (
        (iy + 0.5) * cell - half_extent - vertices[:, 1, None, None]
    ) ** 2 <= radius**2
    near |= (offsets[None, :, None] == 0) & (offsets[None, None, :] == 0)  # the vertex's own sub-pixel
    near &= (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
    ix, iy = np.broadcast_arrays(ix, iy)
    grid[ix[near], iy[near]] = True
    image = grid.T[::-1]  # rows run along -y, columns along +x
    return image.reshape(size, supersample, size, supersample).any(axis=(1, 3))


class Camera:
    """One render context for one model: RGB and depth (m from the camera) from the top-down camera."""

    def __init__(self, model: mujoco.MjModel, size: int):
        self.size = size
        self._renderer = mujoco.Renderer(model, size, size)

    def render(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """rgb (H, W, 3) uint8 and depth (H, W, 1) float32."""
        r = self._renderer
        r.update_scene(data, camera=CAMERA_NAME)
        rgb = r.render().copy()
        r.enable_depth_rendering()
        depth = r.render()[..., None].astype(np.float32)
        r.disable_depth_rendering()
        return {"rgb": rgb, "depth": depth}

    def close(self) -> None:
        """Release the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
