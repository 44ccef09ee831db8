"""PlaNetClothPickPolicy: LeRobot's policy API around the world model, planning with ClothMaskPick-MPC."""

from __future__ import annotations

import contextlib

import torch
import torch.nn.functional as F
from torch import Tensor

from lerobot.policies.pretrained import PreTrainedPolicy

from clothflat.data.augment import VIEW_MATRICES, VIEWS, add_noise, quantise, random_symmetry_batch, transform_image
from clothflat.env.coverage import mask_nc
from clothflat.env.rewards import LARGE_ACTION, PENALTY, paper_reward
from clothflat.planning import CEMConfig, cem_plan, on_mask
from clothflat.planning.cem import pixel_centres
from clothflat.policies.planet_clothpick.configuration_planet_clothpick import IMAGE_KEY, PlaNetClothPickConfig
from clothflat.policies.planet_clothpick.rssm import RSSMState
from clothflat.policies.planet_clothpick.world_model import Encoded, LossWeights, WorldModel, to_model_images
from clothflat.policies.pretrained import SafetensorsOnly

MM_PER_M = 1000.0
SIBLINGS = "siblings."  # the prefix of a training batch's sibling-group keys
CHUNK_ROWS = 1024  # candidates per pass through OneStepScorer's layers: (V N, 600) at once falls out of a
# core's cache (one pass over all 8 views of 500 was slower than a view at a time on one core)


def batch_images(batch: dict[str, Tensor], keys: tuple[str, ...]) -> dict[str, Tensor]:
    """LeRobot image features (B, [T,] C, H, W), depth in mm, to (B, T, C, H, W) with depth in metres
    and the mask as one channel in [0, 1]."""
    out = {}
    for key in keys:
        x = batch[IMAGE_KEY.format(key)].float()
        x = x.unsqueeze(1) if x.ndim == 4 else x
        if key == "depth":
            x = x / MM_PER_M
        elif key == "mask":
            x = x[:, :, :1]
        out[key] = x
    return out


def observed_mask(batch: dict[str, Tensor]) -> Tensor | None:
    """The observed cloth mask (H, W) bool of a one-observation batch, or None when it has none."""
    if IMAGE_KEY.format("mask") not in batch:
        return None
    return batch_images(batch, ("mask",))["mask"][0, 0, 0] > 0.5


def edge_band(mask: Tensor, width: int) -> Tensor:
    """The pixels of `mask` (H, W) bool within `width` pixels (Chebyshev) of a pixel off it, the view's
    outside counting as off; the whole mask where that band is empty."""
    off = F.pad((~mask).float()[None, None], (width,) * 4, value=1.0)
    near_off = F.max_pool2d(off, 2 * width + 1, stride=1)[0, 0] > 0
    band = mask & near_off
    return band if bool(band.any()) else mask


def no_op_action(mask: Tensor | None, device) -> Tensor:
    """A pick-and-place (1, 4) that moves nothing: pick and place at the image corner farthest from the
    cloth mask (the top-left corner when there is no mask)."""
    corners = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [-1.0, 1.0], [1.0, 1.0]], device=device) * 0.98
    best = corners[0]
    if mask is not None and bool(mask.any()):
        cloth = pixel_centres(mask).to(device)
        best = corners[torch.cdist(corners, cloth).min(dim=1).values.argmax()]
    return torch.cat([best, best])[None]


def expected_gain(nc_now: Tensor, out: Tensor) -> Tensor:
    """(1 - P(mis-pick)) (NC' - NC now) from NC-head outputs (..., 2) [NC', mis-pick logit]: the NC an action
    is expected to add (a mis-pick moves nothing); `nc_now` broadcasts against out[..., 0]."""
    return (1 - torch.sigmoid(out[..., 1].float())) * (out[..., 0].float().clamp(0, 1) - nc_now.float())


def mlp_weights(head: torch.nn.Sequential, dtype: torch.dtype) -> list[tuple[Tensor, Tensor]]:
    """The (weight, bias) of each linear layer of an `mlp_head` (linear layers with ReLU between them), cast
    to `dtype` but for the last layer's, which stay float32."""
    layers = [m for m in head if isinstance(m, torch.nn.Linear)]
    if len(layers) != sum(1 for m in head if not isinstance(m, torch.nn.ReLU)):
        raise ValueError("mlp_weights reads a head of linear layers and ReLUs only")
    return [(m.weight.to(dtype), m.bias.to(dtype)) for m in layers[:-1]] + [(layers[-1].weight.float(),
                                                                            layers[-1].bias.float())]


def screened(score, first_view, keep: int):
    """`score(actions (N, H, 4)) -> (N,)` given only to the `keep` samples that `first_view` (a cheaper
    score of the same samples) ranks best, -inf to the rest: CEM then picks its elites by `score` among
    those. With `keep` or fewer samples, `score` itself."""
    def screened_score(actions: Tensor) -> Tensor:
        if len(actions) <= keep:
            return score(actions)
        best = torch.topk(first_view(actions).float(), keep).indices
        values = torch.full((len(actions),), -float("inf"), device=actions.device)
        values[best] = score(actions[best]).float()
        return values

    return screened_score


class OneStepScorer:
    """Scores first actions from a batch of V beliefs at once (the views: the batch rows of `state` and
    `encoded`). Everything that does not depend on the action (each belief's share of the first layer, the
    GRU's hidden-state gates) is computed once; `view_heads(actions (V, N, 4))` runs every belief's own
    N actions through the action-dependent layers in one pass and gives the head's raw outputs (V, N, outputs).
    With one belief, `head(actions (N, 1, 4))` gives (N, outputs) and calling it the rewards (N,).

    `dtype` bfloat16 runs those layers' matrix products and activations in bfloat16, their weights cast
    once here, and the head's last layer in float32 (so that the outputs, and the scores, keep float32's
    resolution: a bfloat16 NC has about three digits and makes elites tie)."""

    def __init__(self, model: WorldModel, state: RSSMState, encoded: Encoded, reward_of,
                 dtype: torch.dtype = torch.float32):
        t = model.transition
        weight = t.embed_state_action.weight
        self.model, self.t, self.encoded, self.reward_of, self.dtype = model, t, encoded, reward_of, dtype
        self.h = state.h[:, None].to(dtype)  # (V, 1, deter): broadcasts over each belief's candidates
        self.state_part = F.linear(state.z, weight[:, :t.z_dim], t.embed_state_action.bias)[:, None].to(dtype)
        self.hidden_gates = F.linear(state.h, t.rnn.weight_hh, t.rnn.bias_hh)[:, None].to(dtype)
        cast = (lambda x: x) if dtype == torch.float32 else (lambda x: x.to(dtype))
        self.action_weight = cast(weight[:, t.z_dim:])
        self.input_gates = (cast(t.rnn.weight_ih), cast(t.rnn.bias_ih))
        self.embed_prior = (cast(t.embed_prior.weight), cast(t.embed_prior.bias))
        self.prior_mean = (cast(t.prior_out.weight[:t.stoch]), cast(t.prior_out.bias[:t.stoch]))
        self.head_layers = None if dtype == torch.float32 else mlp_weights(model.head, dtype)

    def view_heads(self, actions: Tensor) -> Tensor:
        """The head's raw outputs (V, N, outputs) after actions (V, N, 4), row v taken from belief v: whole
        views at a time, about CHUNK_ROWS candidates in each pass."""
        per = max(1, CHUNK_ROWS // max(actions.shape[1], 1))
        return torch.cat([self._heads(actions[v:v + per], slice(v, v + per)) for v in range(0, len(actions), per)])

    def _heads(self, actions: Tensor, views: slice) -> Tensor:
        """`view_heads` of the beliefs `views` and their actions."""
        t = self.t
        encoded = Encoded(self.encoded.embed[views], [m[views] for m in self.encoded.maps])
        a = self.model.action_input(actions, encoded).to(self.dtype)
        x = F.relu(self.state_part[views] + F.linear(a, self.action_weight))
        gi = F.linear(x, *self.input_gates)
        i_r, i_z, i_n = gi.chunk(3, -1)
        h_r, h_z, h_n = self.hidden_gates[views].chunk(3, -1)
        r = torch.sigmoid(i_r + h_r)
        z = torch.sigmoid(i_z + h_z)
        h = (1 - z) * torch.tanh(i_n + r * h_n) + z * self.h[views]
        if t.latent == "categorical":  # the prior's mode
            return self._head(t.prior(h.float(), sample=False).features())
        mean = F.linear(F.relu(F.linear(h, *self.embed_prior)), *self.prior_mean)
        return self._head(torch.cat([h, mean], -1))

    def _head(self, features: Tensor) -> Tensor:
        """The model's head on features: as it is in float32, else on the weights cast to `dtype` with the
        last layer in float32."""
        if self.head_layers is None:
            return self.model.head(features)
        *hidden, last = self.head_layers
        y = features.to(self.dtype)
        for weight, bias in hidden:
            y = F.relu(F.linear(y, weight, bias))
        return F.linear(y.float(), *last)

    def view_rewards(self, actions: Tensor) -> Tensor:
        """`reward_of` the head's outputs after actions (V, N, 4) -> (V, N)."""
        return self.reward_of(self.view_heads(actions), actions)

    def head(self, actions: Tensor) -> Tensor:
        return self.view_heads(actions[:, 0][None])[0]

    def __call__(self, actions: Tensor) -> Tensor:
        return self.view_rewards(actions[:, 0][None])[0]


class PlaNetClothPickPolicy(SafetensorsOnly, PreTrainedPolicy):
    """The RSSM world model; `forward` returns its training loss, `select_action` plans with CEM."""

    config_class = PlaNetClothPickConfig
    name = "planet_clothpick"

    def __init__(self, config: PlaNetClothPickConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = config
        c = config
        self.model = WorldModel(c.input_keys, c.output_keys, c.deter, c.stoch, c.hidden, c.embedding, c.cnn_depth,
                                c.min_std, head=c.head, action_local=c.action_local, action_fourier=c.action_fourier,
                                latent=c.latent, classes=c.classes, head_layers=c.head_layers,
                                pick_map=c.pick_map_scale > 0)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.reset()

    # --- LeRobot API ----------------------------------------------------------------------------
    def get_optim_params(self):
        return self.model.parameters()

    def reset(self):
        """Forget the belief and restart the planner's random stream (same seed, same actions)."""
        self._belief: RSSMState | None = None
        self._last_input: Tensor | None = None  # the transition's input of the last action
        self.stopped = False  # whether the last select_action was the stop rule's
        self._planner_rng = torch.Generator().manual_seed(self.config.seed)
        self.last_plan_trace: list = []

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """Loss on windows of frames: images, `action`, `next.reward`, `observation.nc`, `*_is_pad`."""
        terms, _, _ = self.world_model_terms(batch)
        if self.training:
            self.updates += 1
        return terms["loss"], {k: float(v.detach()) for k, v in terms.items() if k != "loss"}

    def world_model_terms(self, batch: dict[str, Tensor]) -> tuple[dict[str, Tensor], RSSMState, Tensor]:
        """The world model's loss terms on a training batch, its posterior states (B, T, ...) and the
        valid (unpadded) frames (B, T)."""
        c = self.config
        keys = tuple(dict.fromkeys(c.input_keys + c.output_keys))
        images = batch_images(batch, keys)
        action = batch["action"].float()
        action = action.unsqueeze(1) if action.ndim == 2 else action
        reward = batch["next.reward"].float().reshape(action.shape[:2])
        nc = batch["observation.nc"].float().reshape(action.shape[:2])
        valid = torch.ones(action.shape[:2], dtype=torch.bool, device=action.device)
        for key in ["action", *(IMAGE_KEY.format(k) for k in keys)]:
            pad = batch.get(f"{key}_is_pad")
            if pad is not None:
                valid &= ~pad.bool().reshape(valid.shape)
        model_images, action = self._augmented(images, action)
        mispick = torch.zeros_like(valid)
        mispick[:, :-1] = nc[:, 1:] == nc[:, :-1]  # a mis-pick moves nothing: NC is bit-identical
        warm = min(1.0, float(self.updates) / max(c.overshooting_warmup, 1))
        weights = LossWeights(c.observation_scale, c.reward_scale, c.kl_scale, c.kl_balance, c.free_nats,
                              c.overshooting_distance, c.overshooting_kl_scale * warm, c.prior_reward_scale,
                              c.pick_map_scale)
        terms, post = self.model.loss(model_images, action, reward, nc, mispick, valid, weights)
        if SIBLINGS + "action" in batch:
            sibling = self._sibling_terms({k[len(SIBLINGS):]: v for k, v in batch.items() if k.startswith(SIBLINGS)})
            terms.update(sibling)
            terms["loss"] = terms["loss"] + c.prior_reward_scale * sibling["sibling_nc"] \
                + c.ranking_scale * sibling["ranking"]
            if "sibling_pick_map" in sibling:
                terms["loss"] = terms["loss"] + c.pick_map_scale * sibling["sibling_pick_map"]
        return terms, post, valid

    def _augmented(self, images: dict[str, Tensor], action: Tensor) -> tuple[dict[str, Tensor], Tensor]:
        """Training augmentation (a random symmetry per sample, RGB quantisation, observation noise) and
        the model's image scale; outside training only the scale."""
        c = self.config
        if self.training and c.augment:
            images, action = random_symmetry_batch(images, action)
            if "rgb" in images and c.bit_depth < 8:
                images["rgb"] = quantise(images["rgb"], c.bit_depth)
        model_images = to_model_images(images)
        if self.training and c.observation_noise:
            model_images = {k: add_noise(v, c.observation_noise) for k, v in model_images.items()}
        return model_images, action

    def _sibling_terms(self, batch: dict[str, Tensor]) -> dict[str, Tensor]:
        """Losses on sibling groups (`siblings.*` keys of a training batch: root images (G, 1, C, H, W),
        `action` (G, K, 4), `observation.nc` and `next.mispick` (G, K) of the outcomes, `root_nc` (G,))."""
        c = self.config
        if c.head != "nc":
            raise ValueError(f"sibling groups train the NC head: planet_clothpick head={c.head!r} cannot use them")
        images = batch_images(batch, c.input_keys)
        action = batch["action"].float()
        model_images, action = self._augmented(images, action)  # one symmetry per group: root and candidates
        return self.model.sibling_loss(model_images, action, batch["observation.nc"].float(),
                                       batch["next.mispick"].bool(), batch["root_nc"].float(), c.ranking_loss)

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """Plan one pick-and-place (1, 4) for the current observation. With the stop rule on and nothing
        worth doing, `stopped` is set and the action is a no-op: a pick off the cloth, which moves nothing."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v.to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        seen = observed_mask(batch)
        if seen is None and c.stop_gain is not None and c.stop_mask_scale is not None:
            raise ValueError(f"planet_clothpick stop_mask_scale={c.stop_mask_scale} reads the cloth mask: the "
                             f"observation has no {IMAGE_KEY.format('mask')}")
        encoded = self.encode_observation(batch, c.views)
        state = self.posterior(encoded, filtered=c.belief == "filter")  # one belief per view
        mask = self._plan_mask(seen, state.row(0))
        cem = CEMConfig(c.population, c.iterations, c.elite_fraction, c.horizon, returns=c.planner_returns,
                        mask_pick=mask is not None, stop_std=c.planner_stop_std)
        # bf16 at horizon 1: OneStepScorer's own casts (view_scorer); at longer horizons autocast
        autocast = torch.autocast(device.type, dtype=torch.bfloat16) if c.planner_dtype == "bf16" and c.horizon > 1 \
            else contextlib.nullcontext()
        self.last_plan_trace = []
        later = self._later_masks(state.row(0)) if c.horizon > 1 and "mask" in self.model.decoders and mask is not None \
            else None
        with autocast:
            plan = cem_plan(self.view_scorer(state, encoded), cem, mask, self._planner_rng, device,
                            self.last_plan_trace, later, self.seeded_start(encoded.row(0), mask))
        action = plan[:1].float()
        self.stopped = c.stop_gain is not None and self.should_stop(state, encoded, action, seen)
        if self.stopped:
            action = no_op_action(seen, device)
        self._belief = state
        self._last_input = self.model.action_input(self.in_views(action), encoded).flatten(0, 1)
        return action

    # --- planning helpers -----------------------------------------------------------------------
    def seeded_start(self, encoded: Encoded, mask: Tensor | None) -> tuple[Tensor, Tensor] | None:
        """CEM's initial (mean, std) from the dense pick map: the pick at the best cell on the mask (any
        cell without one) with std `pick_seed_std`, the rest as usual; None without a pick map or a seed std."""
        if self.model.pick_head is None or self.config.pick_seed_std is None:
            return None
        c = self.config
        cells, gains = self.model.pick_gain_cells(encoded)
        if mask is not None:
            on = on_mask(cells, mask.to(cells.device))
            gains = torch.where(on, gains, torch.full_like(gains, -float("inf"))) if bool(on.any()) else gains
        mean = torch.zeros(c.horizon, 4, device=cells.device)
        std = torch.full((c.horizon, 4), CEMConfig.init_std, device=cells.device)
        mean[0, :2] = cells[int(torch.argmax(gains))]
        std[0, :2] = c.pick_seed_std
        return mean, std

    def encode_observation(self, batch: dict[str, Tensor], views: int = 1) -> Encoded:
        """The model's encoding (B = T = 1) of one observation batch; with `views` > 1 that of the observation
        under each of the first `views` symmetries (B = views, the identity first)."""
        images = batch_images(batch, self.config.input_keys)
        if views > 1:
            images = {k: torch.cat([transform_image(v, *view) for view in VIEWS[:views]]) for k, v in images.items()}
        return self.model.encode(to_model_images(images))

    def in_views(self, actions: Tensor) -> Tensor:
        """Actions (N, ..., 4) carried into each of the config's views -> (views, N, ..., 4)."""
        views = self.config.views  # one product for all views, exact (the matrices' entries are 0 and ±1)
        maps = VIEW_MATRICES[:views].to(actions).permute(1, 0, 2).reshape(4, views * 4)
        return (actions.reshape(-1, 4) @ maps).view(*actions.shape[:-1], views, 4).movedim(-2, 0).contiguous()

    def posterior(self, encoded: Encoded, filtered: bool = False) -> RSSMState:
        """The posterior state of an encoded observation: from a zero belief, or, with `filtered`, from the
        previous belief and action when there is one."""
        embed = encoded.embed[:, 0]
        t = self.model.transition
        if filtered and self._belief is not None:
            h = t.step_belief(self._belief.h, self._belief.z, self._last_input.to(embed.device))
        else:
            h, _ = t.initial(embed.shape[0], embed.device)
        return t.posterior(h, embed, sample=False)

    def should_stop(self, state: RSSMState, encoded: Encoded, action: Tensor, mask: Tensor | None = None) -> bool:
        """The stop rule: the current NC is at least `stop_nc` and the planned action's expected gain,
        (1 - P(mis-pick)) (NC' - NC now), is below `stop_gain` (both the mean over the views of `state` and
        `encoded`, one per batch row). The current NC is the head's prediction or, with `stop_mask_scale`,
        the larger of that and the NC read off the observed cloth `mask` (H, W)."""
        c = self.config
        nc_now = self.model.head(state.features())[:, 0].float()  # (views,)
        estimate = float(nc_now.mean())
        if c.stop_mask_scale is not None and mask is not None:
            estimate = max(estimate, mask_nc(mask, c.stop_mask_scale))
        if estimate < c.stop_nc:
            return False
        gains = expected_gain(nc_now[:, None], self.view_heads(state, encoded, action[:, None].float()))
        return float(gains.mean()) < c.stop_gain

    def view_heads(self, state: RSSMState, encoded: Encoded, actions: Tensor) -> Tensor:
        """The head's raw outputs after each first action (N, 1, 4) carried into each view (the batch rows of
        `state` and `encoded`) -> (views, N, outputs)."""
        return OneStepScorer(self.model, state, encoded, None).view_heads(self.in_views(actions[:, 0])).float()

    def view_scorer(self, state: RSSMState, encoded: Encoded):
        """score(actions (N, H, 4)) -> (N,): the mean over the views (batch rows of `state` and `encoded`)
        of the predicted return with the actions carried into each view, less `view_pessimism` times their
        std. At horizon 1 all views are scored in one pass (`OneStepScorer`, in `planner_dtype`), otherwise
        one after another. With `view_screen` M, only the M samples that the first view ranks best get that
        score (`screened`)."""
        views, screen = self.config.views, self.config.view_screen
        if self.config.horizon == 1:
            dtype = torch.bfloat16 if self.config.planner_dtype == "bf16" else torch.float32
            one_pass = OneStepScorer(self.model, state, encoded, self._reward_function(state), dtype)
            if views == 1:
                return one_pass
            first_view = OneStepScorer(self.model, state.row(0), encoded.row(0),
                                       self._reward_function(state.row(0)), dtype) if screen else None

            def view_values(actions: Tensor) -> Tensor:
                return one_pass.view_rewards(self.in_views(actions[:, 0]))
        else:
            scorers = [self.scorer(state.row(g), encoded.row(g)) for g in range(views)]
            if views == 1:
                return scorers[0]
            first_view = scorers[0]

            def view_values(actions: Tensor) -> Tensor:
                return torch.stack([f(a) for f, a in zip(scorers, self.in_views(actions))])

        def score(actions: Tensor) -> Tensor:
            values = view_values(actions)
            return values.mean(0) - self.config.view_pessimism * values.std(0, unbiased=False)

        return screened(score, first_view, screen) if screen else score

    def scorer(self, state: RSSMState, encoded: Encoded):
        """score(actions (N, H, 4)) -> predicted return (N,) from the belief `state` (batch 1) of the
        observation `encoded`."""
        reward_of = self._reward_function(state)
        if self.config.horizon == 1:
            return OneStepScorer(self.model, state, encoded, reward_of)

        def score(actions: Tensor) -> Tensor:
            n = actions.shape[0]
            inputs = self.model.action_input(actions)  # horizon > 1 has no action-local features (config)
            rolled = self.model.transition.imagine(state.h.expand(n, -1), state.z.expand(n, -1), inputs, sample=False)
            out = self.model.head(rolled.features())
            return sum(reward_of(out[None, :, k], actions[None, :, k])[0] for k in range(actions.shape[1]))

        return score

    def _reward_function(self, state: RSSMState):
        """head outputs (V, N, 1 or 2) and actions (V, N, 4) -> rewards (V, N), row v from belief v of `state`
        (V rows; (N, ...) inputs give (1, N) with one belief)."""
        if self.config.head == "reward":
            return lambda out, action: out[..., 0]
        nc_now = self.model.head(state.features())[:, :1]  # (V, 1)
        if self.config.planner_objective == "gain":
            cost = self.config.large_move_cost * (nc_now.float() >= self.config.large_move_nc).float()

            def gain(out: Tensor, action: Tensor) -> Tensor:
                return expected_gain(nc_now, out) - cost * (action.float().abs().amax(-1) > LARGE_ACTION).float()

            return gain

        def reward(out: Tensor, action: Tensor) -> Tensor:
            p_mispick = torch.sigmoid(out[..., 1].float())
            moved = paper_reward(nc_now.float(), out[..., 0].float().clamp(0, 1), action.float())
            return p_mispick * PENALTY + (1 - p_mispick) * moved

        return reward

    def _later_masks(self, state: RSSMState):
        """Masks of plan steps 2..H, decoded from the prior rolled along a plan's actions (all but the last)."""
        def masks(plan: Tensor) -> list[Tensor]:
            inputs = self.model.action_input(plan[None, :-1].float())
            rolled = self.model.transition.imagine(state.h, state.z, inputs, sample=False)
            decoded = self.model.decode(rolled)["mask"]  # (1, H-1, 1, H_img, W_img), model scale
            steps = [decoded[0, k, 0] > 0.0 for k in range(decoded.shape[1])]
            return [m if m.any() else torch.ones_like(m) for m in steps]  # an empty decoded mask restricts nothing

        return masks

    def _plan_mask(self, seen: Tensor | None, state: RSSMState) -> Tensor | None:
        """The mask CEM's picks are restricted to (`mask_source`): `seen`, the observed one, or the model's."""
        source = self.config.mask_source
        if source == "none":
            return None
        if source == "env":
            mask = seen
        else:
            mask = self.model.decoders["mask"](state.features())[0, 0] > 0.0  # model scale: mask - 0.5
        return edge_band(mask, self.config.pick_edge) if mask is not None and self.config.pick_edge else mask
