"""Navigator end to end with the real stages: RowDetector → NmpcController / FallbackController
→ mission, on synthetic D435 clouds of a straight row (tests/synthetic_rows.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rowbag.config import Config
from rowbag.pipeline import FrameResult, Navigator
from rowbag.types import Cloud, Odometry, Pose2D, RowStatus
from tests import synthetic_rgbd as rgbd
from tests.synthetic_rows import d435_cloud, vineyard

CFG = Config()


def cloud_frame(nav: Navigator, stamp: float, pose: Pose2D, **scene) -> FrameResult:
    nav.on_odometry(Odometry(stamp, "odom", "base_link", pose, 0.3, 0.0))
    xyz, cam_to_base = d435_cloud(vineyard(**scene), stamp=stamp, seed=int(stamp * 10))
    return nav.on_cloud(Cloud(stamp, "camera_depth_optical_frame", xyz), cam_to_base)


@pytest.fixture(scope="module")
def frames():
    nav = Navigator(CFG)
    out = [cloud_frame(nav, 0.1 * k, Pose2D(0.03 * k, 0.0, 0.0), offset=0.3) for k in range(3)]
    # the rover has turned towards the vines: rows misaligned → fallback to the last lane centre
    # (held still for mission.fallback_after_s first)
    out.append(cloud_frame(nav, 0.3, Pose2D(0.09, 0.0, 1.2), yaw_deg=70.0, offset=0.3))
    out.append(cloud_frame(nav, 0.3 + CFG.mission.fallback_after_s + 0.01, Pose2D(0.09, 0.0, 1.2), yaw_deg=70.0, offset=0.3))
    # rows in view again → back to the NMPC
    out.append(cloud_frame(nav, 0.6, Pose2D(0.1, 0.0, 0.0), offset=0.3))
    return nav, out


def test_rows_feed_the_nmpc_and_its_command_is_the_frame_command(frames):
    _, out = frames
    for f in out[:3]:
        assert f.row.status.usable and f.mission_state in ("navigating", "approaching")
        assert f.control.source == "nmpc" and (f.command.v, f.command.w) == (f.control.v, f.control.w)
        assert f.command.stamp == f.stamp and 0.0 < f.command.v <= CFG.nmpc.v_max
    # 0.3 m left of the centre line: the NMPC steers right
    assert out[2].command.w < 0.0
    assert [e.kind for e in out[0].events] == ["start"]


def test_misaligned_rows_switch_to_the_fallback_and_back(frames):
    _, out = frames
    assert out[3].row.status == out[4].row.status == RowStatus.MISALIGNED
    assert out[3].control.source == "hold" and (out[3].command.v, out[3].command.w) == (0.0, 0.0)
    assert out[4].mission_state == "fallback" and out[4].control.source == "fallback"
    fb = [e for e in out[4].events if e.kind == "fallback_start"]
    assert len(fb) == 1
    gx, gy, gyaw = fb[0].data["goal"]  # the lane centre 0.3 m right of the rover at t = 0.2
    assert gy == pytest.approx(-0.3, abs=0.1) and abs(gyaw) < 0.1 and gx == pytest.approx(0.06, abs=0.1)
    assert out[5].row.status.usable and out[5].mission_state in ("navigating", "approaching")
    assert [e.kind for e in out[5].events] == ["fallback_end"] and out[5].events[0].data["reason"] == "rows_seen"


def test_timings_per_stage(frames):
    _, out = frames
    for f in out:
        assert set(f.timings_ms) == {"rows", "control", "mission", "total"}
        assert all(v >= 0.0 and math.isfinite(v) for v in f.timings_ms.values())
        assert f.timings_ms["total"] >= f.timings_ms["rows"]


def test_rgbd_targets_through_the_navigator():
    nav = Navigator(CFG.replace(targets={"min_pixels": 20}))
    scene = rgbd.Scene([rgbd.Box((3.0, 1.0, 0.15), (0.6, 0.4, 0.3)), rgbd.Box((3.0, -1.0, 0.15), (0.6, 0.4, 0.3), rgbd.BLUE)])
    intr = rgbd.intrinsics()
    rgb, depth = scene.render(Pose2D(0.0, 0.0, 0.0), intr, 1.0)
    assert nav.on_rgbd(rgb, depth, intr, rgbd.CAM_TO_BASE) == []  # no odometry yet: skipped, counted
    assert sum(nav.warnings.values()) == 1
    nav.on_odometry(Odometry(0.9, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.0, 0.0))
    nav.on_odometry(Odometry(1.1, "odom", "base_link", Pose2D(0.0, 0.0, 0.0), 0.0, 0.0))
    events = nav.on_rgbd(rgb, depth, intr, rgbd.CAM_TO_BASE)
    assert [(e.kind, e.data["id"]) for e in events] == [("target_detected", 1)]
    assert nav.on_rgbd(rgb, depth, intr, rgbd.CAM_TO_BASE) == []  # same box: same label, no event
    assert len(nav.tracker.targets) == 1 and nav.tracker.targets[0].n_views == 2
    assert set(nav.rgbd_timings_ms) == {"targets", "tracking"}


def test_deterministic():
    def run():
        nav = Navigator(CFG)
        fs = [cloud_frame(nav, 0.1 * k, Pose2D(0.03 * k, 0.0, 0.0), offset=-0.2) for k in range(2)]
        return [(f.command.v, f.command.w, f.mission_state, [e.kind for e in f.events]) for f in fs]

    assert run() == run()


def test_empty_cloud_before_any_row_keeps_waiting():
    nav = Navigator(CFG)
    f = nav.on_cloud(Cloud(0.0, "camera", np.zeros((0, 3), np.float32)), np.eye(4))
    assert f.mission_state == "waiting" and (f.command.v, f.command.w) == (0.0, 0.0) and not f.row.status.usable


def test_closed_loop_simulator_one_stop_beside_the_fruit_box(tmp_path):
    """rowbag.sim in closed loop with the Navigator (RowbagDriver): drifting wheel/IMU odometry,
    a D435 at the simulator's decimation; one orange box and one blue decoy."""
    import json

    from rowbag.sim.simulate import SimOptions, simulate

    # no CPU-time cap on the NMPC (iteration cap only): the run must not depend on machine load
    cfg = Config().replace(nmpc={"max_cpu_time": 10.0})
    res = simulate(SimOptions(driver="rowbag", targets=1, decoys=1, duration=16.0), cfg, tmp_path / "sim.mcap")
    truth = json.loads(res.truth.read_text())
    events = res.events
    assert [e["id"] for e in events if e["kind"] == "target_detected"] == [1]  # decoy ignored
    reached = [e for e in events if e["kind"] == "target_reached"]
    assert [e["id"] for e in reached] == [1] and res.collisions == 0, events
    poses = truth["poses"]
    i = int(np.argmin(np.abs(np.asarray(poses["t"]) - reached[0]["stamp"])))
    box = next(o for o in truth["targets"] if o["kind"] == "fruit_box")
    assert abs(poses["x"][i] - box["centre"][0]) < 0.3  # the straight world's lane runs along +x
    assert [e["kind"] for e in events].count("pause_start") == 1
