"""Point clouds and graphs for VCD: the visible cloth back-projected from the depth image and voxelised,
radius graphs built with `torch.cdist` (a few hundred points), mesh-edge labels from the replayed vertices,
message passing by `index_add_`, and the area a point set covers."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from clothflat.env.camera import CAMERA_HEIGHT


def observed_points(depth: Tensor, mask: Tensor, half_extent: float, voxel: float) -> Tensor:
    """The visible cloth as points (P, 3) in world metres: each mask pixel's centre at the height its depth
    reads (an orthographic top-down camera), averaged per cubic voxel of side `voxel`, in the order of the
    voxels' sorted keys (deterministic). depth (H, W) in metres from the camera, mask (H, W) bool."""
    height, width = mask.shape
    rows, cols = torch.nonzero(mask, as_tuple=True)
    x = ((cols.double() + 0.5) * 2 / width - 1) * half_extent
    y = -((rows.double() + 0.5) * 2 / height - 1) * half_extent
    z = CAMERA_HEIGHT - depth[rows, cols].double()
    points = torch.stack([x, y, z], dim=1)
    if len(points) == 0:
        return points.float()
    keys, inverse = torch.unique(torch.floor(points / voxel).long(), dim=0, return_inverse=True)
    summed = torch.zeros(len(keys), 3, dtype=torch.float64).index_add_(0, inverse, points)
    counts = torch.zeros(len(keys), dtype=torch.float64).index_add_(0, inverse, torch.ones(len(points), dtype=torch.float64))
    return (summed / counts[:, None]).float()


def radius_edges(points: Tensor, radius: float) -> Tensor:
    """Directed edges (2, E) [source, target] between distinct points (P, 3) closer than `radius`."""
    near = torch.cdist(points, points) < radius
    near.fill_diagonal_(False)
    return torch.nonzero(near).T


def nearest_vertices(points: Tensor, vertices: Tensor) -> Tensor:
    """The index (P,) of the vertex (V, 3) nearest each point (P, 3)."""
    return torch.cdist(points, vertices).argmin(dim=1)


def mesh_labels(edges: Tensor, matched: Tensor, resolution: int, reach: int) -> Tensor:
    """Whether each edge (2, E) joins points whose nearest vertices lie within `reach` grid steps
    (Chebyshev) on the cloth's vertex grid (vertex id = ix * resolution + iy): one layer of cloth, not two
    layers that a fold brought together."""
    ix, iy = matched // resolution, matched % resolution
    src, dst = edges
    return torch.maximum((ix[src] - ix[dst]).abs(), (iy[src] - iy[dst]).abs()) <= reach


def covered_area(points: Tensor, radius: float, cell: float) -> Tensor:
    """The xy area (N,) in m^2 that the union of discs of `radius` around points (N, P, 3) covers, on a grid
    of side `cell`: the coverage VCD plans on. Points closer than two radii overlap, so a patch of points at
    the voxel spacing covers about its own area and the same points spread apart cover more, up to P discs."""
    reach = int(radius // cell)
    steps = torch.arange(-reach, reach + 1, device=points.device)
    offsets = torch.cartesian_prod(steps, steps)
    offsets = offsets[(offsets.float() * cell).norm(dim=1) <= radius]  # the disc's cells
    keys = torch.floor(points[..., :2] / cell).long()[:, :, None, :] + offsets[None, None]  # (N, P, D, 2)
    keys = keys - keys.flatten(0, 2).min(dim=0).values  # non-negative
    span = int(keys.max()) + 1
    flat = keys[..., 0] * span + keys[..., 1] + torch.arange(len(points), device=points.device)[:, None, None] * span * span
    unique = torch.unique(flat)
    return torch.bincount(unique // (span * span), minlength=len(points)).float() * cell ** 2


def mlp(inputs: int, width: int, outputs: int, layers: int = 3, norm: bool = True) -> nn.Sequential:
    """`layers` linear layers of `width` with ReLUs between, and a LayerNorm on the output when `norm`."""
    sizes = [inputs] + [width] * (layers - 1) + [outputs]
    modules: list[nn.Module] = []
    for i in range(layers):
        modules.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < layers - 1:
            modules.append(nn.ReLU())
    if norm:
        modules.append(nn.LayerNorm(outputs))
    return nn.Sequential(*modules)


class GraphNet(nn.Module):
    """Encode-process-decode message passing: node and edge encoders, `blocks` residual blocks (each edge
    from itself and its two ends, each node from itself and the sum of its incoming edges), and a decoder
    of `outputs` per node, or per edge with `edge_outputs`."""

    def __init__(self, node_inputs: int, edge_inputs: int, width: int, blocks: int, outputs: int,
                 edge_outputs: bool = False):
        super().__init__()
        self.node_encoder, self.edge_encoder = mlp(node_inputs, width, width), mlp(edge_inputs, width, width)
        self.edge_blocks = nn.ModuleList(mlp(3 * width, width, width) for _ in range(blocks))
        self.node_blocks = nn.ModuleList(mlp(2 * width, width, width) for _ in range(blocks))
        self.edge_outputs = edge_outputs
        self.decoder = mlp(width, width, outputs, norm=False)

    def latents(self, nodes: Tensor, edges: Tensor, edge_features: Tensor) -> tuple[Tensor, Tensor]:
        """The node (N, width) and edge (E, width) latents after the last block, before the decoder."""
        v, e = self.node_encoder(nodes), self.edge_encoder(edge_features)
        src, dst = edges
        for edge_block, node_block in zip(self.edge_blocks, self.node_blocks):
            e = e + edge_block(torch.cat([e, v[src], v[dst]], dim=1))
            incoming = torch.zeros_like(v).index_add_(0, dst, e)
            v = v + node_block(torch.cat([v, incoming], dim=1))
        return v, e

    def forward(self, nodes: Tensor, edges: Tensor, edge_features: Tensor) -> Tensor:
        v, e = self.latents(nodes, edges, edge_features)
        return self.decoder(e if self.edge_outputs else v)
