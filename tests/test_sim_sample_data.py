"""The committed sample corpus: present, within budget, valid truth, the scenarios it promises."""

from __future__ import annotations

import json

import numpy as np
import pytest

from tests.conftest import SAMPLE_DATA, validate_against

RUNS = ("straight_d435_fruitbox", "curved_d435", "pergola_d455_gps", "straight_vlp16")


def _truth(name: str) -> dict:
    path = SAMPLE_DATA / f"{name}.truth.json"
    if not path.is_file():
        pytest.fail(f"{path} missing: run python sample_data/regenerate.py")
    return json.loads(path.read_text())


def test_corpus_within_budget():
    total = sum(f.stat().st_size for f in SAMPLE_DATA.rglob("*") if f.is_file())
    assert total <= 40 * 1000 * 1000
    assert all((SAMPLE_DATA / f"{n}.mcap").is_file() for n in RUNS)


@pytest.mark.parametrize("name", RUNS)
def test_truth_valid_and_whole_row_driven(name):
    truth = _truth(name)
    validate_against(truth, "truth.schema.json")
    lane = np.array(next(ln for ln in truth["lanes"] if ln["name"] == truth["drive_lane"])["world"])
    length = float(np.sum(np.linalg.norm(np.diff(lane, axis=0), axis=1)))
    xy = np.column_stack([truth["poses"]["x"], truth["poses"]["y"]])
    dist_to_start = np.linalg.norm(xy - lane[0], axis=1).min()
    dist_to_end = np.linalg.norm(xy - lane[-1], axis=1).min()
    assert length >= 15.0 and dist_to_start < 1.5 and dist_to_end < 1.5
    assert truth["collisions"] == []


def test_scenarios():
    fruit = _truth("straight_d435_fruitbox")
    assert [t["kind"] for t in fruit["targets"]] == ["fruit_box", "fruit_box", "decoy_box"]
    assert "/camera/color/image_raw/compressed" in fruit["messages"] and "/camera/depth/color/points" in fruit["messages"]
    pergola = _truth("pergola_d455_gps")
    assert np.mean(pergola["gps"]["degraded"]) > 0.5 and -1 in pergola["gps"]["status"]
    err = np.hypot(pergola["gps"]["error_east"], pergola["gps"]["error_north"])
    assert np.median(err) > 0.2
    open_run = _truth("straight_vlp16")
    assert set(open_run["gps"]["status"]) == {2} and "/velodyne_points" in open_run["messages"]
    assert _truth("curved_d435")["scenario"]["world"] == "curved"


def test_bag_reader_lists_topics_and_rates():
    from rowbag.io.reader import open_bag

    with open_bag(SAMPLE_DATA / "straight_vlp16.mcap") as bag:
        rates = {name: info.rate_hz for name, info in bag.topics.items()}
        assert bag.format == "mcap-ros2" and abs(bag.duration - 38.0) < 1e-6
    assert bag.topics["/velodyne_points"].msgtype == "sensor_msgs/msg/PointCloud2"
    expected = {"/velodyne_points": 5.0, "/gps/fix": 5.0, "/odometry/filtered": 50.0, "/tf": 50.0, "/cmd_vel": 10.0}
    for topic, hz in expected.items():
        assert abs(rates[topic] - hz) < 0.1, topic
