"""rowbag viz: the .rrd file is read back with Rerun's own reader and holds the entity paths."""

from __future__ import annotations

import numpy as np
import pytest
import rerun.chunk as rrc

from rowbag.config import Config
from rowbag.viz import grid_cells, recording_id, viz_bag
from tests.test_replay import T0, write_row_bag


def _add_gps(path, n=20):
    """A second bag with the same row plus GPS fixes."""
    from rowbag.io import messages as m
    from rowbag.io.mcap_writer import McapWriter

    with McapWriter(path) as w:
        for i in range(n):
            w.write("/fix", m.NAV_SAT_FIX, m.nav_sat_fix(T0 + 0.1 * i, "gps", 53.268 - 1e-6 * i, -0.524, 80.0, 0), T0 + 0.1 * i)


def test_rrd_entity_paths(tmp_path):
    bag = write_row_bag(tmp_path / "row.mcap", offset=0.2, seconds=1.0)
    out = tmp_path / "row.rrd"
    assert viz_bag(bag, out, Config(), progress=False) == 10
    paths = {chunk.entity_path for chunk in rrc.RrdReader(out).stream()}
    expected = {"/world/raw_points", "/world/kept_points", "/world/grid", "/world/rows/left", "/world/rows/right",
                "/world/lanes/left", "/world/lanes/right", "/world/obstacles", "/world/nmpc/predicted",
                "/plots/v/cmd", "/plots/v/actual", "/plots/v/recorded", "/plots/w/cmd", "/plots/w/actual",
                "/timings/rows", "/timings/total"}
    assert expected <= paths, expected - paths
    timelines = set()
    for chunk in rrc.RrdReader(out).stream():
        if chunk.entity_path == "/plots/w/cmd" and not chunk.is_static:
            timelines |= set(chunk.timeline_names)
    assert {"bag_time", "frame"} <= timelines


def test_gps_only_bag_is_an_input_error(tmp_path):
    from rowbag.errors import InputError

    gps = tmp_path / "gps.mcap"
    _add_gps(gps)
    with pytest.raises(InputError, match="no point cloud"):  # a GPS-only bag has nothing to replay
        viz_bag(gps, tmp_path / "gps.rrd", Config(), progress=False)


def test_gps_logged_with_clouds(tmp_path):
    from rowbag.io import messages as m
    from rowbag.io.mcap_writer import McapWriter

    bag = tmp_path / "both.mcap"
    rng = np.random.default_rng(0)
    with McapWriter(bag) as w:
        for i in range(5):
            t = T0 + 0.1 * i
            x = rng.uniform(0.3, 5.0, 2000)
            y = np.where(rng.random(2000) < 0.5, 1.25, -1.25)
            xyz = np.column_stack([x, y, rng.uniform(0.3, 1.2, 2000)]).astype(np.float32)
            w.write("/points", m.POINTCLOUD2, m.point_cloud2(t, "base_link", xyz), t)
            w.write("/fix", m.NAV_SAT_FIX, m.nav_sat_fix(t, "gps", 53.268 - 1e-6 * i, -0.524, 80.0, 0), t)
    viz_bag(bag, tmp_path / "both.rrd", Config(), progress=False)
    chunks = list(rrc.RrdReader(tmp_path / "both.rrd").stream())
    paths = {c.entity_path for c in chunks}
    assert {"/gps/utm_track", "/gps/utm_fix", "/gps/map/track", "/gps/map/fix"} <= paths
    # each fix once: 5 rows in time, the line itself only once (static)
    assert sum(c.num_rows for c in chunks if c.entity_path == "/gps/utm_fix") == 5
    assert all(c.is_static for c in chunks if c.entity_path == "/gps/map/track")
    reader = rrc.RrdReader(tmp_path / "both.rrd")
    assert list(reader.blueprints()), "the recording carries a blueprint"


def test_helpers():
    cells = grid_cells(np.array([[0, 1], [0, 0]], np.uint8), (1.0, -1.0), 0.1)
    np.testing.assert_allclose(cells, [[1.05, -0.85, 0.0]], atol=1e-6)
    assert recording_id("a.mcap") == recording_id("a.mcap") != recording_id("b.mcap")


def test_sample_fruitbox_run_has_targets_and_gps(tmp_path):
    from tests.conftest import SAMPLE_DATA

    bag = SAMPLE_DATA / "straight_d435_fruitbox.mcap"
    if not bag.is_file():
        pytest.skip(f"{bag} not available")
    out = tmp_path / "fb.rrd"
    viz_bag(bag, out, Config(), end=20.0, progress=False)
    paths = {c.entity_path for c in rrc.RrdReader(out).stream()}
    assert {"/world/targets", "/gps/utm_track", "/events", "/world/grid", "/camera/rgb", "/odom/trajectory",
            "/odom/rover"} <= paths
