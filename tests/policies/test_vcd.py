"""The VCD baseline: the visible point cloud and its graphs, vertices replayed from a dataset (and refused
when the replay disagrees with the stored NC), a loss that falls on a repeated batch, plans within [-1, 1]
that pick on the cloth, the stop, `clothflat train` and `clothflat eval`, and bad fields named."""

import json
import shutil

import numpy as np
import pytest
import torch

from clothflat.cli import main
from clothflat.data.cache import SequenceCache, build_cache, cache_batch
from clothflat.data.lerobot_io import observation_to_lerobot
from clothflat.data.particles import build_vertex_cache
from clothflat.planning import on_mask
from clothflat.policies import VCDConfig, VCDPolicy
from clothflat.policies.vcd.graph import covered_area, mesh_labels, nearest_vertices, observed_points, radius_edges
from clothflat.training.flags import parse_train_flags
from clothflat.training.train import train
from clothflat.viewer.views import view_particles

TINY = dict(width=8, blocks=1, edge_blocks=1, candidates=6)


def _policy(**overrides):
    torch.manual_seed(0)
    return VCDPolicy(VCDConfig(device="cpu", trained_task="v3", **{**TINY, **overrides}))


def test_a_flat_square_becomes_one_point_per_voxel_at_its_height():
    mask = torch.zeros(64, 64, dtype=torch.bool)
    mask[16:48, 16:48] = True  # 32 of 64 pixels: 0.5 m of a view 1 m across (half extent 0.5)
    depth = torch.full((64, 64), 0.9)  # 0.1 m above the table
    points = observed_points(depth, mask, half_extent=0.5, voxel=0.125)
    assert points.shape == (16, 3)  # 0.5 m / 0.125 m = 4 voxels a side
    assert torch.allclose(points[:, 2], torch.full((16,), 0.1), atol=1e-6)
    assert float(points[:, 0].min()) == pytest.approx(-0.25 + 0.125 / 2, abs=1e-6)
    assert torch.equal(observed_points(depth, mask, 0.5, 0.125), points)  # the same order every time
    heap = torch.full_like(points, 0.01)  # every point on one spot
    spread = points * 3  # the same points three times as far apart: discs that no longer overlap
    area = covered_area(torch.stack([points, heap, spread]), radius=0.1, cell=0.01)
    assert area[0] == pytest.approx(0.6 ** 2, rel=0.15)  # the patch (0.5 m) and a disc's reach around it, about
    assert area[1] == pytest.approx(torch.pi * 0.1 ** 2, rel=0.1)  # one disc
    assert area[2] > 1.5 * area[0] and area[2] <= 16 * torch.pi * 0.1 ** 2 * 1.1  # at most 16 discs


def test_radius_edges_are_symmetric_and_mesh_labels_follow_the_vertex_grid():
    points = torch.tensor([[0.0, 0, 0], [0.03, 0, 0], [0.1, 0, 0], [0.0, 0, 0.02]])
    edges = radius_edges(points, 0.045)
    pairs = {tuple(e) for e in edges.T.tolist()}
    assert pairs == {(0, 1), (1, 0), (0, 3), (3, 0), (1, 3), (3, 1)}
    matched = torch.tensor([0, 1, 5, 15 * 16])  # point 3 lies on a vertex 15 rows away: a fold, not the mesh
    labels = mesh_labels(edges, matched, resolution=16, reach=2)
    assert {pair: bool(label) for pair, label in zip(map(tuple, edges.T.tolist()), labels)}[(0, 1)]
    assert not {pair: bool(label) for pair, label in zip(map(tuple, edges.T.tolist()), labels)}[(0, 3)]


def test_vertices_replay_with_the_stored_nc_and_a_disagreeing_dataset_is_refused(dataset, tmp_path):
    cache = build_cache(dataset, progress=False)
    vertices = build_vertex_cache(dataset, cache, np.arange(cache.num_episodes), progress=False)
    assert vertices.shape == (len(cache), 256, 3) and np.isfinite(vertices).all()
    first = cache.episode_start[0]
    assert not np.array_equal(vertices[first], vertices[first + 1])  # the first action moved the cloth
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy, ignore=shutil.ignore_patterns(".cache"))
    arrays = {k: np.array(v) for k, v in cache.arrays.items()}
    arrays["nc"][first + 1] += 0.01
    with pytest.raises(ValueError, match="episode 0 frame 1 replays to NC"):
        build_vertex_cache(copy, SequenceCache(arrays, cache.image_keys), np.arange(1), progress=False)
    assert not list(copy.glob(".cache/vertices-*/vertices.npy"))  # nothing half-made is left to be read


def _vertex_batch(dataset, size: int, seed: int) -> dict:
    """`size` windows of 2 frames of `dataset` with their replayed vertices, none padded or terminal."""
    cache = build_cache(dataset, progress=False)
    cache.arrays["vertices"] = build_vertex_cache(dataset, cache, np.arange(cache.num_episodes), progress=False)
    batch = cache_batch(cache, size, 2, np.random.default_rng(seed), ("depth", "mask"))
    batch["action_is_pad"][:] = False
    batch["observation.is_terminal"][:] = False
    return batch


def _fit(policy, batch: dict, updates: int) -> tuple[dict, dict]:
    """The first and last logged figures of `updates` Adam steps of `policy` on one repeated batch."""
    optimiser = torch.optim.Adam(policy.parameters(), lr=3e-3)
    first = None
    for _ in range(updates):
        loss, info = policy(batch)
        first = first or info
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    return first, info


def test_loss_falls_on_a_repeated_batch(dataset):
    batch = _vertex_batch(dataset, 6, seed=1)
    policy = _policy().train()
    first, info = _fit(policy, batch, 40)  # the two nets share no weight: each loss trains its own
    assert info["dynamics_loss"] < 0.5 * first["dynamics_loss"] and info["edge_loss"] < first["edge_loss"] - 0.05
    assert info["transitions"] == 1.0 and info["edge_accuracy"] > 0.7, (first, info)
    with pytest.raises(ValueError, match="observation.vertices"):
        policy({k: v for k, v in batch.items() if k != "observation.vertices"})


def test_vcd_gi_trains_a_full_mesh_teacher_that_the_student_imitates(dataset):
    batch = _vertex_batch(dataset, 4, seed=2)
    assert _policy().teacher is None and not any(k.startswith("teacher.") for k in _policy().state_dict())
    policy = _policy(teacher_scale=1.0).train()
    first, info = _fit(policy, batch, 30)
    assert info["teacher_loss"] < 0.5 * first["teacher_loss"] and info["imitation_loss"] < first["imitation_loss"]
    # the imitation term moves the student only: the teacher's latents are its fixed targets
    vertices = batch["observation.vertices"].float()
    scene = policy.scene(batch["observation.images.depth"][0, 0, 0].float(), batch["observation.images.mask"][0, 0, 0] > 0.5)
    matched = [nearest_vertices(scene.points, vertices[0, 0])]
    latent = torch.zeros(len(scene.points), 8, requires_grad=True)
    policy.zero_grad(set_to_none=True)
    terms = policy._imitation_terms(vertices[:1], latent, matched, batch["action"][:1, 0].float(), 16)
    terms["imitation_loss"].backward()
    assert latent.grad.abs().sum() > 0 and all(p.grad is None for p in policy.teacher.parameters())


def test_plans_pick_on_the_cloth_within_bounds_and_stop(env):
    policy = _policy(stop_nc=None).eval()
    obs, _ = env.reset(seed=5)
    scene = policy.scene(torch.from_numpy(obs["depth"][..., 0]).float(), torch.from_numpy(obs["mask"]))
    actions, cells, now = policy.plan(scene)
    assert actions.shape == (6, 4) and bool(actions.abs().max() <= 1) and cells.shape == (6,)
    assert on_mask(actions[:, :2], torch.from_numpy(obs["mask"])).float().mean() > 0.8  # picks on visible points
    assert float(now) == pytest.approx(float(covered_area(scene.points[None], policy.config.coverage_radius, 0.004)[0]))
    action = policy.select_action(observation_to_lerobot(obs))[0]
    assert action.shape == (4,) and bool(action.abs().max() <= 1)
    policy.config.stop_nc, policy.config.stop_mask_scale = 0.5, float(obs["mask"].sum()) / 0.6
    action = policy.select_action(observation_to_lerobot(obs))[0]
    assert policy.stopped and not on_mask(action[None, :2], torch.from_numpy(obs["mask"])).item()


def test_trains_and_evaluates(dataset, tmp_path):
    out = tmp_path / "run"
    flags = ["--config_path=policies/vcd-cpu.json", f"--dataset.root={dataset}",
             *(f"--policy.{k}={v}" for k, v in TINY.items()), f"--output_dir={out}", "--steps=3", "--batch_size=4",
             "--log_freq=1", "--save_freq=3"]
    train(parse_train_flags(flags), progress=False)
    log = [json.loads(line) for line in (out / "train_log.jsonl").read_text().splitlines()]
    assert len(log) == 3 and all(np.isfinite(r["loss"]) and r["edge_loss"] > 0 for r in log)
    assert main(["eval", "--policy", str(out), "--episodes", "1", "--steps", "2", "--out", str(tmp_path / "e")]) == 0
    result = json.loads((tmp_path / "e" / "result.json").read_text())
    actions = np.array([a for episode in result["episodes"] for a in episode["actions"]])
    assert len(result["episodes"]) == 1 and np.all(np.abs(actions) <= 1)
    recording = tmp_path / "particles.rrd"
    assert main(["view", "particles", str(out), "--episode", "3", "--save", str(recording)]) == 0
    assert recording.stat().st_size > 10_000  # four point clouds, the mesh edges and two images
    errors = view_particles(out, 3, tmp_path / "again.rrd")
    assert 0 < errors["unmoved"] < 0.3 and 0 < errors["predicted"] < 1.0
    with pytest.raises(ValueError, match="--episode 100000"):
        view_particles(out, 100000, tmp_path / "none.rrd")


def test_bad_fields_are_named():
    for field, value in (("voxel", 0), ("edge_radius", -1.0), ("mesh_reach", -1), ("width", 0), ("blocks", 0),
                         ("candidates", 0), ("stop_nc", 1.5), ("grasp_reach", float("nan")), ("coverage_radius", 0),
                         ("teacher_scale", -1.0)):
        with pytest.raises(ValueError, match=field):
            VCDConfig(device="cpu", **{field: value})
    with pytest.raises(ValueError, match="--policy.candidates=0"):
        parse_train_flags(["--config_path=policies/vcd-cpu.json", "--dataset.root=x", "--policy.candidates=0"])


def test_the_preset_is_sized_as_its_page_states():
    preset = json.loads(open("policies/vcd-cpu.json").read())["policy"]
    assert preset.pop("type") == "vcd"
    config = VCDConfig(device="cpu", **preset)
    assert (config.blocks, config.width, config.candidates, config.voxel) == (4, 64, 100, 0.0216)
