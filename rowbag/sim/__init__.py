"""Synthetic vineyard field logs (``rowbag simulate``): worlds, sensors, rover, drivers, run loop."""
