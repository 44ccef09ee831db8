"""PixelSACPolicy: soft actor-critic from 64x64 RGB (DrQ-SAC and CURL-SAC) and IQL, trained offline by clothflat's
loop from one-step windows; `forward` returns the critic, actor, temperature (and contrastive) losses summed,
each reaching only its own parameters."""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.rl.buffer import random_shift
from torch import Tensor, nn

from clothflat.policies.gradients import frozen
from clothflat.policies.pixel_sac.configuration_pixel_sac import PixelSACConfig
from clothflat.planning import mask_candidates, onto_mask
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images, observed_mask
from clothflat.policies.planet_clothpick.rssm import mlp_head
from clothflat.policies.planet_clothpick.world_model import to_model_images
from clothflat.policies.pretrained import SafetensorsOnly

ACTION_DIM = 4
LOG_STD_RANGE = (-10.0, 2.0)


class PixelEncoder(nn.Module):
    """SAC-AE's pixel encoder: 4 conv layers of 3x3 (the first at stride 2), a linear layer, LayerNorm, tanh."""

    def __init__(self, filters: int, feature_dim: int, size: int = 64):
        super().__init__()
        layers: list[nn.Module] = [nn.Conv2d(3, filters, 3, stride=2), nn.ReLU()]
        for _ in range(3):
            layers += [nn.Conv2d(filters, filters, 3), nn.ReLU()]
        self.convs = nn.Sequential(*layers)
        side = (size - 3) // 2 + 1 - 6
        self.fc = nn.Linear(filters * side * side, feature_dim)
        self.norm = nn.LayerNorm(feature_dim)

    def forward(self, images: Tensor) -> Tensor:
        return torch.tanh(self.norm(self.fc(self.convs(images).flatten(1))))


class TanhGaussianActor(nn.Module):
    """Actions in [-1, 1]^4 from features: a Gaussian squashed by tanh, with its log-density."""

    def __init__(self, features: int, hidden: int):
        super().__init__()
        self.net = mlp_head(features, hidden, 2 * ACTION_DIM)

    def gaussian(self, features: Tensor) -> tuple[Tensor, Tensor]:
        """The pre-tanh Gaussian's mean and log-std (log-std squashed into LOG_STD_RANGE)."""
        mean, log_std = self.net(features).chunk(2, dim=-1)
        low, high = LOG_STD_RANGE
        return mean, low + 0.5 * (high - low) * (torch.tanh(log_std) + 1)

    def forward(self, features: Tensor, sample: bool = True) -> tuple[Tensor, Tensor]:
        """(action, log-probability) with a reparameterised sample; without `sample` the mode and zeros."""
        mean, log_std = self.gaussian(features)
        if not sample:
            return torch.tanh(mean), mean.new_zeros(mean.shape[0])
        noise = torch.randn_like(mean)
        action = torch.tanh(mean + log_std.exp() * noise)
        log_prob = (-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        return action, log_prob - torch.log(1 - action ** 2 + 1e-6).sum(-1)

    def log_prob(self, features: Tensor, action: Tensor) -> Tensor:
        """The log-density (B,) of given actions (B, 4) in [-1, 1] (clipped to +-(1 - 1e-3) to stay finite)."""
        mean, log_std = self.gaussian(features)
        action = action.clamp(-1 + 1e-3, 1 - 1e-3)
        noise = (torch.atanh(action) - mean) / log_std.exp()
        log_prob = (-0.5 * noise ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
        return log_prob - torch.log(1 - action ** 2 + 1e-6).sum(-1)


class TwinQ(nn.Module):
    """Two Q networks on (features, action); SAC uses their minimum."""

    def __init__(self, features: int, hidden: int):
        super().__init__()
        self.q1 = mlp_head(features + ACTION_DIM, hidden)
        self.q2 = mlp_head(features + ACTION_DIM, hidden)

    def forward(self, features: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        x = torch.cat([features, action], dim=-1)
        return self.q1(x)[:, 0], self.q2(x)[:, 0]


class Critic(nn.Module):
    """The pixel encoder and twin Q networks."""

    def __init__(self, c: PixelSACConfig):
        super().__init__()
        self.encoder = PixelEncoder(c.filters, c.feature_dim)
        self.twin = TwinQ(c.feature_dim, c.hidden)

    def q(self, features: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        return self.twin(features, action)


def follow(target: nn.Module, online: nn.Module, tau: float) -> None:
    """Move `target`'s parameters a fraction `tau` of the way towards `online`'s (a moving average)."""
    with torch.no_grad():
        for p, tp in zip(online.parameters(), target.parameters()):
            tp.lerp_(p, tau)


class PixelSACPolicy(SafetensorsOnly, PreTrainedPolicy):
    """SAC from pixels with DrQ's augmented targets or CURL's contrastive encoder loss, or IQL on the same
    encoder and heads."""

    config_class = PixelSACConfig
    name = "pixel_sac"

    def __init__(self, config: PixelSACConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = c = config
        self.critic = Critic(c)
        self.target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = TanhGaussianActor(c.feature_dim, c.hidden)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(c.init_temperature)))
        self.curl_w = nn.Parameter(0.01 * torch.rand(c.feature_dim, c.feature_dim)) if c.variant == "curl" else None
        self.value = mlp_head(c.feature_dim, c.hidden) if c.variant == "iql" else None
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.reset()

    def get_optim_params(self):
        learned = [*self.critic.parameters(), *self.actor.parameters()]
        if self.curl_w is not None:
            learned.append(self.curl_w)
        if self.value is not None:
            learned += list(self.value.parameters())
        return [{"params": learned}, {"params": [self.log_temperature], "lr": self.config.temperature_lr}]

    def reset(self):
        self.stopped = False  # an actor never stops early
        self._acting_rng = torch.Generator().manual_seed(self.config.seed)  # the critic's candidates

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Losses on one-step windows (B, 2): images, `action`, `next.reward`, `action_is_pad` (and `next.stop`,
        a terminal with `terminal_at_stop`)."""
        c = self.config
        if self.training:
            self._follow_targets()
        images = to_model_images(batch_images(batch, ("rgb",)))["rgb"]  # (B, 2, 3, H, W)
        obs, nxt = images[:, 0], images[:, 1]
        action = batch["action"][:, 0].float()
        reward = batch["next.reward"].reshape(action.shape[0], -1)[:, 0].float()
        pad = batch["action_is_pad"].bool()
        valid = ~(pad[:, 0] | pad[:, 1])
        continues = torch.ones_like(reward)
        if c.terminal_at_stop and "next.stop" in batch:
            continues = 1.0 - batch["next.stop"].reshape(action.shape[0], -1)[:, 0].float()
        views = [self._shift(obs) for _ in range(c.augmentations)]
        encoded = [self.critic.encoder(view) for view in views]  # the first also serves the actor and CURL
        terms = (self._iql_terms if c.variant == "iql" else self._sac_terms)(
            views, encoded, nxt, action, reward, continues, valid)
        if self.curl_w is not None:
            terms["curl"] = self._contrastive(encoded[0], self._shift(obs))
        weights = {"curl": c.curl_scale}
        loss = sum(weights.get(k, 1.0) * v for k, v in terms.items() if not k.startswith("_"))
        if self.training:
            self.updates += 1
        info = {k.lstrip("_"): float(v.detach()) for k, v in terms.items()}
        info["temperature"] = float(self.log_temperature.exp().detach())
        return loss, info

    def _critic_loss(self, encoded: list[Tensor], action: Tensor, target: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
        """The twin critics' squared error against `target`, averaged over the augmented views, and the mean Q."""
        loss = 0.0
        for view_features in encoded:
            q1, q2 = self.critic.q(view_features, action)
            loss = loss + (((q1 - target) ** 2 + (q2 - target) ** 2)[valid]).mean() / len(encoded)
        return loss, q1.detach().mean()

    def _sac_terms(self, views, encoded, nxt, action, reward, continues, valid) -> dict[str, Tensor]:
        """SAC's critic (targets averaged over `augmentations` shifts of the next frame, DrQ), actor and
        temperature losses."""
        c = self.config
        temperature = self.log_temperature.exp()
        with torch.no_grad():
            targets = []
            for view in (self._shift(nxt) for _ in range(c.augmentations)):
                next_action, next_log_prob = self.actor(self.critic.encoder(view))
                q1, q2 = self.target.q(self.target.encoder(view), next_action)
                targets.append(reward + c.discount * continues * (torch.min(q1, q2) - temperature * next_log_prob))
            target = torch.stack(targets).mean(0)
        critic_loss, q = self._critic_loss(encoded, action, target, valid)
        features = encoded[0].detach()
        policy_action, log_prob = self.actor(features)
        with frozen(self.critic):
            q_pi = torch.min(*self.critic.q(features, policy_action))
        actor_loss = (temperature.detach() * log_prob - q_pi)[valid].mean()
        temperature_loss = (temperature * (-log_prob.detach() + float(ACTION_DIM)))[valid].mean()  # entropy -4
        return {"critic": critic_loss, "actor": actor_loss, "temperature_loss": temperature_loss, "_q": q}

    def _iql_terms(self, views, encoded, nxt, action, reward, continues, valid) -> dict[str, Tensor]:
        """IQL (Kostrikov et al., 2021): the critics regress r + discount V(s'), the value the `expectile` of
        the target critics' Q of the data's actions, and the actor imitates the data's actions weighted by
        exp(`iql_beta` advantage), capped at `iql_max_weight`; no action outside the data is ever scored."""
        c = self.config
        with torch.no_grad():
            next_value = self.value(self.target.encoder(self._shift(nxt)))[:, 0]
            target = reward + c.discount * continues * next_value
            data_q = torch.min(*self.target.q(self.target.encoder(views[0]), action))
        critic_loss, q = self._critic_loss(encoded, action, target, valid)
        features = encoded[0].detach()
        value = self.value(features)[:, 0]
        gap = data_q - value
        value_loss = (torch.where(gap > 0, c.expectile, 1 - c.expectile) * gap ** 2)[valid].mean()
        weight = torch.exp(c.iql_beta * gap.detach()).clamp(max=c.iql_max_weight)
        actor_loss = -(weight * self.actor.log_prob(features, action))[valid].mean()
        return {"critic": critic_loss, "value": value_loss, "actor": actor_loss, "_q": q,
                "_advantage": gap.detach()[valid].mean() if bool(valid.any()) else gap.new_zeros(())}

    def _shift(self, images: Tensor) -> Tensor:
        """A random shift of up to `shift_pad` pixels per image (DrQ's augmentation) in training."""
        if not self.training or self.config.shift_pad == 0:
            return images
        return random_shift(images, self.config.shift_pad)

    def _contrastive(self, query: Tensor, key_view: Tensor) -> Tensor:
        """CURL's InfoNCE between the online encoder's `query` features and the moving-average encoder's keys
        of another shift of the same observations: each query's positive is its own observation's key."""
        with torch.no_grad():
            key = self.target.encoder(key_view)
        logits = query @ self.curl_w @ key.T
        logits = logits - logits.max(dim=1, keepdim=True).values
        return F.cross_entropy(logits, torch.arange(len(logits), device=logits.device))

    def _follow_targets(self) -> None:
        """Move the target networks towards the online ones (encoder by `encoder_tau`, Q by `critic_tau`)."""
        follow(self.target.encoder, self.critic.encoder, self.config.encoder_tau)
        follow(self.target.twin, self.critic.twin, self.config.critic_tau)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The actor's mode (1, 4) for the current observation, its pick moved onto the observed cloth mask
        with `mask_pick`; with `critic_candidates`, the best by Q of it and that many on-cloth candidates."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v.to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        images = to_model_images(batch_images(batch, ("rgb",)))["rgb"][:, 0]
        features = self.critic.encoder(images)
        action, _ = self.actor(features, sample=False)
        mask = observed_mask(batch)
        if c.mask_pick:
            action = onto_mask(action, mask)
        if c.critic_candidates == 0 or mask is None or not bool(mask.any()):
            return action
        candidates = torch.cat([action, mask_candidates(mask.cpu(), c.critic_candidates, c.critic_drag,
                                                        self._acting_rng).to(action)])
        q = torch.min(*self.critic.q(features[:1].expand(len(candidates), -1), candidates))
        return candidates[int(q.argmax())][None]
