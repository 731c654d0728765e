"""Perception: point clouds from depth images and row detection (thesis 5.2.1)."""

from rowbag.perceive.depth import depth_to_points
from rowbag.perceive.rows import RowDetector, RowState

__all__ = ["RowDetector", "RowState", "depth_to_points"]
