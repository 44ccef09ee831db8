"""VSFPolicy: a CDNA video-prediction model (SV2P's deterministic core) trained on the dataset's frames and
actions, planning pick-and-places by CEM on the predicted cloth mask's coverage."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from clothflat.planning import CEMConfig, cem_plan
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images, no_op_action, observed_mask
from clothflat.policies.planet_clothpick.world_model import CHANNELS, to_model_images
from clothflat.policies.pretrained import SafetensorsOnly
from clothflat.policies.transporter.modeling_transporter import pick_channel
from clothflat.policies.vsf.configuration_vsf import VSFConfig

SCORE_CHUNK = 50  # candidates per pass when scoring: the composed frames of more fall out of a core's cache


def _conv(cin: int, cout: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, 3, stride, 1), nn.GroupNorm(1, cout), nn.ReLU())


class ConvLSTMCell(nn.Module):
    """A convolutional LSTM cell: 3x3 gates over the input and the hidden map."""

    def __init__(self, channels: int, hidden: int):
        super().__init__()
        self.hidden = hidden
        self.gates = nn.Conv2d(channels + hidden, 4 * hidden, 3, 1, 1)

    def forward(self, x: Tensor, state: tuple[Tensor, Tensor] | None) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        if state is None:
            zero = x.new_zeros(x.shape[0], self.hidden, *x.shape[-2:])
            state = (zero, zero)
        h, c = state
        i, f, o, g = self.gates(torch.cat([x, h], dim=1)).chunk(4, dim=1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, (h, c)


def apply_kernels(frame: Tensor, kernels: Tensor) -> Tensor:
    """Each sample's frame (B, C, H, W) moved by its own kernels (B, K, k, k), one grouped convolution:
    (B, K, C, H, W)."""
    batch, channels, height, width = frame.shape
    count, size = kernels.shape[1], kernels.shape[-1]
    weight = kernels[:, None].expand(-1, channels, -1, -1, -1).reshape(batch * channels * count, 1, size, size)
    moved = F.conv2d(frame.reshape(1, batch * channels, height, width), weight, padding=size // 2,
                     groups=batch * channels)
    return moved.view(batch, channels, count, height, width).transpose(1, 2)


class CDNAPredictor(nn.Module):
    """One step of the video model: (frame (B, C, 64, 64) at model scale, action (B, 4), LSTM state) ->
    (next frame, new state); see VSFConfig for the composition."""

    def __init__(self, channels: int, width: int, kernels: int, kernel_size: int, action_maps: bool,
                 action_sigma: float):
        super().__init__()
        self.kernels, self.kernel_size = kernels, kernel_size
        self.action_maps, self.action_sigma = action_maps, action_sigma
        w = width
        self.enc = nn.ModuleList([_conv(channels + 2 * action_maps, w, 2), _conv(w, 2 * w, 2), _conv(2 * w, 4 * w, 2)])
        self.action = nn.Linear(4, 4 * w)
        self.lstm = ConvLSTMCell(4 * w, 4 * w)
        self.dec = nn.ModuleList([_conv(4 * w + 2 * w, 2 * w), _conv(2 * w + w, w)])
        self.kernel_head = nn.Linear(4 * w * 8 * 8, kernels * kernel_size ** 2)
        # per-pixel heads at full resolution, from the 32x32 map upsampled: the composite's masks (generated,
        # unchanged, K moved) and the generated frame
        self.mask_head = nn.Conv2d(w, kernels + 2, 1)
        self.generate = nn.Conv2d(w, channels, 1)

    def forward(self, frame: Tensor, action: Tensor, state=None, channel: int | None = None
                ) -> tuple[Tensor, tuple[Tensor, Tensor]]:
        """The next frame, or with `channel` only that channel of it (B, 1, H, W): what a cost reads."""
        batch, _, height, width = frame.shape
        x = frame
        if self.action_maps:
            maps = [pick_channel(action[:, i:i + 2], height, width, self.action_sigma).to(frame.dtype) for i in (0, 2)]
            x = torch.cat([frame, *maps], dim=1)
        skips = []
        for layer in self.enc:
            x = layer(x)
            skips.append(x)
        tiled = self.action(action.to(x.dtype))[:, :, None, None]  # added at every cell of the 8x8 map
        h, state = self.lstm(x + tiled, state)
        y = h
        for layer, skip in zip(self.dec, (skips[1], skips[0])):
            y = F.interpolate(y, size=skip.shape[-2:], mode="nearest")
            y = layer(torch.cat([y, skip], dim=1))
        y = F.interpolate(y, size=(height, width), mode="bilinear", align_corners=False)
        kernels = F.relu(self.kernel_head(h.flatten(1))).view(batch, self.kernels, -1) + 1e-6
        kernels = (kernels / kernels.sum(-1, keepdim=True)).view(batch, self.kernels, self.kernel_size, self.kernel_size)
        generated = self.generate(y)
        if channel is not None:
            frame, generated = frame[:, channel:channel + 1], generated[:, channel:channel + 1]
        candidates = torch.cat([generated[:, None], frame[:, None], apply_kernels(frame, kernels)], dim=1)
        weights = torch.softmax(self.mask_head(y), dim=1)[:, :, None]  # (B, K + 2, 1, H, W)
        return (weights * candidates).sum(1), state


class VSFPolicy(SafetensorsOnly, PreTrainedPolicy):
    """Visual foresight on cloth: predict the frames an action sequence leads to and plan the one whose
    predicted cloth mask covers most."""

    config_class = VSFConfig
    name = "vsf"

    def __init__(self, config: VSFConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = c = config
        channels = sum(CHANNELS[k] for k in c.image_keys)
        self.mask_channel = sum(CHANNELS[k] for k in c.image_keys[:c.image_keys.index("mask")])
        self.predictor = CDNAPredictor(channels, c.width, c.kernels, c.kernel_size, c.action_maps, c.action_sigma)
        self.reset()

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        """Restart the planner's random stream (same seed, same actions)."""
        self.stopped = False  # whether the last select_action was a stop
        self.predicted_gain = None  # the last plan's predicted NC gain over doing nothing (None: no plan made)
        self._planner_rng = torch.Generator().manual_seed(self.config.seed)

    def frames(self, batch: dict[str, Tensor]) -> Tensor:
        """The batch's images (B, T, C, H, W) of `image_keys` at model scale, joined along channels."""
        images = to_model_images(batch_images(batch, self.config.image_keys))
        return torch.cat([images[k] for k in self.config.image_keys], dim=2)

    def rollout(self, frame: Tensor, actions: Tensor) -> Tensor:
        """The frames (B, H, C, 64, 64) predicted from `frame` (B, C, 64, 64) under actions (B, H, 4), each
        step from the previous prediction."""
        out, state = [], None
        for t in range(actions.shape[1]):
            frame, state = self.predictor(frame, actions[:, t], state)
            out.append(frame)
        return torch.stack(out, dim=1)

    def predicted_mask(self, frame: Tensor, actions: Tensor) -> Tensor:
        """The cloth mask (B, 64, 64) in [0, 1] predicted after actions (B, H, 4) from `frame`: the last step
        composes the mask channel only."""
        state = None
        for t in range(actions.shape[1] - 1):
            frame, state = self.predictor(frame, actions[:, t], state)
        last, _ = self.predictor(frame, actions[:, -1], state, channel=self.mask_channel)
        return (last[:, 0] + 0.5).clamp(0, 1)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Mean squared error of the closed-loop predictions of frames 1..T-1 from frame 0 and the actions,
        over the transitions inside their episode (up to the first padded frame)."""
        c = self.config
        frames = self.frames(batch)
        action = batch["action"].float()
        steps = frames.shape[1] - 1
        valid = ~batch["action_is_pad"][:, 1:].bool()
        if "observation.is_terminal" in batch:
            valid &= ~batch["observation.is_terminal"][:, :-1].bool()
        valid = valid.long().cumprod(dim=1).bool()  # a window ends at its episode's end
        predicted = self.rollout(frames[:, 0], action[:, :steps])
        error = (predicted - frames[:, 1:]) ** 2  # (B, T-1, C, H, W)
        weight = torch.ones(error.shape[2], device=error.device)
        weight[self.mask_channel] = c.mask_weight
        per_step = (error * weight[:, None, None]).mean(dim=(2, 3, 4))
        count = valid.sum().clamp(min=1)
        loss = (per_step * valid).sum() / count
        mask_error = (error[:, :, self.mask_channel].mean(dim=(2, 3)) * valid).sum() / count
        return loss, {"mse": float(loss.detach()), "mask_mse": float(mask_error.detach()),
                      "transitions": float(valid.float().mean())}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    def coverage_scorer(self, frame: Tensor):
        """score(actions (N, H, 4)) -> the pixels (N,) that the predicted mask after the last action calls cloth
        (above 0.5). Counted, not summed: a blurred prediction spreads mask over more pixels than the cloth
        covers, and CEM finds the actions whose predictions blur most (summing the soft mask, the planner
        lowered NC on three eval states of a 1,000-update model from 0.67, 0.82 and 0.42 to 0.47, 0.37 and
        0.41 in four actions)."""

        def score(actions: Tensor) -> Tensor:
            return torch.cat([(self.predicted_mask(frame.expand(len(chunk), -1, -1, -1), chunk) > 0.5).sum(dim=(1, 2))
                              for chunk in actions.split(SCORE_CHUNK)]).float()

        return score

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The first pick-and-place (1, 4) of the CEM plan for the current observation (batch row 0), or a
        no-op (`stopped`) when the observed mask is flat enough or (`no_op_candidate`) doing nothing is
        predicted to cover more than the plan's first action."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v[:1].to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        mask = observed_mask(batch)
        if mask is None:
            raise ValueError("vsf plans on the observed cloth mask: the observation has no observation.images.mask")
        self.stopped, self.predicted_gain = c.mask_reads_flat(mask), None
        if self.stopped:
            return no_op_action(mask, device)
        frame = self.frames(batch)[:, 0]
        score = self.coverage_scorer(frame)
        cem = CEMConfig(c.population, c.iterations, c.elite_fraction, c.horizon, mask_pick=c.mask_pick, stop_std=0,
                        returns=c.planner_returns)
        plan = cem_plan(score, cem, mask, self._planner_rng, device)
        no_op = no_op_action(mask, device)
        moved, still = score(torch.stack([plan[:1], no_op])).tolist()
        self.predicted_gain = (moved - still) / c.stop_mask_scale
        self.stopped = c.no_op_candidate and self.predicted_gain < 0  # doing nothing is predicted to cover more
        return no_op if self.stopped else plan[:1].float()
