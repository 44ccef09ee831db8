"""TransporterPolicy: a pick heatmap and a pick-conditioned place heatmap from two small U-Nets, trained by
cross-entropy on demonstrated pick-and-place pixels; it picks on the observed cloth mask and may stop when
the mask says the cloth is flat."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from clothflat.data.augment import random_symmetry_batch
from clothflat.planning.cem import pixel_index
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images, no_op_action, observed_mask
from clothflat.policies.planet_clothpick.world_model import CHANNELS, to_model_images
from clothflat.policies.pretrained import SafetensorsOnly
from clothflat.policies.transporter.configuration_transporter import TransporterConfig

SKIPPED = ("next.stop", "next.mispick", "observation.is_terminal", "action_is_pad")  # frames with no demonstration


def pixel_grid(height: int, width: int, device=None) -> Tensor:
    """The pixel-space centres (2, H, W) of an image's pixels: x along columns, y along rows, in [-1, 1]."""
    ys = (torch.arange(height, device=device) + 0.5) * 2 / height - 1
    xs = (torch.arange(width, device=device) + 0.5) * 2 / width - 1
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"))


def pick_channel(picks: Tensor, height: int, width: int, sigma: float) -> Tensor:
    """A Gaussian blob (B, 1, H, W) of `sigma` pixels, peaking at 1, at each pick point (B, 2)."""
    grid = pixel_grid(height, width, picks.device)
    dx = (grid[0][None] - picks[:, 0, None, None]) * width / 2
    dy = (grid[1][None] - picks[:, 1, None, None]) * height / 2
    return torch.exp(-(dx ** 2 + dy ** 2) / (2 * sigma ** 2))[:, None]


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.ReLU())


class UNet(nn.Module):
    """A fully-convolutional net from (B, C, H, W) to one logit per pixel (B, H, W): a 3x3 stem of `width`
    channels, `levels` stride-2 levels (channels doubled per level, at most 4 x `width`), and nearest
    upsampling with skip connections back to full resolution."""

    def __init__(self, channels: int, width: int, levels: int):
        super().__init__()
        widths = [width * min(2 ** i, 4) for i in range(levels + 1)]
        self.stem = _conv(channels, widths[0])
        self.downs = nn.ModuleList(nn.Sequential(_conv(widths[i], widths[i + 1], 2), _conv(widths[i + 1], widths[i + 1]))
                                   for i in range(levels))
        self.ups = nn.ModuleList(_conv(widths[i + 1] + widths[i], widths[i]) for i in range(levels))
        self.head = nn.Conv2d(widths[0], 1, 1)

    def forward(self, x: Tensor) -> Tensor:
        skips = [self.stem(x)]
        for down in self.downs:
            skips.append(down(skips[-1]))
        x = skips.pop()
        for up in reversed(self.ups):
            skip = skips.pop()
            x = up(torch.cat([F.interpolate(x, size=skip.shape[-2:], mode="nearest"), skip], dim=1))
        return self.head(x)[:, 0]


class TransporterPolicy(SafetensorsOnly, PreTrainedPolicy):
    """Transporter-style behaviour cloning: argmax of the pick heatmap on the cloth mask, then of the place
    heatmap given that pick."""

    config_class = TransporterConfig
    name = "transporter"

    def __init__(self, config: TransporterConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = c = config
        channels = sum(CHANNELS[k] for k in c.image_keys) + 2  # the images and the coordinate channels
        self.pick_net = UNet(channels, c.width, c.levels)
        self.place_net = UNet(channels + 1, c.width, c.levels)  # and the pick's channel
        self.reset()

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        self.stopped = False  # whether the last select_action was the stop rule's

    def net_input(self, images: dict[str, Tensor]) -> Tensor:
        """The nets' shared channels (B, C + 2, H, W) from dataset-scale images (B, C, H, W) of `image_keys`:
        the images at the model's scale, then the pixels' x and y."""
        scaled = to_model_images({k: images[k] for k in self.config.image_keys})
        first = scaled[self.config.image_keys[0]]
        grid = pixel_grid(*first.shape[-2:], first.device).expand(first.shape[0], -1, -1, -1)
        return torch.cat([*scaled.values(), grid.to(first.dtype)], dim=1)

    def place_logits(self, x: Tensor, picks: Tensor) -> Tensor:
        """The place net's logits (B, H, W) given the shared channels `x` and pick points (B, 2)."""
        return self.place_net(torch.cat([x, pick_channel(picks, *x.shape[-2:], self.config.pick_sigma).to(x.dtype)], 1))

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Cross-entropy of the demonstrated pick and (given it) place pixels, on frames (B, 1) that hold a
        demonstration (not a stop, a mis-pick, a terminal frame or padding)."""
        c = self.config
        images = {k: v[:, 0] for k, v in batch_images(batch, c.image_keys).items()}
        action = batch["action"].float().reshape(-1, 4)
        keep = torch.ones(len(action), dtype=torch.bool, device=action.device)
        for key in SKIPPED:
            if key in batch:
                keep &= ~batch[key].reshape(len(action), -1)[:, 0].bool()
        images, action = {k: v[keep] for k, v in images.items()}, action[keep]
        if self.training and c.augment and len(action):
            images, action = random_symmetry_batch(images, action)
        x = self.net_input(images)
        height, width = x.shape[-2:]
        pick_logits = self.pick_net(x).flatten(1)
        place_logits = self.place_logits(x, action[:, :2]).flatten(1)
        pick_target, place_target = pixel_index(action[:, :2], height, width), pixel_index(action[:, 2:], height, width)
        if len(action):
            pick_loss, place_loss = F.cross_entropy(pick_logits, pick_target), F.cross_entropy(place_logits, place_target)
        else:  # nothing to imitate in this batch: a zero loss that still reaches every parameter
            pick_loss = place_loss = 0.0 * (pick_logits.sum() + place_logits.sum())
        cells = pixel_grid(height, width, x.device).flatten(1).T  # (H W, 2)
        error = {name: float(((cells[logits.argmax(1)] - cells[target]).norm(dim=1) * width / 2).mean())
                 if len(action) else 0.0
                 for name, logits, target in (("pick_error_px", pick_logits, pick_target),
                                              ("place_error_px", place_logits, place_target))}
        info = {"pick": float(pick_loss.detach()), "place": float(place_loss.detach()), **error,
                "demonstrations": float(keep.float().mean())}
        return pick_loss + place_loss, info

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The pick-and-place (1, 4) for the current observation (batch row 0): the best pick on its cloth
        mask and the best place given it, at pixel centres; the stop rule's no-op when it holds."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v[:1].to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        mask = observed_mask(batch)
        if mask is None:
            raise ValueError("transporter picks on the observed cloth mask: the observation has no "
                             "observation.images.mask")
        self.stopped = c.mask_reads_flat(mask)
        if self.stopped:
            return no_op_action(mask, device)
        x = self.net_input({k: v[:, 0] for k, v in batch_images(batch, c.image_keys).items()})
        height, width = x.shape[-2:]
        cells = pixel_grid(height, width, device).flatten(1).T  # (H W, 2)
        pick_logits = self.pick_net(x)[0]
        if c.mask_pick and bool(mask.any()):
            pick_logits = pick_logits.masked_fill(~mask, -torch.inf)
        pick = cells[pick_logits.flatten().argmax()][None]
        place = cells[self.place_logits(x, pick)[0].flatten().argmax()][None]
        return torch.cat([pick, place], dim=1)
