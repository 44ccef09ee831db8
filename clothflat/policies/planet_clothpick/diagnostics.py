"""Model diagnostics on held-out episodes: can the model rank actions at all?

Reports the posterior and one-step prior reconstruction error per decoded key, and, for the one-step
prediction the planner uses (posterior of frame t from a reset or a filtered belief, as the policy's
`belief` says, and the prior after a_t), the error of the
predicted coverage change against the no-change predictor and the sign accuracy of that change on
steps the paper's reward does not penalise or reward with a constant.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from clothflat.data.cache import build_cache, to_lerobot_batch
from clothflat.jsonfiles import read_json
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images
from clothflat.policies.planet_clothpick.world_model import to_model_images


def held_out_episodes(root: Path, split: str) -> np.ndarray | None:
    info = read_json(root / "meta" / "info.json")
    span = info.get("splits", {}).get(split)
    if span is None:
        return None
    lo, hi = (int(x) for x in span.split(":"))
    return np.arange(lo, hi)


@torch.no_grad()
def diagnose(policy, root: str | Path, split: str = "test", max_episodes: int = 100) -> dict:
    """The diagnostic figures for `policy` (a PlaNetClothPickPolicy) on the dataset's `split`."""
    root = Path(root)
    cache = build_cache(root, progress=False)
    episodes = held_out_episodes(root, split)
    if episodes is None:
        raise ValueError(f"{root} has no {split!r} split")
    episodes = episodes[:max_episodes]
    model = policy.model.eval()
    keys = tuple(dict.fromkeys(model.inputs + model.outputs))
    length = int(cache.episode_length[episodes].max())
    batch = to_lerobot_batch(cache.gather(episodes, cache.episode_start[episodes], length), keys)
    images = to_model_images(batch_images(batch, keys))
    valid = ~batch["action_is_pad"]
    actions, nc, reward = batch["action"], batch["observation.nc"], batch["next.reward"]
    encoded = model.encode(images)
    action_inputs = model.action_input(actions, encoded)
    post, prior = model.transition.observe(encoded.embed, action_inputs, sample=False)
    out: dict = {"episodes": int(len(episodes)), "split": split, "belief": policy.config.belief}
    post_images, prior_images = model.decode(post), model.decode(prior)
    for key in model.outputs:
        err_post = ((post_images[key] - images[key]) ** 2).mean(dim=(-3, -2, -1))
        err_prior = ((prior_images[key] - images[key]) ** 2).mean(dim=(-3, -2, -1))
        out[f"{key}_posterior_mse"] = float(err_post[valid].mean())
        out[f"{key}_prior_mse"] = float(err_prior[:, 1:][valid[:, 1:]].mean())
    # the planner's one-step prediction: features of the posterior of frame t and of the prior after a_t
    if policy.config.belief == "filter":  # the belief carried along the episode, as observe() does
        now = post.features().flatten(0, 1)
        nxt = prior.features().roll(-1, dims=1).flatten(0, 1)  # prior of t+1 at index t (the last is never a step)
    else:  # reset: each frame encoded from a zero belief
        flat = encoded.embed.flatten(0, 1)
        h0, _ = model.transition.initial(len(flat), flat.device)
        state = model.transition.posterior(h0, flat, sample=False)
        now = state.features()
        nxt = model.transition.prior(model.transition.step_belief(state.h, state.z, action_inputs.flatten(0, 1)),
                                     sample=False).features()
    head_next = model.head(nxt)
    true_change = (nc[:, 1:] - nc[:, :-1]).flatten()
    step = (valid[:, 1:] & valid[:, :-1]).flatten()
    plain = step & (reward[:, :-1].flatten().abs() < 0.5 - 1e-6)  # reward = ΔNC on these steps
    if model.head_kind == "reward":
        predicted = head_next[:, 0].view(actions.shape[:2])[:, :-1].flatten()
        out["reward_mse"] = float(((predicted - reward[:, :-1].flatten()) ** 2)[step].mean())
        out["reward_mse_no_change"] = float(((reward[:, :-1].flatten() - 0.0) ** 2)[step].mean())
    else:
        head_now = model.head(now)
        predicted = (head_next[:, 0] - head_now[:, 0]).view(actions.shape[:2])[:, :-1].flatten()
        nc_pred = head_next[:, 0].view(actions.shape[:2])[:, :-1].flatten()
        out["nc_mse"] = float(((nc_pred - nc[:, 1:].flatten()) ** 2)[step].mean())
        out["nc_mse_no_change"] = float((true_change ** 2)[step].mean())
    moved = plain & (true_change.abs() > 1e-3)
    out["change_mse"] = float(((predicted - true_change) ** 2)[plain].mean())
    out["change_mse_no_change"] = float((true_change ** 2)[plain].mean())
    out["sign_accuracy"] = float((torch.sign(predicted) == torch.sign(true_change))[moved].float().mean())
    x, y = predicted[plain].numpy(), true_change[plain].numpy()
    defined = len(x) > 1 and x.std() > 0 and y.std() > 0  # else no correlation (too few steps, or constant)
    out["correlation"] = float(np.corrcoef(x, y)[0, 1]) if defined else float("nan")
    out["non_penalty_steps"] = int(plain.sum())
    out["beats_no_change"] = out["change_mse"] < out["change_mse_no_change"]
    return out


def format_diagnosis(d: dict) -> str:
    """Readable lines of a diagnosis."""
    lines = [f"{d['episodes']} held-out episodes ({d['split']} split), {d['non_penalty_steps']} non-penalty steps, "
             f"belief {d['belief']}"]
    lines += [f"  {k:<28s} {v:.5f}" for k, v in d.items() if k.endswith(("_mse", "_mse_no_change"))]
    lines.append(f"  sign accuracy of ΔNC          {d['sign_accuracy']:.3f}")
    lines.append(f"  correlation with ΔNC          {d['correlation']:.3f}")
    lines.append(f"  beats the no-change predictor {d['beats_no_change']}")
    return "\n".join(lines)
