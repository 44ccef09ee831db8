"""DreamerPolicy: PlaNet-ClothPick's world model with an actor and a value learned in imagination; it acts
with the actor or, with `controller="cem"`, plans with ClothMaskPick-MPC on the same world model."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn

from clothflat.env.rewards import PENALTY, paper_reward
from clothflat.planning import onto_mask
from clothflat.policies.dreamer.configuration_dreamer import DreamerConfig
from clothflat.policies.gradients import frozen
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import PlaNetClothPickPolicy, observed_mask
from clothflat.policies.planet_clothpick.rssm import RSSMState, mlp_head

ACTION_DIM = 4


class Actor(nn.Module):
    """A tanh-squashed Gaussian over actions from latent features (Dreamer's parameterisation: the mean
    soft-clipped to ±`mean_scale`, the std softplus-shaped to start near `init_std`)."""

    def __init__(self, features: int, hidden: int, layers: int, init_std: float = 5.0, min_std: float = 1e-4,
                 mean_scale: float = 5.0):
        super().__init__()
        self.net = mlp_head(features, hidden, 2 * ACTION_DIM, layers)
        self.raw_init_std = float(torch.log(torch.expm1(torch.tensor(init_std))))
        self.min_std, self.mean_scale = min_std, mean_scale

    def forward(self, features: Tensor, sample: bool) -> Tensor:
        """Actions (..., 4) in [-1, 1]: a reparameterised sample, or the squashed mean (the mode used to act)."""
        mean, std = self.net(features).chunk(2, dim=-1)
        mean = self.mean_scale * torch.tanh(mean / self.mean_scale)
        if not sample:
            return torch.tanh(mean)
        std = F.softplus(std + self.raw_init_std) + self.min_std
        return torch.tanh(mean + std * torch.randn_like(mean))


def lambda_returns(rewards: Tensor, values: Tensor, discount: float, lam: float) -> Tensor:
    """TD(λ) returns (B, H) of imagined rewards (B, H) with values (B, H + 1), bootstrapped by the last value."""
    last = values[:, -1]
    out = []
    for t in reversed(range(rewards.shape[1])):
        last = rewards[:, t] + discount * ((1 - lam) * values[:, t + 1] + lam * last)
        out.append(last)
    return torch.stack(out[::-1], dim=1)


class DreamerPolicy(PlaNetClothPickPolicy):
    """planet_clothpick's world model and losses, plus Dreamer's actor and value."""

    config_class = DreamerConfig
    name = "dreamer"

    def __init__(self, config: DreamerConfig, dataset_stats=None, **kwargs):
        super().__init__(config, dataset_stats, **kwargs)
        features = config.deter + self.model.transition.z_dim
        self.actor = Actor(features, config.actor_hidden, config.actor_layers)
        self.value = mlp_head(features, config.value_hidden, 1, config.value_layers)

    def get_optim_params(self):
        c = self.config
        return [{"params": list(self.model.parameters())},
                {"params": list(self.actor.parameters()), "lr": c.actor_lr},
                {"params": list(self.value.parameters()), "lr": c.value_lr}]

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """World-model loss plus the actor's and the value's losses on rollouts imagined from every valid
        posterior state of the batch."""
        terms, post, valid = self.world_model_terms(batch)
        start = RSSMState(*(x[valid].detach() for x in (post.h, post.z, post.mean, post.std)))
        c = self.config
        with frozen(self.model, self.value):
            features, actions = self.imagine(start)
            returns = lambda_returns(self.imagined_rewards(features, actions), self.value(features)[..., 0],
                                     c.discount, c.return_lambda)
            weights = c.discount ** torch.arange(returns.shape[1], device=returns.device, dtype=returns.dtype)
            terms["actor"] = -(weights * returns).mean()
        terms["value"] = 0.5 * ((self.value(features[:, :-1].detach())[..., 0] - returns.detach()) ** 2).mean()
        terms["imagined_return"] = returns[:, 0].detach().mean()
        terms["loss"] = terms["loss"] + terms["actor"] + terms["value"]
        if self.training:
            self.updates += 1
        return terms["loss"], {k: float(v.detach()) for k, v in terms.items() if k != "loss"}

    def imagine(self, start: RSSMState) -> tuple[Tensor, Tensor]:
        """Roll the prior `imagination_horizon` steps from `start` (N, ...) under the actor's sampled actions:
        features (N, H + 1, F) (index 0 is the start) and actions (N, H, 4)."""
        t = self.model.transition
        h, z = start.h, start.z
        features, actions = [start.features()], []
        for _ in range(self.config.imagination_horizon):
            action = self.actor(features[-1], sample=True)
            h = t.step_belief(h, z, self.model.action_input(action))
            state = t.prior(h, sample=True)
            z = state.z
            features.append(state.features())
            actions.append(action)
        return torch.stack(features, dim=1), torch.stack(actions, dim=1)

    def imagined_rewards(self, features: Tensor, actions: Tensor) -> Tensor:
        """Rewards (N, H) of imagined transitions: the reward head's, or with head nc the paper's rule on
        the predicted NC before and after, weighted by the predicted mis-pick probability."""
        out = self.model.head(features)
        if self.config.head == "reward":
            return out[:, 1:, 0]
        p_mispick = torch.sigmoid(out[:, 1:, 1])
        moved = paper_reward(out[:, :-1, 0].clamp(0, 1), out[:, 1:, 0].clamp(0, 1), actions)
        return p_mispick * PENALTY + (1 - p_mispick) * moved

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The actor's mode (1, 4) for the current observation (projected onto the observed mask with
        `mask_pick`), or with controller "cem" a ClothMaskPick-MPC plan."""
        if self.config.controller == "cem":
            return super().select_action(batch, **kwargs)
        device = next(self.parameters()).device
        batch = {k: v.to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        encoded = self.encode_observation(batch)
        state = self.posterior(encoded, filtered=self.config.belief == "filter")
        action = self.actor(state.features(), sample=False)
        if self.config.mask_pick:
            action = onto_mask(action, observed_mask(batch))
        self.stopped = False
        self._belief = state
        self._last_input = self.model.action_input(action, encoded)
        return action
