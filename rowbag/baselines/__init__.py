"""Peer baselines for ``rowbag bench`` — controllers that are not the thesis' own."""

from rowbag.baselines.segmin import SegMinController, SegMinDriver, SegMinResult

__all__ = ["SegMinController", "SegMinDriver", "SegMinResult"]
