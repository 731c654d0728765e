"""Perception: point clouds from depth images and row detection (thesis 5.2.1)."""

from rowbag.perceive.depth import depth_to_points

__all__ = ["depth_to_points"]
