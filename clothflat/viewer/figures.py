"""`clothflat view model A B ... --figure FILE.png`: the paper's reconstruction figure for several models.

One row per model: what it sees (its inputs at frame t), then per decoded key the truth at t, the
posterior reconstruction of t (the model has seen frame t) and the one-step prior prediction of t (from
the posterior at t - 1 and the action taken there, before frame t is seen).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from clothflat.eval.runner import planet_actor
from clothflat.policies.planet_clothpick.world_model import TABLE_DEPTH
from clothflat.viewer.recording import HEIGHT_RANGE
from clothflat.viewer.views import dataset_episode, model_images, to_view


def model_frames(checkpoint: str, episode: dict, frame: int) -> dict[str, dict[str, np.ndarray]]:
    """Frame `frame` of a dataset episode as one model sees and predicts it: {"input": {key: image}, key:
    {"truth", "posterior", "prior"}} for each decoded key; images (H, W, 3) in [0, 1], (H, W) depth as the
    cloth's height above the table in metres (as the viewer shows it), or (H, W) mask in [0, 1]."""
    if not 1 <= frame < len(episode["nc"]):
        raise ValueError(f"--frame {frame}: a one-step prediction needs 1 <= frame < {len(episode['nc'])}")
    model = planet_actor(checkpoint, "view model --figure").policy.model
    images, actions = model_images(model, episode)
    with torch.no_grad():
        post, prior = model.observe(model.encode(images), actions, sample=False)
        posterior, predicted = model.decode(post), model.decode(prior)  # prior at t: one step from post at t-1
    out = {"input": {k: _display(k, episode[k][frame]) for k in model.inputs}}
    for key in model.outputs:
        out[key] = {"truth": _display(key, episode[key][frame]),
                    "posterior": _display(key, to_view(key, posterior[key])[frame]),
                    "prior": _display(key, to_view(key, predicted[key])[frame])}
    return out


def _display(key: str, image: np.ndarray) -> np.ndarray:
    image = np.asarray(image, dtype=np.float32)
    if key == "rgb":
        return np.clip(image / 255.0, 0, 1)
    image = image[..., 0] if image.ndim == 3 else image
    return np.clip(image, 0, 1) if key == "mask" else TABLE_DEPTH - image


def reconstruction_figure(checkpoints: list[str], root: str | Path, index: int, frame: int,
                          out: str | Path, labels: list[str] | None = None) -> Path:
    """Draw one row per checkpoint (see the module docstring) for frame `frame` of episode `index` of the
    dataset `root` into the PNG `out`; depth panels show the height above the table over the viewer's 0-5 cm."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or [Path(c).name if not c.startswith("pretrained:") else c for c in checkpoints]
    if len(labels) != len(checkpoints):
        raise ValueError(f"{len(labels)} labels for {len(checkpoints)} models")
    episode, _ = dataset_episode(root, index)
    rows = [model_frames(c, episode, frame) for c in checkpoints]
    width = max(len(r["input"]) + 3 * (len(r) - 1) for r in rows)
    fig, axes = plt.subplots(len(rows), width, figsize=(1.6 * width, 2.0 * len(rows)), squeeze=False)
    for ax_row, label, row in zip(axes, labels, rows):
        panels = [(f"input {k}", k, v) for k, v in row["input"].items()]
        panels += [(f"{k} {part}", k, views[part]) for k, views in row.items() if k != "input"
                   for part in ("truth", "posterior", "prior")]
        for ax, (title, key, image) in zip(ax_row, panels):
            kw = {"cmap": "viridis", "vmin": HEIGHT_RANGE[0], "vmax": HEIGHT_RANGE[1]} if key == "depth" else \
                {"cmap": "gray", "vmin": 0, "vmax": 1} if key == "mask" else {}
            ax.imshow(image, **kw)
            ax.set_title(title, fontsize=7)
        for ax in ax_row:
            ax.set_xticks([])
            ax.set_yticks([])
            if not ax.images:
                ax.axis("off")
        ax_row[0].set_ylabel(label, fontsize=8)
    fig.suptitle(f"{Path(root).name}, episode {index}, frame {frame}: posterior (frame seen) and "
                 f"one-step prior (from frame {frame - 1} and its action)", fontsize=8)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
