"""VCDPolicy: an edge GNN that tells mesh edges from folds among the visible points and a dynamics GNN that
moves the points under a pick-and-place, trained on replayed vertices; it plans by random shooting on the
predicted points' coverage."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from lerobot.policies.pretrained import PreTrainedPolicy
from torch import Tensor

from clothflat.env.config import DEFAULT_PHYSICS, ClothConfig
from clothflat.policies.planet_clothpick.modeling_planet_clothpick import batch_images, no_op_action, observed_mask
from clothflat.policies.pretrained import SafetensorsOnly
from clothflat.policies.vcd.configuration_vcd import VCDConfig
from clothflat.policies.vcd.graph import (GraphNet, covered_area, mesh_labels, nearest_vertices, observed_points,
                                          radius_edges)

CANDIDATE_CHUNK = 25  # candidates per pass of the dynamics GNN when planning (their edges: a few 10k rows)
COVERAGE_CELL = 0.004  # m: the grid on which the discs around the points are counted


@dataclass
class Scene:
    """One observation's graph: points (P, 3), candidate edges (2, E) and their features (E, 4)."""

    points: Tensor
    edges: Tensor
    edge_features: Tensor


def pixel_to_world_xy(points: Tensor, half_extent: float) -> Tensor:
    """Pixel-space points (..., 2) to world xy (m): x along columns, y up (rows run down)."""
    return torch.stack([points[..., 0] * half_extent, -points[..., 1] * half_extent], dim=-1)


def world_to_pixel_xy(xy: Tensor, half_extent: float) -> Tensor:
    return torch.stack([xy[..., 0] / half_extent, -xy[..., 1] / half_extent], dim=-1)


class VCDPolicy(SafetensorsOnly, PreTrainedPolicy):
    """VCD on the visible point cloud: connectivity by the edge GNN, one-action dynamics by the dynamics GNN,
    the pick-and-place whose predicted points cover most area (or none, when doing nothing covers most)."""

    config_class = VCDConfig
    name = "vcd"

    def __init__(self, config: VCDConfig, dataset_stats=None, **kwargs):
        super().__init__(config)
        config.validate_features()
        self.config = c = config
        self.edge_net = GraphNet(1, 4, c.width, c.edge_blocks, 1, edge_outputs=True)
        self.dynamics = GraphNet(7, 5, c.width, c.blocks, 3)
        self.teacher = GraphNet(7, 5, c.width, c.blocks, 3) if c.teacher_scale > 0 else None  # VCD-GI
        self.reset()

    @property
    def half_extent(self) -> float:
        """The view's half side (m) of the task the model was trained on."""
        return ClothConfig.for_physics(self.config.trained_task or DEFAULT_PHYSICS).view_half_extent

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        """Restart the planner's random stream (same seed, same actions)."""
        self.stopped = False
        self._planner_rng = torch.Generator().manual_seed(self.config.seed)

    def scene(self, depth: Tensor, mask: Tensor) -> Scene:
        """The graph of one observation: depth (H, W) in metres, mask (H, W) bool."""
        points = observed_points(depth.cpu(), mask.cpu(), self.half_extent, self.config.voxel).to(depth.device)
        return self.graph(points)

    def graph(self, points: Tensor) -> Scene:
        """The candidate edges of points (P, 3) in metres (closer than `edge_radius`) and their features."""
        c = self.config
        edges = radius_edges(points, c.edge_radius)
        offset = points[edges[1]] - points[edges[0]]
        features = torch.cat([offset, offset.norm(dim=1, keepdim=True)], dim=1) * c.displacement_scale
        return Scene(points, edges, features)

    def mesh_logits(self, scene: Scene) -> Tensor:
        """The edge GNN's logit (E,) that each candidate edge is a mesh edge."""
        heights = scene.points[:, 2:] * self.config.displacement_scale
        return self.edge_net(heights, scene.edges, scene.edge_features)[:, 0]

    def node_features(self, points: Tensor, action: Tensor) -> Tensor:
        """Per-point inputs (P, 7) of the dynamics GNN under one pick-and-place (4,) in pixel space."""
        c = self.config
        pick, place = pixel_to_world_xy(action[:2], self.half_extent), pixel_to_world_xy(action[2:], self.half_extent)
        to_pick = pick[None] - points[:, :2]
        near = (to_pick.norm(dim=1, keepdim=True) < c.grasp_reach).to(points.dtype)
        drag = (place - pick)[None].expand(len(points), -1)
        metric = torch.cat([points[:, 2:], to_pick, drag, to_pick.norm(dim=1, keepdim=True)], dim=1)
        return torch.cat([metric * c.displacement_scale, near], dim=1)

    def displacements(self, scenes: list[Scene], meshes: list[Tensor], actions: Tensor) -> list[Tensor]:
        """The predicted displacement (P_i, 3) in metres of each scene's points under its action (N, 4), the
        scenes batched into one graph."""
        _, out = self.run_dynamics(self.dynamics, scenes, meshes, actions)
        return list(out.split([len(scene.points) for scene in scenes]))

    def run_dynamics(self, net: GraphNet, scenes: list[Scene], meshes: list[Tensor],
                     actions: Tensor) -> tuple[Tensor, Tensor]:
        """A dynamics GNN (the student's or the teacher's) on the scenes batched into one graph: its node
        latents (sum P_i, width) and the predicted displacements (sum P_i, 3) in metres."""
        nodes, edges, features, offset = [], [], [], 0
        for scene, mesh, action in zip(scenes, meshes, actions):
            nodes.append(self.node_features(scene.points, action))
            edges.append(scene.edges + offset)
            features.append(torch.cat([scene.edge_features, mesh[:, None].to(scene.edge_features.dtype)], dim=1))
            offset += len(scene.points)
        latent, _ = net.latents(torch.cat(nodes), torch.cat(edges, dim=1), torch.cat(features))
        return latent, net.decoder(latent) / self.config.displacement_scale

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        """The edge GNN's cross-entropy against the mesh labels plus the dynamics GNN's squared error (in
        decimetres) against the replayed displacement of each point's nearest vertex, over the windows whose
        transition lies inside an episode with replayed vertices."""
        c = self.config
        if "observation.vertices" not in batch:
            raise ValueError("vcd trains on replayed vertices: the batch has no observation.vertices (train it "
                             "with `clothflat train`, which replays them; clothflat.data.particles)")
        images = batch_images(batch, ("depth", "mask"))
        vertices = batch["observation.vertices"].float()
        valid = ~batch["action_is_pad"][:, 1].bool() & torch.isfinite(vertices).flatten(1).all(dim=1)
        if "observation.is_terminal" in batch:
            valid &= ~batch["observation.is_terminal"][:, 0].bool()
        resolution = int(round(vertices.shape[2] ** 0.5))
        scenes, labels, targets, actions, matches, used = [], [], [], [], [], []
        for b in torch.nonzero(valid)[:, 0].tolist():
            scene = self.scene(images["depth"][b, 0, 0], images["mask"][b, 0, 0] > 0.5)
            if len(scene.points) < 2:
                continue
            matched = nearest_vertices(scene.points, vertices[b, 0])
            scenes.append(scene)
            labels.append(mesh_labels(scene.edges, matched, resolution, c.mesh_reach))
            targets.append((vertices[b, 1] - vertices[b, 0])[matched])
            actions.append(batch["action"][b, 0].float())
            matches.append(matched)
            used.append(b)
        losses = ("edge_loss", "dynamics_loss") + (("teacher_loss", "imitation_loss") if self.teacher is not None else ())
        if not scenes:  # nothing to learn from in this batch: a zero loss that still reaches every parameter
            zero = 0.0 * sum(p.sum() for p in self.parameters())
            return zero, {**dict.fromkeys(losses, 0.0), "edge_accuracy": 0.0, "transitions": 0.0}
        logits = torch.cat([self.mesh_logits(s) for s in scenes])
        label = torch.cat(labels).float()
        edge_loss = F.binary_cross_entropy_with_logits(logits, label) if len(label) else logits.sum() * 0.0
        action = torch.stack(actions)
        latent, predicted = self.run_dynamics(self.dynamics, scenes, labels, action)
        terms = {"edge_loss": edge_loss, "dynamics_loss": self._displacement_loss(predicted, targets)}
        if self.teacher is not None:
            terms.update(self._imitation_terms(vertices[used], latent, matches, action, resolution))
        loss = sum(c.teacher_scale * v if k == "imitation_loss" else v for k, v in terms.items())
        accuracy = float(((logits > 0) == label.bool()).float().mean()) if len(label) else 0.0
        return loss, {**{k: float(v.detach()) for k, v in terms.items()}, "edge_accuracy": accuracy,
                      "transitions": len(scenes) / len(valid)}

    def _displacement_loss(self, predicted: Tensor, targets: list[Tensor]) -> Tensor:
        """The squared error in decimetres of predicted displacements (sum P_i, 3) against the targets."""
        scale = self.config.displacement_scale
        return F.mse_loss(predicted * scale, torch.cat(targets) * scale)

    def _imitation_terms(self, vertices: Tensor, latent: Tensor, matches: list[Tensor], action: Tensor,
                         resolution: int) -> dict[str, Tensor]:
        """VCD-GI: the teacher's displacement loss on the full mesh (vertices (N, 2, V, 3) before and after,
        edges flagged mesh by the vertex grid) and the student's node latents' squared distance to the
        teacher's (detached) at each point's nearest vertex."""
        ids = torch.arange(vertices.shape[2], device=vertices.device)
        meshes = [self.graph(v[0]) for v in vertices]
        flags = [mesh_labels(scene.edges, ids, resolution, self.config.mesh_reach) for scene in meshes]
        teacher_latent, teacher_predicted = self.run_dynamics(self.teacher, meshes, flags, action)
        teacher_loss = self._displacement_loss(teacher_predicted, [v[1] - v[0] for v in vertices])
        per_scene = teacher_latent.detach().split([len(scene.points) for scene in meshes])
        imitated = torch.cat([teacher[matched] for teacher, matched in zip(per_scene, matches)])
        return {"teacher_loss": teacher_loss, "imitation_loss": F.mse_loss(latent, imitated)}

    @torch.no_grad()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        return self.select_action(batch).unsqueeze(1)

    @torch.no_grad()
    def plan(self, scene: Scene) -> tuple[Tensor, Tensor, Tensor]:
        """Random shooting: candidate actions (N, 4), the area (m^2) their predicted points cover (N,), and the
        area the points cover now (doing nothing); each point a disc of `coverage_radius`."""
        c = self.config
        mesh = self.mesh_logits(scene) > 0
        picks = scene.points[torch.randint(len(scene.points), (c.candidates,), generator=self._planner_rng).to(
            scene.points.device), :2]
        places = torch.rand(c.candidates, 2, generator=self._planner_rng).to(scene.points.device) * 2 - 1
        actions = torch.cat([world_to_pixel_xy(picks, self.half_extent).clamp(-1, 1), places], dim=1)
        cells = []
        for chunk in actions.split(CANDIDATE_CHUNK):
            moved = self.displacements([scene] * len(chunk), [mesh] * len(chunk), chunk)
            cells.append(covered_area(torch.stack([scene.points + d for d in moved]), c.coverage_radius, COVERAGE_CELL))
        return actions, torch.cat(cells), covered_area(scene.points[None], c.coverage_radius, COVERAGE_CELL)[0]

    @torch.no_grad()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """The candidate (1, 4) whose predicted points cover most area; a no-op (`stopped`) when doing
        nothing covers as much, when the observed mask reads NC >= `stop_nc`, or when too little cloth is seen
        to plan on."""
        c = self.config
        device = next(self.parameters()).device
        batch = {k: v[:1].to(device) for k, v in batch.items() if isinstance(v, Tensor)}
        mask = observed_mask(batch)
        if mask is None or "observation.images.depth" not in batch:
            raise ValueError("vcd plans on the visible point cloud: the observation needs observation.images.depth "
                             "and observation.images.mask")
        self.stopped = c.mask_reads_flat(mask)
        scene = self.scene(batch_images(batch, ("depth",))["depth"][0, 0, 0], mask)
        if self.stopped or len(scene.points) < 2:
            self.stopped = True
            return no_op_action(mask, device)
        actions, cells, now = self.plan(scene)
        best = int(cells.argmax())
        self.stopped = bool(cells[best] <= now)
        return no_op_action(mask, device) if self.stopped else actions[best:best + 1]
