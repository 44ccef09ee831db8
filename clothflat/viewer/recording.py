"""Logging clothflat episodes to a rerun recording, with a blueprint that opens sensibly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

IMAGE_KEYS = ("rgb", "depth", "mask")

TABLE_DEPTH = 1.0  # metres from the camera to the table (as planet_clothpick's world model assumes)
HEIGHT_RANGE = (0.0, 0.05)  # metres above the table the depth view's colour map spans: the heights of the
# cloth's layers (at physics v2 a crumple's layers stack to 3-6 cm)
HEIGHT_COLORMAP = rr.components.Colormap.Viridis
TABLE, CLOTH = 0, 1  # mask class ids
MASK_CLASSES = rr.AnnotationContext([
    rr.AnnotationInfo(id=TABLE, label="table", color=(70, 70, 80)),
    rr.AnnotationInfo(id=CLOTH, label="cloth", color=(255, 150, 30)),
])
VIEW_NAMES = {"rgb": "rgb", "depth": "depth: cloth height 0-5 cm (viridis)",
              "mask": "mask: cloth (orange), table (grey)"}


def blueprint(model_keys: tuple[str, ...] = ()) -> rrb.Blueprint:
    """Images side by side over the NC / NI / reward plots, episode info at the side; model rows below."""
    images = rrb.Horizontal(*(rrb.Spatial2DView(origin=f"/images/{k}", name=VIEW_NAMES[k]) for k in IMAGE_KEYS))
    rows: list = [images, rrb.TimeSeriesView(origin="/plots", name="NC, NI, reward")]
    for key in model_keys:
        rows.append(rrb.Horizontal(*(rrb.Spatial2DView(origin=f"/model/{key}/{part}",
                                                       name=f"{VIEW_NAMES.get(key, key)}: {part}")
                                     for part in ("truth", "posterior", "prior"))))
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*rows), rrb.TextDocumentView(origin="/info", name="episode"),
                                        column_shares=[4, 1]), collapse_panels=True)


def crumple_blueprint(physics: tuple[str, ...]) -> rrb.Blueprint:
    """One row per physics preset: its images and the cloth's mesh in 3-D, with the numbers at the side."""
    rows = [rrb.Horizontal(*(rrb.Spatial2DView(origin=f"/crumple/{p}/{k}", name=f"{p}: {VIEW_NAMES[k]}")
                             for k in IMAGE_KEYS),
                           rrb.Spatial3DView(origin=f"/crumple/{p}/cloth", name=f"{p}: the cloth in 3-D"))
            for p in physics]
    return rrb.Blueprint(rrb.Horizontal(rrb.Vertical(*rows), rrb.TextDocumentView(origin="/info", name="crumples"),
                                        column_shares=[5, 1]), collapse_panels=True)


def particles_blueprint() -> rrb.Blueprint:
    """The point clouds in 3-D beside the images before and after the action, the numbers at the side."""
    images = rrb.Vertical(*(rrb.Spatial2DView(origin=f"/images/{when}", name=f"rgb {when}") for when in ("before", "after")))
    return rrb.Blueprint(rrb.Horizontal(rrb.Spatial3DView(origin="/particles", name="points: predicted and true"),
                                        images, rrb.TextDocumentView(origin="/info", name="prediction"),
                                        column_shares=[4, 2, 1]), collapse_panels=True)


PARTICLE_COLOURS = {"before": (150, 150, 150), "predicted": (255, 150, 30), "seen_after": (40, 200, 90),
                    "true_vertices_after": (60, 120, 255)}


def log_particles(rec: rr.RecordingStream, obs: dict, after: dict, before: np.ndarray, mesh_edges: np.ndarray,
                  predicted: np.ndarray, seen_after: np.ndarray, vertices_after: np.ndarray) -> None:
    """A particle model's one-action prediction: the visible points before with the mesh edges kept (grey),
    the predicted points (orange), the visible points after (green) and the true vertices after (blue)."""
    for when, image in (("before", obs["rgb"]), ("after", after["rgb"])):
        rec.log(f"images/{when}", rr.Image(image), static=True)
    clouds = {"before": before, "predicted": predicted, "seen_after": seen_after, "true_vertices_after": vertices_after}
    for name, points in clouds.items():
        rec.log(f"particles/{name}", rr.Points3D(points, colors=[PARTICLE_COLOURS[name]], radii=0.004), static=True)
    rec.log("particles/before/mesh", rr.LineStrips3D(before[mesh_edges.T], colors=[(120, 120, 120)], radii=0.0008),
            static=True)


def open_recording(name: str, save: str | Path | None, model_keys: tuple[str, ...] = (),
                   layout: rrb.Blueprint | None = None) -> rr.RecordingStream:
    """A recording that writes `save` (headless) or, without it, spawns the viewer; `layout` replaces the
    episode blueprint."""
    rec = rr.RecordingStream("clothflat", recording_id=name)
    layout = layout or blueprint(model_keys)
    if save:
        rec.save(str(save), default_blueprint=layout)
    else:
        rec.spawn(default_blueprint=layout)
    return rec


def log_crumple(rec: rr.RecordingStream, physics: str, obs: dict, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """One physics preset's crumpled cloth: its observation and its mesh, coloured by height (mm above the
    table, the depth view's colour map), so that stacked layers show in both."""
    rec.log(f"crumple/{physics}", MASK_CLASSES, static=True)
    rec.log(f"crumple/{physics}/rgb", rr.Image(obs["rgb"]), static=True)
    rec.log(f"crumple/{physics}/depth", height_image(obs["depth"]), static=True)
    rec.log(f"crumple/{physics}/mask", mask_image(obs["mask"]), static=True)
    lo, hi = HEIGHT_RANGE
    shade = np.clip((vertices[:, 2] - lo) / (hi - lo), 0, 1)
    colours = (np.stack([shade, 0.6 * np.ones_like(shade), 1 - shade], axis=1) * 255).astype(np.uint8)
    rec.log(f"crumple/{physics}/cloth", rr.Mesh3D(vertex_positions=vertices, triangle_indices=triangles,
                                                 vertex_colors=colours), static=True)


def height_image(depth: np.ndarray) -> rr.DepthImage:
    """Depth (H, W) or (H, W, 1) in metres from the camera as the cloth's height above the table, colour-mapped
    over HEIGHT_RANGE: the camera distance varies by millimetres over the image, so it would show one colour."""
    height = TABLE_DEPTH - np.asarray(depth, dtype=np.float32).reshape(np.shape(depth)[:2])
    return rr.DepthImage(height, meter=1.0, colormap=HEIGHT_COLORMAP, depth_range=HEIGHT_RANGE)


def mask_image(mask: np.ndarray) -> rr.SegmentationImage:
    """A cloth mask (H, W) or (H, W, 1), boolean or a cloth probability, as class ids TABLE / CLOTH."""
    mask = np.asarray(mask).reshape(np.shape(mask)[:2])
    return rr.SegmentationImage((mask > 0.5).astype(np.uint8), opacity=1.0)


def to_pixels(points: np.ndarray, size: int) -> np.ndarray:
    """Pixel-space points (..., 2) in [-1, 1] to image coordinates (col, row)."""
    return (np.asarray(points, dtype=np.float64) + 1) * size / 2


def log_episode(rec: rr.RecordingStream, episode: dict, info_text: str) -> None:
    """Log one episode: per step the images, the pick -> place arrow (mis-picks in red) and NC, NI, reward.

    `episode` has `rgb` (T+1, H, W, 3), optional `depth` (T+1, H, W, 1) and `mask` (T+1, H, W), `action`
    (T, 4), `nc` and `ni` (T+1,), `reward` and `mispick` (T,).
    """
    rec.log("info", rr.TextDocument(info_text, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.log("/", MASK_CLASSES, static=True)  # the mask classes of every segmentation image below
    size = episode["rgb"].shape[1]
    steps = len(episode["nc"])
    for t in range(steps):
        rec.set_time("step", sequence=t)
        rec.log("images/rgb", rr.Image(episode["rgb"][t]))
        if "depth" in episode:
            rec.log("images/depth", height_image(episode["depth"][t]))
        if "mask" in episode:
            rec.log("images/mask", mask_image(episode["mask"][t]))
        rec.log("plots/nc", rr.Scalars(float(episode["nc"][t])))
        rec.log("plots/ni", rr.Scalars(float(episode["ni"][t])))
        if t < len(episode["action"]):
            pick, place = to_pixels(episode["action"][t][:2], size), to_pixels(episode["action"][t][2:], size)
            missed = bool(episode["mispick"][t])
            colour = [230, 40, 40] if missed else [40, 220, 90]
            for key in IMAGE_KEYS:
                rec.log(f"images/{key}/action", rr.Arrows2D(origins=[pick], vectors=[place - pick], colors=[colour],
                                                            labels=["mis-pick" if missed else f"step {t}"]))
            rec.log("plots/reward", rr.Scalars(float(episode["reward"][t])))
        else:
            for key in IMAGE_KEYS:
                rec.log(f"images/{key}/action", rr.Clear(recursive=False))


def log_model_views(rec: rr.RecordingStream, truth: dict, posterior: dict, prior: dict) -> None:
    """Per step and decoded key: the ground truth, the posterior reconstruction and the open-loop prior."""
    for key in truth:
        for t in range(len(truth[key])):
            rec.set_time("step", sequence=t)
            for part, images in (("truth", truth), ("posterior", posterior), ("prior", prior)):
                if t < len(images[key]) and images[key][t] is not None:
                    rec.log(f"model/{key}/{part}", _image(key, images[key][t]))


def log_cem(rec: rr.RecordingStream, samples: np.ndarray, elites: np.ndarray, plan: np.ndarray, size: int) -> None:
    """The last CEM iteration's candidate picks (grey), elite picks (green) and the plan's arrow."""
    rec.set_time("step", sequence=0)
    rec.log("images/rgb/cem/candidates", rr.Points2D(to_pixels(samples[:, :2], size), colors=[[150, 150, 150]],
                                                     radii=0.3))
    rec.log("images/rgb/cem/elites", rr.Points2D(to_pixels(elites[:, :2], size), colors=[[40, 220, 90]], radii=0.5))
    pick, place = to_pixels(plan[:2], size), to_pixels(plan[2:], size)
    rec.log("images/rgb/cem/plan", rr.Arrows2D(origins=[pick], vectors=[place - pick], colors=[[255, 200, 0]]))


def _image(key: str, value: np.ndarray):
    if key == "depth":
        return height_image(value)
    if key == "mask":
        return mask_image(value)  # a predicted cloth probability is shown as cloth where it is over 0.5
    return rr.Image(np.clip(np.asarray(value), 0, 255).astype(np.uint8))
