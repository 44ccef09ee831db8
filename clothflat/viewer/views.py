"""`clothflat view dataset|rollout|model|crumple|particles`: gather an episode (or crumples) and log it with `recording`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import torch

from clothflat.data.cache import build_cache
from clothflat.data.lerobot_io import observation_to_lerobot, read_episode_table
from clothflat.env import ClothConfig, ClothFlattenEnv, CrumpleConfig, load_states
from clothflat.env.config import DEFAULT_PHYSICS
from clothflat.env.coverage import normalised_improvement
from clothflat.env.fidelity import close_pairs
from clothflat.eval.report import load_results
from clothflat.eval.runner import CheckpointActor, checkpoint_dir, planet_actor
from clothflat.policies.planet_clothpick.world_model import DEPTH_SCALE, TABLE_DEPTH, to_model_images
from clothflat.viewer.recording import (crumple_blueprint, log_cem, log_crumple, log_episode, log_model_views,
                                        log_particles, open_recording, particles_blueprint)


def dataset_episode(root: str | Path, index: int) -> tuple[dict, dict]:
    """Arrays of episode `index` of a dataset, and its metadata record."""
    cache = build_cache(root, progress=False)
    if not 0 <= index < cache.num_episodes:
        raise ValueError(f"episode {index} is not in {root} (it has {cache.num_episodes})")
    start, length = cache.episode_start[index], cache.episode_length[index]
    rows = slice(start, start + length)
    a = {k: np.asarray(v[rows]) for k, v in cache.arrays.items()}
    episode = {k: a[k] for k in cache.image_keys}
    episode.update(action=a["action"][:-1], reward=a["reward"][:-1], mispick=a["mispick"][:-1], nc=a["nc"],
                   ni=np.array([normalised_improvement(x, a["nc"][0]) for x in a["nc"]]))
    return episode, read_episode_table(root)[index]


def view_dataset(root: str | Path, index: int, save: str | Path | None = None) -> None:
    """Log a dataset episode."""
    episode, record = dataset_episode(root, index)
    rec = open_recording(f"dataset-{Path(root).name}-{index}", save)
    text = "\n".join(f"- **{k}**: {v}" for k, v in sorted(record.items()))
    log_episode(rec, episode, f"## {Path(root).name}, episode {index}\n\n{text}")
    rec.flush()


def replay_rollout(result: dict, index: int) -> dict:
    """Re-simulate episode `index` of an eval result from its bank state and recorded actions, at the
    physics it was evaluated at; a bank that is no longer the one evaluated on is refused."""
    if not 0 <= index < len(result["episodes"]):
        raise ValueError(f"episode {index} is not in the result (it has {len(result['episodes'])})")
    e, config = result["episodes"][index], result["config"]
    physics = config.get("physics", "v1")  # results from before the physics had names ran at v1
    bank = load_states(config["states"], physics)
    if config.get("bank_hash") not in (None, bank.meta.get("hash")):
        raise ValueError(f"the bank {config['states']!r} has hash {bank.meta.get('hash')}, the result was "
                         f"evaluated on {config['bank_hash']}: its actions would replay on other states")
    if not 0 <= e["bank_index"] < len(bank):
        raise ValueError(f"episode {index}'s bank index {e['bank_index']} is not in {config['states']!r} "
                         f"({len(bank)} states)")
    env = ClothFlattenEnv(ClothConfig.for_physics(physics))
    try:
        obs, info = env.reset(options={"state": bank[e["bank_index"]]})
        frames = {k: [obs[k]] for k in ("rgb", "depth", "mask")}
        nc, ni, reward, mispick = [info["nc"]], [info["ni"]], [], []
        for action in e["actions"]:
            obs, r, _, _, info = env.step(np.asarray(action))
            for k in frames:
                frames[k].append(obs[k])
            nc.append(info["nc"]), ni.append(info["ni"]), reward.append(r), mispick.append(info["mispick"])
    finally:
        env.close()
    return {**{k: np.stack(v) for k, v in frames.items()}, "action": np.asarray(e["actions"]).reshape(-1, 4),
            "nc": np.asarray(nc), "ni": np.asarray(ni), "reward": np.asarray(reward), "mispick": np.asarray(mispick)}


def view_rollout(result_path: str | Path, index: int, save: str | Path | None = None) -> None:
    """Log an evaluation rollout (re-simulated, so every step's images are shown)."""
    result = load_results([result_path])[0]  # a file of another shape is named
    episode = replay_rollout(result, index)
    e = result["episodes"][index]
    rec = open_recording(f"rollout-{result['label']}-{index}", save)
    log_episode(rec, episode, f"## {result['label']}, eval episode {index}\n\n- tier {e['tier']}\n"
                              f"- bank index {e['bank_index']}\n- NC {e['nc'][0]:.3f} -> {e['nc'][-1]:.3f}")
    rec.flush()


def view_crumple(seed: int, physics: list[str], save: str | Path | None = None) -> dict[str, int]:
    """Crumple the cloth from `seed` at each task preset, with one crumple for all (the default one),
    and log them side by side; returns the close pairs (layers through each other) of each."""
    rec = open_recording(f"crumple-{seed}", save, layout=crumple_blueprint(tuple(physics)))
    pairs, lines = {}, [f"## crumple seed {seed}", "", "the same draws of the default crumple at each task", ""]
    for name in physics:
        env = ClothFlattenEnv(ClothConfig.for_physics(name), crumple_config=CrumpleConfig())
        try:
            obs, info = env.reset(seed=seed)
            vertices, c = env.sim.vertices(), env.config
            pairs[name] = close_pairs(vertices, c.resolution, c.vertex_radius)
            log_crumple(rec, name, obs, vertices, env.sim.triangles)
            lines.append(f"- **{name}**: NC {info['nc']:.3f}, {pairs[name]} close pairs, highest vertex "
                         f"{1000 * (vertices[:, 2].max() - c.vertex_radius):.1f} mm over a flat one")
        finally:
            env.close()
    rec.log("info", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.flush()
    return pairs


def view_model(checkpoint: str | Path, root: str | Path, index: int, save: str | Path | None = None) -> None:
    """Log a dataset episode with the model's posterior reconstructions and open-loop prior predictions of
    every decoded key, and the CEM candidates and elites of the planning step at the first frame."""
    policy = planet_actor(str(checkpoint), "view model").policy
    model = policy.model
    episode, record = dataset_episode(root, index)
    images, actions = model_images(model, episode)
    with torch.no_grad():
        encoded = model.encode(images)
        post, _ = model.observe(encoded, actions, sample=False)
        posterior = model.decode(post)
        first = [getattr(post, f)[:, 0] for f in ("h", "z")]
        # open loop from frame 0; action-local features, if any, are read from the recorded frames
        rolled = model.transition.imagine(*first, model.action_input(actions, encoded)[:, :-1], sample=False)
        prior = model.decode(rolled)

    truth = {k: [episode[k][t] if k != "mask" else episode[k][t][..., None].astype(np.float32)
                 for t in range(len(episode["nc"]))] for k in model.outputs}
    post_views = {k: list(to_view(k, v)) for k, v in posterior.items()}
    prior_views = {k: [None, *to_view(k, v)] for k, v in prior.items()}
    rec = open_recording(f"model-{Path(checkpoint).name}-{index}", save, tuple(model.outputs))
    log_episode(rec, episode, f"## model {Path(checkpoint).name} on {Path(root).name}, episode {index}\n\n"
                              f"- policy: {record['policy']}")
    log_model_views(rec, truth, post_views, prior_views)
    obs = {"rgb": episode["rgb"][0], "depth": episode["depth"][0] if "depth" in episode else None,
           "mask": episode["mask"][0] if "mask" in episode else None}
    keys = tuple(k for k, v in obs.items() if v is not None)
    policy.reset()
    plan = policy.select_action(observation_to_lerobot(obs, keys))[0].numpy()
    samples, top = policy.last_plan_trace[-1]
    log_cem(rec, samples[:, 0].numpy(), samples[top, 0].numpy(), plan, episode["rgb"].shape[1])
    rec.flush()


def model_images(model, episode: dict) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """A dataset episode as the world model takes it: model-scale images (1, T, C, H, W) of its inputs and
    the actions (1, T, 4), a zero action after the last frame."""
    images = {k: torch.from_numpy(_model_scale(k, episode[k]))[None] for k in model.inputs}
    actions = torch.from_numpy(np.concatenate([episode["action"], np.zeros((1, 4), np.float32)]))[None]
    return images, actions


def to_view(key: str, x: torch.Tensor) -> np.ndarray:
    """Decoded images (1, T, C, H, W) at model scale -> (T, H, W, C): RGB 0-255, depth in metres, mask 0-1."""
    x = x[0].permute(0, 2, 3, 1).numpy() + 0.5
    if key == "rgb":
        return x * 255
    if key == "depth":
        return TABLE_DEPTH - x * DEPTH_SCALE
    return x


def _model_scale(key: str, images: np.ndarray) -> np.ndarray:
    """Episode images (T, H, W, C) to the model's input scale (T, C, H, W)."""
    x = torch.from_numpy(np.array(images, dtype=np.float32))
    x = x.permute(0, 3, 1, 2) if x.ndim == 4 else x[:, None]
    if key == "rgb":
        x = x / 255.0
    return to_model_images({key: x})[key].numpy()


def view_particles(checkpoint: str | Path, index: int, save: str | Path | None = None) -> dict[str, float]:
    """Log a VCD checkpoint's prediction for its planned action on eval-bank state `index` beside what the
    simulator does: the visible points before, the predicted points, the visible points and the true
    vertices after, and the mesh edges its edge GNN kept. Returns the mean distance (m) from the predicted
    points, and from the unmoved points (doing nothing's prediction), to the nearest true vertex after."""
    policy = CheckpointActor(checkpoint_dir(str(checkpoint))).policy
    if policy.name != "vcd":
        raise ValueError(f"view particles shows a VCD model's point clouds; {checkpoint} is a {policy.name} checkpoint")
    task = policy.config.trained_task or DEFAULT_PHYSICS
    bank = load_states("eval", task)
    if not 0 <= index < len(bank):
        raise ValueError(f"--episode {index}: the {task} eval bank has states 0-{len(bank) - 1}")
    env = ClothFlattenEnv(ClothConfig.for_physics(task))
    try:
        obs, info = env.reset(options={"state": bank[index]})
        scene = policy.scene(torch.from_numpy(obs["depth"][..., 0]).float(), torch.from_numpy(obs["mask"]))
        policy.reset()
        with torch.no_grad():
            actions, cells, now = policy.plan(scene)
            best = int(cells.argmax())
            mesh = policy.mesh_logits(scene) > 0
            predicted = scene.points + policy.displacements([scene], [mesh], actions[best:best + 1])[0]
        after, _, _, _, info_after = env.step(actions[best].numpy())
    finally:
        env.close()
    seen_after = policy.scene(torch.from_numpy(after["depth"][..., 0]).float(), torch.from_numpy(after["mask"])).points
    truth = torch.from_numpy(info_after["vertices"]).float()
    errors = {name: float(torch.cdist(points, truth).min(dim=1).values.mean())
              for name, points in (("predicted", predicted), ("unmoved", scene.points))}
    rec = open_recording(f"particles-{Path(checkpoint).name}-{index}", save, layout=particles_blueprint())
    log_particles(rec, obs, after, scene.points.numpy(), scene.edges[:, mesh].numpy(), predicted.numpy(),
                  seen_after.numpy(), truth.numpy())
    lines = [f"## VCD {Path(checkpoint).name}, eval state {index} ({task})", "",
             f"- action (pick x, y, place x, y): {[round(float(x), 3) for x in actions[best]]}",
             f"- NC {info['nc']:.3f} -> {info_after['nc']:.3f}; area covered {1e4 * float(now):.0f} -> "
             f"{1e4 * float(cells[best]):.0f} cm^2 predicted",
             f"- mean distance to the nearest true vertex after: predicted {1000 * errors['predicted']:.1f} mm, "
             f"unmoved {1000 * errors['unmoved']:.1f} mm"]
    rec.log("info", rr.TextDocument("\n".join(lines), media_type=rr.MediaType.MARKDOWN), static=True)
    rec.flush()
    return errors
