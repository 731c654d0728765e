"""RowDetector on the simulator's vineyards (rowbag.sim): straight and pergola worlds, LIDAR + camera.

The simulated foliage is irregular clumps around each row's centre line, so the checks are
geometric sanity bounds; exact recovery is tested on analytic scenes in test_rows_detect.py.
"""

from __future__ import annotations

import numpy as np
import pytest

sim_world = pytest.importorskip("rowbag.sim.world")
sim_sensors = pytest.importorskip("rowbag.sim.sensors")

from rowbag.config import SimConfig  # noqa: E402
from rowbag.perceive import RowDetector  # noqa: E402
from rowbag.types import Pose2D, RowStatus  # noqa: E402


@pytest.fixture(scope="module", params=["straight", "pergola"])
def world_view(request):
    cfg = SimConfig()
    world = sim_world.build_world(request.param, cfg, 1, targets=0)
    p = world.lane.polyline
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    at = p[0] + 6.0 * d  # 6 m into the lane, on its centre line, heading along it
    base = sim_sensors.base_to_world(world, Pose2D(float(at[0]), float(at[1]), float(np.arctan2(d[1], d[0]))))
    rng = np.random.default_rng(0)
    lidar = sim_sensors.Vlp16(cfg, world, rng).scan(0.0, base)
    camera = sim_sensors.rgbd_to_cloud(sim_sensors.RgbdCamera(sim_sensors.D435, cfg, world, rng).render(0.0, base))
    return world, cfg, {"vlp16": lidar, "d435": camera}


@pytest.mark.parametrize("sensor", ["vlp16", "d435"])
def test_simulated_lane_is_found(world_view, sensor):
    world, cfg, frames = world_view
    frame = frames[sensor]
    det = RowDetector()
    for k in range(30):  # let the width estimate (eq. 5.1) settle from its initial value
        res = det.detect(frame.cloud.xyz, frame.sensor_to_base, float(k))
    assert res.status is RowStatus.OK
    half = world.lane.width / 2
    foliage = cfg.foliage_thickness
    # clumpy foliage seen over 2-3 m (the camera FOV starts the wall late): a few degrees of slope
    assert abs(res.left.a) < 0.12 and abs(res.right.a) < 0.12
    for b in (res.left.b, -res.right.b):  # lane-facing foliage lies between row centre and lane centre
        assert half - foliage - 0.45 < b < half
    assert abs((res.left.b + res.right.b) / 2) < 0.2
    # tracked width: the distance between the two tracked lines themselves
    assert world.lane.width - foliage - 0.45 < res.width < world.lane.width - foliage + 0.15
    assert res.width == pytest.approx(res.left.b - res.right.b, abs=0.02)
    assert res.lane_left.b < res.left.b and res.lane_right.b > res.right.b
