"""Configuration of the VCD baseline (registered with LeRobot as `vcd`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from lerobot.configs import PreTrainedConfig
from lerobot.optim import AdamConfig

from clothflat.policies.config_base import MaskStopConfig


@PreTrainedConfig.register_subclass("vcd")
@dataclass
class VCDConfig(MaskStopConfig):
    """Visible Connectivity Dynamics (Lin et al., 2022) on clothflat's task, sized for one CPU core.

    The observation's visible cloth is a point cloud: the depth image's mask pixels back-projected (the
    camera is orthographic) and averaged per `voxel` (m). Candidate edges join points closer than
    `edge_radius`; an edge GNN (`edge_blocks` blocks) classifies each as a mesh edge (trained on labels
    from the replayed vertices: the points' nearest vertices within `mesh_reach` grid steps) or not (two
    layers that a fold brought together). A dynamics GNN (`blocks` residual message-passing blocks of
    3-layer MLPs of `width`) predicts each point's displacement over one whole pick-and-place from the
    point's height, its offset from the pick (and whether it is within `grasp_reach`), the drag vector and
    the edges (offset, length, mesh or not), trained on the displacement of each point's nearest replayed
    vertex. VCD predicts accelerations step by step over the picker's trajectory; here one model step is
    the whole action, which is what the planner needs and what one core can afford.

    VCD-GI (graph imitation) with `teacher_scale` > 0: a teacher dynamics GNN of the same size trained beside
    the student on the full mesh (the replayed vertices, their candidate edges flagged mesh or not by the
    vertex grid itself), and the student's node latents pulled towards the teacher's at each point's nearest
    vertex (the teacher's side detached), with this weight. Lin et al. train the teacher first; here both
    learn at once, so one run makes both. Acting uses the student only.

    Acting (`acting_fields`): random shooting over `candidates` pick-and-places (the pick on a random
    visible point, the place uniform over the view) and doing nothing, scored by the xy area that discs of
    `coverage_radius` around the predicted points cover (points at the voxel spacing overlap, spread ones
    cover more); the best is taken, doing nothing as a stop (a no-op off the
    cloth, `policy.stopped`), as it is when the observed mask reads NC >= `stop_nc` (pixels over
    `stop_mask_scale`).
    """

    voxel: float = 0.0216
    edge_radius: float = 0.045
    mesh_reach: int = 2
    grasp_reach: float = 0.02
    width: int = 64
    blocks: int = 4
    edge_blocks: int = 2
    displacement_scale: float = 10.0  # metres to the loss's unit (decimetres)
    teacher_scale: float = 0.0  # > 0: VCD-GI, the weight of the student's imitation of the full-mesh teacher
    optimizer_lr: float = 1e-3
    grad_clip_norm: float = 10.0
    # Acting
    candidates: int = 100
    coverage_radius: float = 0.015
    seed: int = 0

    def __post_init__(self):
        super().__post_init__()
        self.check()

    def acting_fields(self) -> tuple[str, ...]:
        """The planner's candidates and the stop rule."""
        return ("candidates", "coverage_radius", "stop_nc", "stop_mask_scale")

    def check(self) -> None:
        """Refuse bad field values, naming the field and the value (also after acting overrides)."""
        self.check_fields(integers={"mesh_reach": 0, "width": 1, "blocks": 1, "edge_blocks": 1, "candidates": 1,
                                    "seed": 0},
                          positive=("voxel", "edge_radius", "grasp_reach", "displacement_scale", "optimizer_lr",
                                    "grad_clip_norm", "coverage_radius"),
                          ranges={"teacher_scale": (0.0, math.inf)})
        self.check_stop_rule()

    # what clothflat's training loop reads
    needs_vertices = True  # batches carry `observation.vertices`, replayed (clothflat.data.particles)

    @property
    def input_keys(self) -> tuple[str, ...]:
        return ("depth", "mask")

    @property
    def output_keys(self) -> tuple[str, ...]:
        return ()

    @property
    def sequence_length(self) -> int:
        return 2  # a frame, its action and the next frame

    def get_optimizer_preset(self) -> AdamConfig:
        return AdamConfig(lr=self.optimizer_lr, grad_clip_norm=self.grad_clip_norm)
