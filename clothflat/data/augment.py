"""Augmentation that keeps images and pick-and-place actions consistent, usable batch-wise in training.

Images are tensors (..., C, H, W); actions are (..., 4) = (x_pick, y_pick, x_place, y_place) in pixel
space, x along columns and y along rows. A symmetry is (k, flip): flip the rows (vertical flip) if
`flip`, then rotate k quarter turns counter-clockwise (`torch.rot90(..., k, dims=(-2, -1))`).
"""

from __future__ import annotations

import torch


# The eight symmetries in the order a test-time view ensemble takes them: the identity, the half turn and
# the two flips first (the first 2 and the first 4 are each closed under composition), then the quarter turns.
VIEWS = ((0, False), (2, False), (0, True), (2, True), (1, False), (3, False), (1, True), (3, True))


def transform_points(points: torch.Tensor, k: int, flip: bool) -> torch.Tensor:
    """Apply a symmetry to pixel-space points (..., 2)."""
    x, y = points[..., 0], points[..., 1]
    if flip:
        y = -y
    for _ in range(k % 4):
        x, y = y, -x
    return torch.stack([x, y], dim=-1)


def transform_image(image: torch.Tensor, k: int, flip: bool) -> torch.Tensor:
    """Apply a symmetry to images (..., C, H, W)."""
    if flip:
        image = torch.flip(image, dims=(-2,))
    return torch.rot90(image, k % 4, dims=(-2, -1)) if k % 4 else image


def transform_action(action: torch.Tensor, k: int, flip: bool) -> torch.Tensor:
    """Apply a symmetry to actions (..., 4): the pick and the place point alike."""
    pick = transform_points(action[..., :2], k, flip)
    place = transform_points(action[..., 2:], k, flip)
    return torch.cat([pick, place], dim=-1)


def action_matrix(k: int, flip: bool) -> torch.Tensor:
    """`transform_action(·, k, flip)` as the (4, 4) matrix M with transform_action(a) == a @ M: its
    entries are 0 and ±1, so the product is exact."""
    return transform_action(torch.eye(4), k, flip)


VIEW_MATRICES = torch.stack([action_matrix(k, flip) for k, flip in VIEWS])  # (8, 4, 4), in VIEWS' order


def random_symmetry_batch(images: dict[str, torch.Tensor], action: torch.Tensor,
                          generator: torch.Generator | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """Give every sample of the batch (leading dimension) its own random rotation and flip, the same for
    all its time steps and image keys."""
    batch = action.shape[0]
    k = torch.randint(0, 4, (batch,), generator=generator)
    flip = torch.randint(0, 2, (batch,), generator=generator).bool()
    out_images = {key: value.clone() for key, value in images.items()}
    out_action = action.clone()
    for kk in range(4):
        for ff in (False, True):
            idx = torch.nonzero((k == kk) & (flip == ff)).flatten()
            if len(idx) == 0 or (kk == 0 and not ff):
                continue
            for key, value in images.items():
                out_images[key][idx] = transform_image(value[idx], kk, ff)
            out_action[idx] = transform_action(action[idx], kk, ff)
    return out_images, out_action


def add_noise(image: torch.Tensor, std: float = 0.01, generator: torch.Generator | None = None) -> torch.Tensor:
    """Additive Gaussian observation noise."""
    noise = torch.randn(image.shape, generator=generator, dtype=image.dtype, device="cpu").to(image.device)
    return image + std * noise


def quantise(image: torch.Tensor, bits: int = 5) -> torch.Tensor:
    """Reduce images in [0, 1] to `bits` bits per channel (PlaNet's preprocessing), centred in each bin."""
    levels = 2**bits
    return (torch.floor(image.clamp(0, 1) * (levels - 1e-6)) + 0.5) / levels
