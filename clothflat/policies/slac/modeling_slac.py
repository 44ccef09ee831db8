"""SLACPolicy: SLAC's two-level latent model (z1, z2) trained by its ELBO, with SAC on the filtered latents
(detached from the model); it acts with the actor or plans one step with ClothMaskPick-MPC on the model."""

from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor, nn

from clothflat.planning import CEMConfig, cem_plan, onto_mask
from clothflat.policies.gradients import frozen
from clothflat.policies.pixel_sac.modeling_pixel_sac import ACTION_DIM, TanhGaussianActor, TwinQ, follow
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images, observed_mask
from clothflat.policies.planet_clothpick.rssm import ConvDecoder, ConvEncoder, mlp_head
from clothflat.policies.planet_clothpick.world_model import to_model_images
from clothflat.policies.pretrained import SafetensorsOnly
from clothflat.policies.slac.configuration_slac import SLACConfig


class Gaussian(nn.Module):
    """A diagonal Gaussian over `out` dimensions, its mean and std computed from the input by an MLP."""

    def __init__(self, inputs: int, out: int, hidden: int, min_std: float = 1e-3):
        super().__init__()
        self.net = mlp_head(inputs, hidden, 2 * out)
        self.min_std = min_std

    def forward(self, *inputs: Tensor) -> tuple[Tensor, Tensor]:
        mean, raw = self.net(torch.cat(inputs, dim=-1)).chunk(2, dim=-1)
        return mean, F.softplus(raw) + self.min_std


def draw(mean: Tensor, std: Tensor, sample: bool) -> Tensor:
    """A reparameterised sample, or the mean."""
    return mean + std * torch.randn_like(std) if sample else mean


def gaussian_kl(q: tuple[Tensor, Tensor], p: tuple[Tensor, Tensor]) -> Tensor:
    """KL(q || p) of diagonal Gaussians, summed over the last dimension."""
    (qm, qs), (pm, ps) = q, p
    return (torch.log(ps / qs) + (qs ** 2 + (qm - pm) ** 2) / (2 * ps ** 2) - 0.5).sum(-1)


class SLACModel(nn.Module):
    """p(z1_1) = N(0, I), p(z2_1 | z1_1), p(z1' | z2, a), p(z2' | z1', z2, a), q(z1_1 | x_1),
    q(z1' | x', z2, a) (z2's posterior is its prior), p(x | z1, z2), r(z, a, z')."""

    def __init__(self, c: SLACConfig):
        super().__init__()
        self.encoder = ConvEncoder(3, c.cnn_depth, c.embedding)
        self.decoder = ConvDecoder(c.z1 + c.z2, 3, c.cnn_depth, c.embedding)
        self.z2_first = Gaussian(c.z1, c.z2, c.hidden)
        self.z1_prior = Gaussian(c.z2 + ACTION_DIM, c.z1, c.hidden)
        self.z2_next = Gaussian(c.z1 + c.z2 + ACTION_DIM, c.z2, c.hidden)
        self.z1_first_post = Gaussian(c.embedding, c.z1, c.hidden)
        self.z1_post = Gaussian(c.embedding + c.z2 + ACTION_DIM, c.z1, c.hidden)
        self.reward = mlp_head(2 * (c.z1 + c.z2) + ACTION_DIM, c.hidden)

    def first(self, embed: Tensor, sample: bool) -> tuple[Tensor, Tensor, Tensor]:
        """The first step's latents (z1, z2) and the KL of z1's posterior to N(0, I)."""
        q = self.z1_first_post(embed)
        z1 = draw(*q, sample)
        z2 = draw(*self.z2_first(z1), sample)
        return z1, z2, gaussian_kl(q, (torch.zeros_like(q[0]), torch.ones_like(q[1])))

    def step(self, embed: Tensor, z2: Tensor, action: Tensor, sample: bool) -> tuple[Tensor, Tensor, Tensor]:
        """The next latents after `action` given the next observation's embedding, and z1's KL."""
        q = self.z1_post(embed, z2, action)
        z1 = draw(*q, sample)
        kl = gaussian_kl(q, self.z1_prior(z2, action))
        return z1, draw(*self.z2_next(z1, z2, action), sample), kl

    def predict(self, z1: Tensor, z2: Tensor, action: Tensor) -> Tensor:
        """The prior's mean next latent (z1', z2') concatenated, after `action` from (z1, z2)."""
        z1_next = self.z1_prior(z2, action)[0]
        return torch.cat([z1_next, self.z2_next(z1_next, z2, action)[0]], dim=-1)

    def loss(self, images: Tensor, actions: Tensor, rewards: Tensor, valid: Tensor
             ) -> tuple[dict[str, Tensor], Tensor, Tensor]:
        """ELBO terms on windows: images (B, T, 3, H, W) at model scale, actions, rewards and valid (B, T)
        (reward t belongs to t -> t+1); also the posterior latents (B, T, z1 + z2) and the valid steps."""
        batch, steps = images.shape[:2]
        embeds = self.encoder(images.flatten(0, 1)).view(batch, steps, -1)
        z1, z2, kl = self.first(embeds[:, 0], sample=True)
        latents, kls = [torch.cat([z1, z2], -1)], [kl]
        for t in range(1, steps):
            z1, z2, kl = self.step(embeds[:, t], z2, actions[:, t - 1], sample=True)
            latents.append(torch.cat([z1, z2], -1))
            kls.append(kl)
        z = torch.stack(latents, dim=1)
        recon = self.decoder(z.flatten(0, 1)).view_as(images)
        step = valid[:, 1:] & valid[:, :-1]
        predicted = self.reward(torch.cat([z[:, :-1], actions[:, :-1], z[:, 1:]], -1))[..., 0]
        terms = {"observation": ((recon - images) ** 2).sum(dim=(-3, -2, -1))[valid].mean(),
                 "kl": torch.stack(kls, dim=1)[valid].mean(),
                 "reward": ((predicted - rewards[:, :-1]) ** 2)[step].mean()}
        return terms, z, step


class SLACPolicy(SafetensorsOnly, PreTrainedPolicy):
    """SLAC's latent model and SAC on its latents."""

    config_class = SLACConfig
    name = "slac"

    def __init__(self, config: SLACConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = c = config
        self.model = SLACModel(c)
        latent = c.z1 + c.z2
        self.critic = TwinQ(latent, c.sac_hidden)
        self.target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor = TanhGaussianActor(latent, c.sac_hidden)
        self.log_temperature = nn.Parameter(torch.tensor(math.log(c.init_temperature)))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.reset()

    def get_optim_params(self):
        c = self.config
        sac = [*self.critic.parameters(), *self.actor.parameters()]
        return [{"params": list(self.model.parameters())}, {"params": sac, "lr": c.sac_lr},
                {"params": [self.log_temperature], "lr": c.temperature_lr}]

    def reset(self):
        """Forget the filtered belief and restart the planner's random stream."""
        self._belief: tuple[Tensor, Tensor] | None = None
        self._last_action: Tensor | None = None
        self.stopped = False
        self._planner_rng = torch.Generator().manual_seed(self.config.seed)

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """The ELBO terms plus SAC's critic, actor and temperature losses on the detached latents."""
        c = self.config
        if self.training:
            follow(self.target, self.critic, c.critic_tau)
        images = to_model_images(batch_images(batch, ("rgb",)))["rgb"]
        actions = batch["action"].float()
        rewards = batch["next.reward"].float().reshape(actions.shape[:2])
        valid = ~batch["action_is_pad"].bool().reshape(actions.shape[:2])
        terms, z, step = self.model.loss(images, actions, rewards, valid)
        z, z_next = z[:, :-1][step].detach(), z[:, 1:][step].detach()
        action, reward = actions[:, :-1][step], rewards[:, :-1][step]
        continues = torch.ones_like(reward)
        if c.terminal_at_stop and "next.stop" in batch:
            continues = 1.0 - batch["next.stop"].float().reshape(actions.shape[:2])[:, :-1][step]
        temperature = self.log_temperature.exp()
        with torch.no_grad():
            next_action, next_log_prob = self.actor(z_next)
            target = reward + c.discount * continues * (torch.min(*self.target(z_next, next_action))
                                                        - temperature * next_log_prob)
        q1, q2 = self.critic(z, action)
        terms["critic"] = ((q1 - target) ** 2 + (q2 - target) ** 2).mean()
        policy_action, log_prob = self.actor(z)
        with frozen(self.critic):
            terms["actor"] = (temperature.detach() * log_prob - torch.min(*self.critic(z, policy_action))).mean()
        terms["temperature_loss"] = (temperature * (-log_prob.detach() + float(ACTION_DIM))).mean()
        loss = (terms["observation"] + c.kl_scale * terms["kl"] + c.reward_scale * terms["reward"]
                + terms["critic"] + terms["actor"] + terms["temperature_loss"])
        if self.training:
            self.updates += 1
        info = {k: float(v.detach()) for k, v in terms.items()}
        info.update(temperature=float(temperature.detach()), q=float(q1.detach().mean()))
        return loss, info

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """One action (1, 4): the actor's mode on the filtered latent, or a ClothMaskPick-MPC plan."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v.to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        images = to_model_images(batch_images(batch, ("rgb",)))["rgb"][:, 0]
        embed = self.model.encoder(images)
        if self._belief is None:
            z1, z2, _ = self.model.first(embed, sample=False)
        else:
            z1, z2, _ = self.model.step(embed, self._belief[1], self._last_action, sample=False)
        self._belief = (z1, z2)
        if c.controller == "actor":
            action = self.actor(torch.cat([z1, z2], -1), sample=False)[0]
            if c.mask_pick:
                action = onto_mask(action, observed_mask(batch))
        else:
            action = cem_plan(self._scorer(z1, z2), CEMConfig(c.population, c.iterations, c.elite_fraction),
                              observed_mask(batch), self._planner_rng, device)[:1]
        self._last_action = action
        return action

    def _scorer(self, z1: Tensor, z2: Tensor):
        """score(actions (N, 1, 4)) -> the reward model's value of each action from the latent (z1, z2)."""
        def score(actions: Tensor) -> Tensor:
            n = actions.shape[0]
            a = actions[:, 0]
            z1n, z2n = z1.expand(n, -1), z2.expand(n, -1)
            now = torch.cat([z1n, z2n], -1)
            return self.model.reward(torch.cat([now, a, self.model.predict(z1n, z2n, a)], -1))[:, 0]

        return score
