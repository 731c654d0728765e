"""Closed loop: a 0.5 m box on the lane centre of a short simulated row (VLP-16), NMPC with its
obstacle memory. The lane has no room to pass with R = 0.35 m (foliage points at |y| ~ 0.8 m, box
|y| <= 0.25 m), so the expected outcome is a clean stop in front of the box, never a collision;
standing there is not silent: the mission's standstill guard reports it ("blocked"), backs off
and retries, and ends the mission when the rover stands still again.

The VLP-16 (0.75 m mast, lowest beam -15 deg) stops seeing the box's near face within ~1 m; the
mission passes the odometry pose to ``NmpcController.solve``, which remembers the points; without
the memory (``nmpc.obstacle_memory_cell: 0``) the NMPC drove into it.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from rowbag.config import Config, SimConfig
from rowbag.sim.rover import ROVERS, footprint_points
from rowbag.sim.simulate import SimOptions, simulate


def _body_to_box(truth: dict) -> np.ndarray:
    """Per true pose, the distance (m) from the rover's body box to the obstacle box (2D)."""
    (box,) = truth["obstacles"]
    body = footprint_points(ROVERS[truth["rover"]["name"]])[:, :2]
    p = truth["poses"]
    out = []
    for x, y, yaw in zip(p["x"], p["y"], p["yaw"]):
        c, s = np.cos(yaw), np.sin(yaw)
        pts = body @ np.array([[c, s], [-s, c]]) + [x, y] - np.asarray(box["centre"][:2])
        cb, sb = np.cos(box["yaw"]), np.sin(box["yaw"])
        local = np.column_stack([pts[:, 0] * cb + pts[:, 1] * sb, -pts[:, 0] * sb + pts[:, 1] * cb])
        out.append(np.linalg.norm(np.maximum(np.abs(local) - np.asarray(box["size"][:2]) / 2, 0.0), axis=1).min())
    return np.array(out)


# The D435 (decimated cloud) loses rows and box together at ~0.5 m: the coast must stop too.
@pytest.mark.parametrize("sensor", ["vlp16", "d435"])
def test_box_in_the_lane_gives_a_clean_stop_without_collision(tmp_path, sensor):
    cfg = Config(sim=SimConfig(rows=4, row_length=10.0))
    opts = SimOptions(world="straight", sensor=sensor, driver="rowbag", duration=45.0, image_mode="cloud",
                      targets=0, obstacles=1, seed=0, decimation=4)
    truth = json.loads(simulate(opts, cfg, tmp_path / "box.mcap").truth.read_text())
    assert [o["kind"] for o in truth["obstacles"]] == ["box"]
    clearance = _body_to_box(truth)
    assert truth["collisions"] == []
    assert clearance.min() > 0.05  # R = 0.35 m from base_link leaves ~0.1 m to the Jackal's nose
    # it drove up to the box (from ~4.9 m) and stands in front of it at the end (the NMPC's
    # stop-in-front plan ends ~1 m before the points, then creeps; without the memory it hits the box ~20-30 s in)
    assert clearance.min() < 1.2
    assert abs(truth["poses"]["v"][-1]) < 0.05
    kinds = [e["kind"] for e in truth["mission_events"]]
    assert "blocked" in kinds and ("failure" in kinds or "end_of_row" in kinds)  # reported, then over
