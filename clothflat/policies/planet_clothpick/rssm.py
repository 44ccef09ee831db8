"""The recurrent state-space model of PlaNet (Hafner et al. 2019) with PlaNet-ClothPick's losses.

Layout as in the PlaNet reference implementations: a 4-layer conv encoder to a 1,024 embedding, a GRU
cell transition h_t = f(h_{t-1}, z_{t-1}, a_{t-1}), a Gaussian prior p(z_t | h_t) and posterior
q(z_t | h_t, e_t), transposed-conv decoders and MLP reward (or NC) heads on (h_t, z_t).
Time convention: frame t holds observation t and the action a_t taken there; r_t is the reward of that
transition and is predicted from the state at t + 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn
from torch.distributions import Normal, kl_divergence

LATENTS = ("gaussian", "categorical")


@dataclass
class RSSMState:
    """Deterministic belief h, stochastic state z, and the distribution z was drawn from: the Gaussian's
    (mean, std), or for categorical latents the logits in `mean` and an empty `std`."""

    h: torch.Tensor
    z: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    def features(self) -> torch.Tensor:
        return torch.cat([self.h, self.z], dim=-1)

    def row(self, index: int) -> RSSMState:
        """Batch element `index`, keeping a batch dimension of 1."""
        return RSSMState(*(getattr(self, f)[index:index + 1] for f in ("h", "z", "mean", "std")))



def stack_states(states: list[RSSMState], dim: int = 1) -> RSSMState:
    """Stack per-step states along a new time dimension."""
    return RSSMState(*(torch.stack([getattr(s, f) for s in states], dim) for f in ("h", "z", "mean", "std")))


class ConvEncoder(nn.Module):
    """(B, C, 64, 64) in [-0.5, 0.5] -> (B, embedding); `feature_maps` also gives the first two layers'
    activations (B, depth, 31, 31) and (B, 2 depth, 14, 14) for action-local conditioning."""

    def __init__(self, channels: int, depth: int = 32, embedding: int = 1024):
        super().__init__()
        self.convs = nn.Sequential(
            nn.Conv2d(channels, depth, 4, 2), nn.ReLU(),
            nn.Conv2d(depth, 2 * depth, 4, 2), nn.ReLU(),
            nn.Conv2d(2 * depth, 4 * depth, 4, 2), nn.ReLU(),
            nn.Conv2d(4 * depth, 8 * depth, 4, 2), nn.ReLU(),
            nn.Flatten(),
        )
        flat = 8 * depth * 2 * 2
        self.fc = nn.Identity() if flat == embedding else nn.Linear(flat, embedding)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc(self.convs(x))

    def feature_maps(self, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The embedding and the activations after the first and second conv layers."""
        maps = []
        for index, layer in enumerate(self.convs):
            x = layer(x)
            if index in (1, 3):  # after the ReLUs of conv 1 and conv 2
                maps.append(x)
        return self.fc(x), maps


def conv_grid(x: torch.Tensor, layer: int, size: int) -> torch.Tensor:
    """Pixel-space coordinates in [-1, 1] (the 64-pixel input) to grid_sample coordinates (align_corners)
    of the map after `layer` (1-based) 4x4 stride-2 unpadded convs, of `size` cells: cell k of that map is
    centred on input pixel coordinate centre_l(k) = centre_{l-1}(2k + 1.5), centre_0(k) = k + 0.5."""
    scale, offset = 1.0, 0.5
    for _ in range(layer):
        scale, offset = 2 * scale, 1.5 * scale + offset
    cell = ((x + 1) * 32 - offset) / scale
    return 2 * cell / (size - 1) - 1


def sample_points(maps: list[torch.Tensor], points: torch.Tensor) -> torch.Tensor:
    """Bilinear samples of conv feature maps (M, C_l, S_l, S_l) at pixel-space points (M, P, 2) (x = column,
    y = row, as the planner's mask test) -> (M, P, sum C_l); points off the map take its border."""
    out = []
    for layer, fmap in enumerate(maps, start=1):
        grid = conv_grid(points, layer, fmap.shape[-1]).unsqueeze(2).to(fmap.dtype)  # (M, P, 1, 2)
        sampled = F.grid_sample(fmap, grid, mode="bilinear", padding_mode="border", align_corners=True)
        out.append(sampled[..., 0].transpose(1, 2))  # (M, P, C_l)
    return torch.cat(out, dim=-1)


def fourier_features(x: torch.Tensor, frequencies: int) -> torch.Tensor:
    """sin and cos of 2^k pi x for k < frequencies, per coordinate: (..., D) -> (..., 2 D frequencies)."""
    scales = math.pi * 2.0 ** torch.arange(frequencies, device=x.device, dtype=x.dtype)
    angles = (x.unsqueeze(-1) * scales).flatten(-2)
    return torch.cat([torch.sin(angles), torch.cos(angles)], dim=-1)


def conv_transpose_of_vector(x: torch.Tensor, layer: nn.ConvTranspose2d) -> torch.Tensor:
    """`layer(x.view(B, C, 1, 1))` as one matrix product: a transposed convolution of a 1x1 map places a
    copy of its kernel, weighted by each input channel, and nothing overlaps (the same sums, 3x faster)."""
    out = x @ layer.weight.flatten(1)
    return out.view(-1, layer.out_channels, *layer.kernel_size) + layer.bias.view(1, -1, 1, 1)


def conv_transpose_subpixel(x: torch.Tensor, layer: nn.ConvTranspose2d) -> torch.Tensor:
    """`layer(x)` for a transposed convolution of stride s without padding, as one convolution with s^2 times
    the output channels and a pixel shuffle: output pixel (s i + p, s j + q) only meets the kernel taps
    (s a + p, s b + q), so each of the s^2 phases is an ordinary convolution with the flipped sub-kernel.
    The same sums in another order; on a CPU 1.2-3x faster forward and backward than the transposed
    convolution when it has few output channels (the decoder's last layer: 3x for one)."""
    (stride, _), (size, _) = layer.stride, layer.kernel_size
    square = layer.stride == (stride, stride) and layer.kernel_size == (size, size)
    if not square or layer.padding != (0, 0) or layer.output_padding != (0, 0) or layer.groups != 1 \
            or layer.dilation != (1, 1):
        raise ValueError(f"conv_transpose_subpixel: {layer} is not square, or has padding, groups or dilation")
    taps = -(-size // stride)  # sub-kernel size; the kernel is zero-padded to taps * stride
    pad = taps * stride - size
    weight = F.pad(layer.weight, (0, pad, 0, pad)).unflatten(2, (taps, stride)).unflatten(4, (taps, stride))
    # (in, out, a, p, b, q) -> (out, p, q, in, a, b), the taps flipped: conv2d correlates
    weight = weight.permute(1, 3, 5, 0, 2, 4).flip(-2, -1).reshape(-1, layer.in_channels, taps, taps)
    out = F.pixel_shuffle(F.conv2d(x, weight, padding=taps - 1), stride)
    height, width = ((n - 1) * stride + size for n in x.shape[-2:])
    return out[..., :height, :width] + layer.bias.view(1, -1, 1, 1)


class ConvDecoder(nn.Module):
    """(B, features) -> (B, C, 64, 64). The first and last transposed convolutions run as a matrix product
    and a sub-pixel convolution (the same sums: a training update 1.2x faster on a CPU)."""

    def __init__(self, features: int, channels: int, depth: int = 32, embedding: int = 1024):
        super().__init__()
        self.embedding = embedding
        self.fc = nn.Linear(features, embedding)
        self.deconvs = nn.Sequential(
            nn.ConvTranspose2d(embedding, 4 * depth, 5, 2), nn.ReLU(),
            nn.ConvTranspose2d(4 * depth, 2 * depth, 5, 2), nn.ReLU(),
            nn.ConvTranspose2d(2 * depth, depth, 6, 2), nn.ReLU(),
            nn.ConvTranspose2d(depth, channels, 6, 2),
        )

    def forward(self, feats: torch.Tensor) -> torch.Tensor:
        first, *middle, last = self.deconvs
        x = conv_transpose_of_vector(self.fc(feats), first)
        for layer in middle:
            x = layer(x)
        return conv_transpose_subpixel(x, last)


def mlp_head(features: int, hidden: int, out: int = 1, layers: int = 3) -> nn.Sequential:
    """`layers` linear layers with ReLU between them."""
    mods: list[nn.Module] = []
    width = features
    for _ in range(layers - 1):
        mods += [nn.Linear(width, hidden), nn.ReLU()]
        width = hidden
    mods.append(nn.Linear(width, out))
    return nn.Sequential(*mods)


class Transition(nn.Module):
    """The RSSM's recurrent core: prior and posterior over z.

    `latent` "gaussian" (PlaNet): z is `stoch` Gaussians with std floored at `min_std`. "categorical"
    (DreamerV2): z is `stoch` one-hot vectors of `classes` classes, sampled with straight-through gradients
    (the mode when not sampling); a state's `mean` then holds the logits (..., stoch, classes) and its
    `std` is empty (..., 0)."""

    def __init__(self, deter: int, stoch: int, hidden: int, action: int, embedding: int, min_std: float,
                 latent: str = "gaussian", classes: int = 32):
        super().__init__()
        if latent not in LATENTS:
            raise ValueError(f"latent must be one of {LATENTS}, got {latent!r}")
        self.deter, self.stoch, self.min_std, self.latent, self.classes = deter, stoch, min_std, latent, classes
        self.z_dim = stoch * classes if latent == "categorical" else stoch
        params = stoch * classes if latent == "categorical" else 2 * stoch
        self.embed_state_action = nn.Linear(self.z_dim + action, deter)
        self.rnn = nn.GRUCell(deter, deter)
        self.embed_prior = nn.Linear(deter, hidden)
        self.prior_out = nn.Linear(hidden, params)
        self.embed_posterior = nn.Linear(deter + embedding, hidden)
        self.posterior_out = nn.Linear(hidden, params)

    def _state(self, h: torch.Tensor, out: torch.Tensor, sample: bool) -> RSSMState:
        """The state with belief h whose z distribution has parameters `out`."""
        if self.latent == "categorical":
            logits = out.unflatten(-1, (self.stoch, self.classes))
            probs = torch.softmax(logits.float(), -1)
            index = torch.multinomial(probs.flatten(0, -2), 1).view(probs.shape[:-1]) if sample \
                else probs.argmax(-1)
            one_hot = F.one_hot(index, self.classes).to(probs.dtype)
            z = (one_hot + (probs - probs.detach())).flatten(-2).to(out.dtype)  # straight-through: exactly one-hot
            return RSSMState(h, z, logits, out.new_zeros(*out.shape[:-1], 0))
        mean, raw_std = out.chunk(2, dim=-1)
        std = F.softplus(raw_std) + self.min_std
        z = mean + std * torch.randn_like(std) if sample else mean
        return RSSMState(h, z, mean, std)

    def initial(self, batch: int, device, dtype=torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
        """Zero belief and state."""
        return (torch.zeros(batch, self.deter, device=device, dtype=dtype),
                torch.zeros(batch, self.z_dim, device=device, dtype=dtype))

    def step_belief(self, h: torch.Tensor, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """h_t from (h_{t-1}, z_{t-1}, a_{t-1})."""
        x = F.relu(self.embed_state_action(torch.cat([z, action], dim=-1)))
        return self.rnn(x, h)

    def prior(self, h: torch.Tensor, sample: bool = True) -> RSSMState:
        return self._state(h, self.prior_out(F.relu(self.embed_prior(h))), sample)

    def posterior(self, h: torch.Tensor, embed: torch.Tensor, sample: bool = True) -> RSSMState:
        return self._state(h, self.posterior_out(F.relu(self.embed_posterior(torch.cat([h, embed], -1)))), sample)

    def observe(self, embeds: torch.Tensor, actions: torch.Tensor, sample: bool = True,
                start: tuple[torch.Tensor, torch.Tensor] | None = None) -> tuple[RSSMState, RSSMState]:
        """Filter a sequence: embeds (B, T, E), actions (B, T, A) -> posterior and prior states (B, T, ...).

        Step 0 starts from `start` (default zeros) with a zero action; step t > 0 uses a_{t-1}.
        """
        batch, steps = embeds.shape[:2]
        h, z = start if start is not None else self.initial(batch, embeds.device, embeds.dtype)
        posts, priors = [], []
        for t in range(steps):
            if t > 0 or start is not None:
                prev_action = actions[:, t - 1] if t > 0 else torch.zeros_like(actions[:, 0])
                h = self.step_belief(h, z, prev_action)
            prior = self.prior(h, sample)
            post = self.posterior(h, embeds[:, t], sample)
            z = post.z
            posts.append(post)
            priors.append(prior)
        return stack_states(posts), stack_states(priors)

    def imagine(self, h: torch.Tensor, z: torch.Tensor, actions: torch.Tensor, sample: bool = True) -> RSSMState:
        """Open-loop prior rollout from (h, z) under actions (B, H, A) -> states (B, H, ...)."""
        states = []
        for t in range(actions.shape[1]):
            h = self.step_belief(h, z, actions[:, t])
            state = self.prior(h, sample)
            z = state.z
            states.append(state)
        return stack_states(states)


def balanced_kl(post: RSSMState, prior: RSSMState, alpha: float, free_nats: float,
                mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """KL balancing (DreamerV2): alpha * KL(sg(post) || prior) + (1 - alpha) * KL(post || sg(prior)),
    each term's batch mean floored at `free_nats`. Returns (loss, the plain KL's mean) for logging."""
    def kl(p_mean, p_std, q_mean, q_std):
        if p_std.shape[-1] == 0:  # categorical: mean holds the logits (..., stoch, classes)
            log_p, log_q = torch.log_softmax(p_mean.float(), -1), torch.log_softmax(q_mean.float(), -1)
            value = (log_p.exp() * (log_p - log_q)).sum((-2, -1))
        else:
            value = kl_divergence(Normal(p_mean, p_std), Normal(q_mean, q_std)).sum(-1)
        return value[mask].mean() if mask is not None else value.mean()

    lhs = kl(post.mean.detach(), post.std.detach(), prior.mean, prior.std)  # trains the prior
    rhs = kl(post.mean, post.std, prior.mean.detach(), prior.std.detach())  # regularises the posterior
    floor = torch.as_tensor(free_nats, device=lhs.device, dtype=lhs.dtype)
    loss = alpha * torch.maximum(lhs, floor) + (1 - alpha) * torch.maximum(rhs, floor)
    return loss, lhs.detach()
