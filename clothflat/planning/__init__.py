"""Planning in pixel space: CEM with the ClothMaskPick restriction of the first pick to the cloth mask."""

from clothflat.planning.cem import CEMConfig, cem_plan, mask_candidates, on_mask, onto_mask

__all__ = ["CEMConfig", "cem_plan", "mask_candidates", "on_mask", "onto_mask"]
