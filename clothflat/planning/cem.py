"""The cross-entropy method over pick-and-place action sequences (H, 4) in [-1, 1].

ClothMaskPick-MPC (Kadi & Terzić) keeps, each iteration, only the samples whose first pick falls on the
cloth mask, scores them, and refits a diagonal Gaussian to a fixed number of elites; MPC-CEM is the same
without the mask. It returns the final mean, or the last iteration's best sample where that mean's pick
has left the mask (the mean of points on a concave mask need not lie on it). The planner knows nothing of the model: it takes a `score(actions (N, H, 4)) -> (N,)`
and, optionally, a mask (H_img, W_img) bool tensor.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch


@dataclass
class CEMConfig:
    """CEM options (reference section 4 defaults)."""

    population: int = 5000
    iterations: int = 100
    elite_fraction: float = 0.1  # elites = round(population * fraction), a fixed count
    horizon: int = 1
    init_std: float = 1.0
    returns: str = "mean"  # "mean": the final mean; "best": the best sample seen
    mask_pick: bool = True  # ClothMaskPick restriction (False: plain MPC-CEM)
    stop_std: float = 1e-3  # stop early once every std is below this (the distribution has collapsed)
    # or the elites' scores all tie (bf16 cannot resolve them); later iterations would only resample
    # the same point. 0 always runs all iterations.

    def __post_init__(self):
        if self.returns not in ("mean", "best"):
            raise ValueError(f"returns must be 'mean' or 'best', got {self.returns!r}")
        if self.population < 2 or self.iterations < 1 or self.horizon < 1:
            raise ValueError(f"population >= 2, iterations >= 1, horizon >= 1 needed, got {self}")
        if not 0 < self.elite_fraction <= 1:
            raise ValueError(f"elite_fraction must be in (0, 1], got {self.elite_fraction}")

    @property
    def elites(self) -> int:
        return max(2, round(self.population * self.elite_fraction))


def pixel_index(points: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """The flat index row * W + col (N,) of the pixels that pixel-space points (N, 2) fall on: col = (x+1) W/2,
    row = (y+1) H/2, clipped to the image."""
    col = ((points[:, 0] + 1) * width / 2).long().clamp(0, width - 1)
    row = ((points[:, 1] + 1) * height / 2).long().clamp(0, height - 1)
    return row * width + col


def pixel_centres(mask: torch.Tensor) -> torch.Tensor:
    """The pixel-space centres (N, 2) of the pixels of a mask (H, W) bool, in row-major order."""
    height, width = mask.shape
    rows, cols = torch.nonzero(mask, as_tuple=True)
    return torch.stack([(cols.float() + 0.5) * 2 / width - 1, (rows.float() + 0.5) * 2 / height - 1], -1)


def on_mask(points: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Whether pixel-space points (N, 2) fall on mask pixels (H, W) (`pixel_index`)."""
    return mask.reshape(-1)[pixel_index(points, *mask.shape)]


def onto_mask(action: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """The pick-and-places (N, 4) with each pick that falls off `mask` (H, W) moved to the centre of the
    nearest mask pixel (the place moved with it, so the drag is kept), clipped to [-1, 1]: an actor's
    action projected onto the observed cloth, as ClothMaskPick restricts the planner's samples. Unchanged
    without a mask or with an empty one."""
    if mask is None or not bool(mask.any()):
        return action
    cells = pixel_centres(mask).to(action)
    off = ~on_mask(action[:, :2], mask.to(action.device))
    nearest = cells[torch.cdist(action[:, :2], cells).argmin(dim=1)]
    shift = torch.where(off[:, None], nearest - action[:, :2], torch.zeros_like(nearest))
    return (action + torch.cat([shift, shift], dim=1)).clamp(-1, 1)


def mask_candidates(mask: torch.Tensor, count: int, drag: float, generator: torch.Generator) -> torch.Tensor:
    """`count` pick-and-places (N, 4) picked uniformly on the pixel centres of `mask` (H, W) bool, each
    dragged by a uniform offset in [-`drag`, `drag`] per axis, the place clipped to the view."""
    cells = pixel_centres(mask)
    picks = cells[torch.randint(len(cells), (count,), generator=generator)]
    drags = (torch.rand(count, 2, generator=generator) * 2 - 1) * drag
    return torch.cat([picks, (picks + drags).clamp(-1, 1)], dim=1)


def cem_plan(score: Callable[[torch.Tensor], torch.Tensor], config: CEMConfig, mask: torch.Tensor | None = None,
             generator: torch.Generator | None = None, device: torch.device | str = "cpu",
             trace: list | None = None,
             later_masks: Callable[[torch.Tensor], list[torch.Tensor]] | None = None,
             start: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
    """Optimise an action sequence (H, 4); `trace`, if given, receives (samples, elite indices) per iteration.

    With horizon > 1, `later_masks(mean_plan)` may give the masks of steps 2..H (e.g. decoded by a
    model along the current mean plan, once per iteration); samples whose later picks leave them are
    dropped like first picks off `mask`. `start` (mean, std), each (H, 4), replaces the initial sampling
    distribution (zero mean, `init_std`), e.g. to seed the pick from a dense pick-gain map."""
    c = config
    mean = torch.zeros(c.horizon, 4, device=device)
    std = torch.full((c.horizon, 4), c.init_std, device=device)
    if start is not None:
        mean, std = (x.to(device=device, dtype=torch.float32).reshape(c.horizon, 4).clone() for x in start)
    restrict = c.mask_pick and mask is not None and bool(mask.any())
    best_score, best, last_best = -float("inf"), mean.clone(), None
    for _ in range(c.iterations):
        noise = torch.randn(c.population, c.horizon, 4, generator=generator, device="cpu").to(device)
        samples = (mean + std * noise).clamp(-1, 1)
        if restrict:
            keep = on_mask(samples[:, 0, :2], mask.to(device))
            if later_masks is not None and c.horizon > 1:
                for k, later in enumerate(later_masks(mean), start=1):
                    keep &= on_mask(samples[:, k, :2], later.to(device))
            samples = samples[keep]
            if len(samples) == 0:
                continue
        values = score(samples).float()
        top = torch.topk(values, min(c.elites, len(values))).indices
        elites = samples[top]
        mean = elites.mean(0)
        std = elites.std(0, unbiased=False) if len(elites) > 1 else std
        last_best = samples[top[0]].clone()
        if values[top[0]] > best_score:
            best_score, best = float(values[top[0]]), last_best
        if trace is not None:
            trace.append((samples.cpu(), top.cpu()))
        if c.stop_std > 0 and (float(std.max()) < c.stop_std or bool(values[top[0]] == values[top[-1]])):
            break  # collapsed, or the scorer can no longer tell the elites apart (ties, e.g. in bf16)
    if c.returns == "best":
        return best
    mean = mean.clamp(-1, 1)
    if restrict and last_best is not None and not bool(on_mask(mean[:1, :2], mask.to(device))[0]):
        return last_best  # the elites' mean left the mask (a concave cloth): keep the pick on the cloth
    return mean
