"""PlaNet-ClothPick's world model: image I/O variants around the RSSM, and its training loss."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from clothflat.policies.planet_clothpick.rssm import (
    ConvDecoder, ConvEncoder, RSSMState, Transition, balanced_kl, conv_grid, fourier_features, mlp_head,
    sample_points,
)

CHANNELS = {"rgb": 3, "depth": 1, "mask": 1}
TABLE_DEPTH = 1.0  # metres from the camera
DEPTH_SCALE = 0.1  # metres of cloth height mapped to one unit
RANK_MIN_GAP = 0.005  # sibling pairs whose true NC differs by less are not ranked (ties, both mis-picks)
RANK_TEMPERATURE = 0.02  # NC difference over which the ranking loss's logistic goes from 0.27 to 0.73
RANKING_LOSSES = ("pairwise", "listwise")


def expand_keys(spec: str) -> tuple[str, ...]:
    """'rgbd' -> ('rgb', 'depth'); 'rgb', 'depth', 'mask' stand for themselves; '+' joins several."""
    keys: list[str] = []
    for part in spec.split("+"):
        if part == "rgbd":
            keys += ["rgb", "depth"]
        elif part in CHANNELS:
            keys.append(part)
        else:
            raise ValueError(f"unknown image key {part!r} in {spec!r}; use rgb, depth, mask, rgbd, joined by '+'")
    return tuple(dict.fromkeys(keys))


def to_model_images(images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Dataset images (..., C, H, W) to the model's scale, centred near zero: rgb and mask in [0, 1]
    minus 0.5; depth (metres from the camera) as cloth height over DEPTH_SCALE minus 0.5."""
    out = {}
    for key, value in images.items():
        if key == "depth":
            out[key] = (TABLE_DEPTH - value) / DEPTH_SCALE - 0.5
        else:
            out[key] = value - 0.5
    return out


@dataclass
class LossWeights:
    """Weights of each loss term; 0 switches a term off (the paper's ablations)."""

    observation: float = 1.0
    reward: float = 1.0
    kl: float = 1.0
    kl_balance: float = 0.8
    free_nats: float = 1.0
    overshooting_distance: int = 2
    overshooting_kl: float = 0.1
    prior_reward: float = 0.1
    pick_map: float = 0.0


@dataclass
class Encoded:
    """Embeddings (B, T, E) of observations and, with action-local conditioning or the pick map, the
    encoder's first two feature maps (B, T, C_l, S_l, S_l) from which the actions taken there are read."""

    embed: torch.Tensor
    maps: list[torch.Tensor]

    def row(self, index: int) -> Encoded:
        """Batch element `index`, keeping a batch dimension of 1."""
        return Encoded(self.embed[index:index + 1], [m[index:index + 1] for m in self.maps])


class WorldModel(nn.Module):
    """Encoder of the input keys, RSSM, decoders of the output keys, and a reward or next-NC head.

    The transition reads an action through `action_input`: the raw 4-vector, with `action_fourier`
    frequencies of sin/cos features of it, and with `action_local` the encoder's feature maps of the
    observation the action was taken in, sampled bilinearly at the pick and the place pixel."""

    def __init__(self, inputs: tuple[str, ...], outputs: tuple[str, ...], deter: int = 200, stoch: int = 30,
                 hidden: int = 200, embedding: int = 1024, cnn_depth: int = 32, min_std: float = 0.1,
                 head: str = "reward", action_local: bool = False, action_fourier: int = 0,
                 latent: str = "gaussian", classes: int = 32, head_layers: int = 3, pick_map: bool = False):
        super().__init__()
        if head not in ("reward", "nc"):
            raise ValueError(f"head must be 'reward' or 'nc', got {head!r}")
        self.inputs, self.outputs, self.head_kind = inputs, outputs, head
        self.action_local, self.action_fourier = action_local, action_fourier
        in_channels = sum(CHANNELS[k] for k in inputs)
        self.encoder = ConvEncoder(in_channels, cnn_depth, embedding)
        action_dim = 4 + 8 * action_fourier + (2 * 3 * cnn_depth if action_local else 0)
        self.transition = Transition(deter, stoch, hidden, action_dim, embedding, min_std, latent, classes)
        feats = deter + self.transition.z_dim
        self.decoders = nn.ModuleDict({k: ConvDecoder(feats, CHANNELS[k], cnn_depth, embedding) for k in outputs})
        # reward head: the reward of the transition into this state; nc head: NC and mis-pick logit
        self.head = mlp_head(feats, hidden, 1 if head == "reward" else 2, head_layers)
        # the dense pick map: the NC change a pick at each cell of the second conv layer's map leads to
        self.pick_head = nn.Conv2d(2 * cnn_depth, 1, 1) if pick_map else None

    def encode(self, images: dict[str, torch.Tensor]) -> Encoded:
        """Model-scale images (B, T, C, H, W) of the input keys -> embeddings (B, T, E) (and feature maps)."""
        x = torch.cat([images[k] for k in self.inputs], dim=-3)
        batch, steps = x.shape[:2]
        if not (self.action_local or self.pick_head is not None):
            return Encoded(self.encoder(x.flatten(0, 1)).view(batch, steps, -1), [])
        embed, maps = self.encoder.feature_maps(x.flatten(0, 1))
        return Encoded(embed.view(batch, steps, -1), [m.view(batch, steps, *m.shape[1:]) for m in maps])

    def action_input(self, actions: torch.Tensor, encoded: Encoded | None = None) -> torch.Tensor:
        """The transition's input for actions (B, T, 4) taken in the observations `encoded` (B, T, ...), or
        for N candidate actions (N, 1, 4) or (N, 4) in one observation (B = T = 1) -> (..., action_dim).
        Action-local features need the observation; without one (imagined steps) they are refused."""
        parts = [actions]
        if self.action_fourier:
            parts.append(fourier_features(actions, self.action_fourier))
        if self.action_local:
            if encoded is None:
                raise ValueError("action-local conditioning needs the observation the action is taken in")
            maps = [m.flatten(0, 1) for m in encoded.maps]  # (M, C, S, S), M = B * T
            points = actions.reshape(len(maps[0]), -1, 2)  # pick and place of each action, per map
            local = sample_points(maps, points)  # (M, P, C)
            parts.append(local.reshape(*actions.shape[:-1], -1))
        return torch.cat(parts, dim=-1)

    def pick_gain(self, encoded: Encoded, picks: torch.Tensor) -> torch.Tensor:
        """The pick map's predicted NC change of picking at pixel-space points (B, T, [P,] 2) of the
        observations `encoded` (B, T) -> (B, T[, P])."""
        fmap = encoded.maps[1].flatten(0, 1)  # (M, 2 depth, 14, 14)
        gains = self.pick_head(fmap)  # (M, 1, 14, 14)
        grid = conv_grid(picks.reshape(len(gains), -1, 1, 2), 2, gains.shape[-1]).to(gains.dtype)
        sampled = F.grid_sample(gains, grid, mode="bilinear", padding_mode="border", align_corners=True)
        return sampled.reshape(picks.shape[:-1])

    def pick_gain_cells(self, encoded: Encoded) -> tuple[torch.Tensor, torch.Tensor]:
        """For one observation (B = T = 1): the pick map's cell centres in pixel space (S * S, 2) and their
        predicted NC changes (S * S,)."""
        gains = self.pick_head(encoded.maps[1][0])[0, 0]  # (S, S): rows are y, columns x
        size = gains.shape[-1]
        centre = (4 * torch.arange(size, device=gains.device, dtype=torch.float32) + 5) / 32 - 1  # conv_grid's inverse
        y, x = torch.meshgrid(centre, centre, indexing="ij")
        return torch.stack([x.flatten(), y.flatten()], dim=1), gains.flatten().float()

    def observe(self, encoded: Encoded, actions: torch.Tensor, sample: bool = True) -> tuple[RSSMState, RSSMState]:
        """Posterior and prior states (B, T, ...) of encoded observations under the actions (B, T, 4)."""
        return self.transition.observe(encoded.embed, self.action_input(actions, encoded), sample)

    def decode(self, state: RSSMState) -> dict[str, torch.Tensor]:
        """States (B, T, ...) -> reconstructed images (B, T, C, H, W) per output key."""
        feats = state.features()
        out = {}
        for key, decoder in self.decoders.items():
            images = decoder(feats.flatten(0, 1))
            out[key] = images.view(*feats.shape[:2], *images.shape[1:])
        return out

    def predict_head(self, state: RSSMState) -> torch.Tensor:
        """Reward (..., 1) or (NC, mis-pick logit) (..., 2) for states (..., features)."""
        return self.head(state.features())

    def loss(self, images: dict[str, torch.Tensor], actions: torch.Tensor, rewards: torch.Tensor,
             nc: torch.Tensor, mispick: torch.Tensor, valid: torch.Tensor, w: LossWeights
             ) -> tuple[dict[str, torch.Tensor], RSSMState]:
        """All loss terms for a batch of windows, and the posterior states (B, T, ...) they were computed on.

        images: model-scale (B, T, C, H, W) per key; actions (B, T, 4); rewards, nc, mispick (B, T);
        valid (B, T) bool, False on padding. Reward r_t and mis-pick m_t belong to the transition t -> t+1.
        """
        encoded = self.encode(images)
        action_inputs = self.action_input(actions, encoded)
        post, prior = self.transition.observe(encoded.embed, action_inputs)
        terms: dict[str, torch.Tensor] = {}
        zero = actions.new_zeros(())
        if w.observation:
            recon = self.decode(post)
            per_key = {k: ((recon[k] - images[k]) ** 2).sum(dim=(-3, -2, -1))[valid].mean() for k in self.outputs}
            terms.update({f"obs_{k}": v for k, v in per_key.items()})
            terms["observation"] = sum(per_key.values())
        step = valid[:, 1:] & valid[:, :-1]  # transitions t -> t+1 inside the window
        post_next = _slice(post, 1)
        prior_next = _slice(prior, 1)
        terms["reward"] = self._head_loss(post_next, rewards[:, :-1], nc[:, 1:], mispick[:, :-1], step) if w.reward \
            else zero
        terms["prior_reward"] = self._head_loss(prior_next, rewards[:, :-1], nc[:, 1:], mispick[:, :-1], step) \
            if w.prior_reward else zero
        kl_loss, kl_value = balanced_kl(post_next, prior_next, w.kl_balance, w.free_nats, step)
        terms["kl"], terms["kl_value"] = kl_loss, kl_value
        terms["overshooting"] = self._overshooting(post, action_inputs, valid, w) if w.overshooting_kl else zero
        if w.pick_map:
            before = Encoded(encoded.embed[:, :-1], [m[:, :-1] for m in encoded.maps])  # where each pick was made
            gain = self.pick_gain(before, actions[:, :-1, :2])
            terms["pick_map"] = ((gain - (nc[:, 1:] - nc[:, :-1])) ** 2)[step].mean()
        terms["loss"] = (w.observation * terms.get("observation", zero) + w.reward * terms["reward"]
                         + w.kl * terms["kl"] + w.prior_reward * terms["prior_reward"]
                         + w.overshooting_kl * terms["overshooting"] + w.pick_map * terms.get("pick_map", zero))
        return terms, post

    def sibling_loss(self, images: dict[str, torch.Tensor], actions: torch.Tensor, next_nc: torch.Tensor,
                     mispick: torch.Tensor, root_nc: torch.Tensor, kind: str = "pairwise") -> dict[str, torch.Tensor]:
        """Head and ranking losses on sibling groups, scored as the planner scores candidates: the root's
        posterior mean from a zero belief, then the prior mean after each candidate (no sampling).

        images: model-scale (G, 1, C, H, W) root observations per key; actions (G, K, 4) candidates taken
        at the root; next_nc, mispick (G, K) their outcomes; root_nc (G,) the roots' NC. `sibling_nc` is the
        head loss on the priors; `ranking` is, with `kind` "pairwise", the logistic loss on predicted NC over
        the pairs whose true NC differs by more than RANK_MIN_GAP, or with "listwise" the cross-entropy from
        the softmax of the true NC to the softmax of the predicted NC over each group; both at temperature
        RANK_TEMPERATURE. With a pick map, `sibling_pick_map` is the map's squared error at every candidate's
        pick pixel against its NC change from the root (K picks per root, many off the experts' path)."""
        groups, k = actions.shape[:2]
        encoded = self.encode(images)
        t = self.transition
        h0, _ = t.initial(groups, actions.device, encoded.embed.dtype)
        root = t.posterior(h0, encoded.embed[:, 0], sample=False)
        inputs = self.action_input(actions, encoded).flatten(0, 1)  # (G * K, A)
        h = t.step_belief(root.h.repeat_interleave(k, 0), root.z.repeat_interleave(k, 0), inputs)
        prior = t.prior(h, sample=False)
        every = torch.ones(groups * k, dtype=torch.bool, device=actions.device)
        head = self._head_loss(prior, next_nc.new_zeros(groups * k), next_nc.flatten(), mispick.flatten(), every)
        predicted = self.predict_head(prior)[:, 0].float().view(groups, k)
        terms = {"sibling_nc": head, "ranking": ranking_loss(predicted, next_nc, kind)}
        if self.pick_head is not None:
            gain = self.pick_gain(encoded, actions[:, None, :, :2])[:, 0]  # (G, K)
            terms["sibling_pick_map"] = ((gain - (next_nc - root_nc[:, None])) ** 2).mean()
        return terms

    def _head_loss(self, state: RSSMState, reward, next_nc, mispick, mask) -> torch.Tensor:
        out = self.predict_head(state)
        if self.head_kind == "reward":
            return ((out[..., 0] - reward) ** 2)[mask].mean()
        nc_loss = ((out[..., 0] - next_nc) ** 2)[mask].mean()
        pick_loss = F.binary_cross_entropy_with_logits(out[..., 1], mispick.float(), reduction="none")[mask].mean()
        return nc_loss + 0.1 * pick_loss

    def _overshooting(self, post: RSSMState, actions, valid, w: LossWeights) -> torch.Tensor:
        """Latent overshooting: priors rolled d = 2..D steps open-loop from each posterior, matched to the
        posterior d steps later by the balanced KL (distance 1 is the ordinary KL term). `actions` are the
        transition's inputs (with action-local features, those of the observed frames)."""
        steps = actions.shape[1]
        total, count = actions.new_zeros(()), 0
        for d in range(2, w.overshooting_distance + 1):
            if steps <= d:
                break
            h = post.h[:, : steps - d].flatten(0, 1)
            z = post.z[:, : steps - d].flatten(0, 1)
            acts = torch.stack([actions[:, k: steps - d + k] for k in range(d)], dim=2).flatten(0, 1)
            rolled = self.transition.imagine(h, z, acts)
            end = RSSMState(*(getattr(rolled, f)[:, -1] for f in ("h", "z", "mean", "std")))
            target = _slice(post, d, flat=True)
            mask = (valid[:, d:] & valid[:, : steps - d]).flatten()
            loss, _ = balanced_kl(target, end, w.kl_balance, w.free_nats, mask)
            total, count = total + loss, count + 1
        return total / max(count, 1)


def _slice(state: RSSMState, start: int, flat: bool = False) -> RSSMState:
    """Time steps start.. of (B, T, ...) states, optionally flattened to (B * T', ...)."""
    parts = [getattr(state, f)[:, start:] for f in ("h", "z", "mean", "std")]
    return RSSMState(*(p.flatten(0, 1) for p in parts)) if flat else RSSMState(*parts)


def ranking_loss(predicted: torch.Tensor, true: torch.Tensor, kind: str = "pairwise") -> torch.Tensor:
    """Ranking loss of predicted against true NC over (G, K) sibling groups (see `sibling_loss`)."""
    if kind == "listwise":
        target = F.softmax(true / RANK_TEMPERATURE, dim=-1)
        return -(target * F.log_softmax(predicted / RANK_TEMPERATURE, dim=-1)).sum(-1).mean()
    gap = true[:, :, None] - true[:, None, :]  # (G, K, K): i better than j where > 0
    margin = predicted[:, :, None] - predicted[:, None, :]
    pairs = gap > RANK_MIN_GAP
    return F.softplus(-margin[pairs] / RANK_TEMPERATURE).mean() if bool(pairs.any()) else margin.new_zeros(())
