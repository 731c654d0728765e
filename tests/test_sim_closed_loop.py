"""Closed loop: rowbag's own pipeline drives the simulated rover from simulated sensor frames only."""

from __future__ import annotations

import json

import numpy as np
import pytest

from rowbag.config import Config, SimConfig
from rowbag.errors import InputError
from rowbag.sim.drivers import RowbagDriver
from rowbag.sim.sensors import CloudFrame, GpsFrame, OdomFrame, RgbdFrame
from rowbag.sim.simulate import SimOptions, simulate

pytest.importorskip("rowbag.perceive.rows")


def test_rowbag_driver_drives_along_the_lane(tmp_path):
    cfg = Config(sim=SimConfig(rows=4, row_length=10.0))
    opts = SimOptions(world="straight", sensor="d435", driver="rowbag", duration=6.0, sensor_rate=5.0,
                      image_mode="cloud", decimation=8, targets=0, seed=0)
    result = simulate(opts, cfg, tmp_path / "loop.mcap")
    truth = json.loads(result.truth.read_text())
    x, y = np.array(truth["poses"]["x"]), np.array(truth["poses"]["y"])
    assert x[-1] - x[0] > 1.0  # the NMPC drove forward
    assert np.abs(y).max() < 0.6  # ... inside the 2.5 m lane (centre y = 0)
    assert result.messages["/cmd_vel"] == 31  # one command per cloud frame (5 Hz over [0, 6] s)
    assert truth["mission_events"][0]["kind"] == "start"


def test_rowbag_driver_only_consumes_sensor_frames():
    """The driver's inputs are sensor frame types; it has no handle on the world or the rover."""
    driver = RowbagDriver(Config())
    assert not any(hasattr(driver, name) for name in ("world", "rover", "true_pose"))
    assert driver.on_tick(0.0) is None
    import inspect

    source = inspect.getsource(RowbagDriver)
    for frame_type in (OdomFrame, RgbdFrame, CloudFrame):
        assert frame_type.__name__ in source
    assert "GpsFrame" not in source and GpsFrame  # GPS is never used by the controller (thesis: GPS-free)


def test_rowbag_driver_needs_clouds():
    with pytest.raises(InputError, match="point clouds"):
        SimOptions(driver="rowbag", sensor="d435", image_mode="images").validate()
