"""Tall grass in the crop band is not a row (``rows.crop_column_min_top``, opt-in).

Grass to ~0.7 m reaches above ``rows.crop_min_height`` (0.55 m); in the lane it becomes border
cells and pulls the borders in or gets one rejected. With the option a crop cell needs a voxel
at least ``crop_column_min_top`` high in its column (or one within ``crop_column_reach``), which
a canopy or trunk has and grass has not.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.perceive import RowDetector
from rowbag.types import RowStatus
from tests.synthetic_rows import D435_QUARTER, Box, Scene, Wall, d435_cloud, vineyard, vlp16_cloud

WIDTH = 2.5
SEEDS = (0, 3)
COLUMN = RowsConfig(crop_column_min_top=0.8)  # with the default reach (0.2 m)


def tall_grass_scene(seed: int, patches: int = 10, blades: int = 30) -> Scene:
    """Patches of blades (3 x 1 cm, 0.55-0.72 m tall) 0.3-0.75 m inside either canopy wall (beyond
    ``crop_column_reach`` of it)."""
    rng = np.random.default_rng(seed)
    boxes = []
    for _ in range(patches):
        cx, cy = rng.uniform(1.2, 4.0), rng.choice([-1.0, 1.0]) * rng.uniform(0.6, 0.8)
        for _ in range(blades):
            x, y = cx + rng.normal(0.0, 0.12), cy + rng.normal(0.0, 0.04)
            boxes.append(Box((x, y, 0.0), (x + 0.03, y + 0.01, rng.uniform(0.55, 0.72))))
    return vineyard(width=WIDTH, boxes=tuple(boxes))


def cloud(scene: Scene, sensor: str) -> tuple[np.ndarray, np.ndarray]:
    return d435_cloud(scene, intr=D435_QUARTER) if sensor == "d435" else vlp16_cloud(scene)


def border_errors(cfg: RowsConfig, xyz: np.ndarray, t: np.ndarray) -> tuple[float, float] | None:
    """(largest |offset| error at x = 2.5 m, largest |slope| in deg) of the two borders; None
    when a border was rejected."""
    res = RowDetector(cfg).detect(xyz, t, 0.0)
    if res.status is not RowStatus.OK:
        return None
    off = max(abs(res.left.y(2.5) - WIDTH / 2), abs(res.right.y(2.5) + WIDTH / 2))
    slope = max(abs(math.degrees(math.atan(res.left.a))), abs(math.degrees(math.atan(res.right.a))))
    return off, slope


@pytest.mark.parametrize("sensor", ["d435", "vlp16"])
def test_tall_grass_beside_the_canopy_does_not_pull_the_borders(sensor):
    on, off = COLUMN, RowsConfig()
    assert off.crop_column_min_top == 0.0  # opt-in: the default is the band alone
    bare = border_errors(on, *cloud(vineyard(width=WIDTH), sensor))
    harmed = 0
    for seed in SEEDS:
        xyz, t = cloud(tall_grass_scene(seed), sensor)
        got = border_errors(on, xyz, t)
        # the borders of the same row without grass (voxel quantisation), to the millimetre
        assert got is not None
        assert got[0] == pytest.approx(bare[0], abs=0.002) and got[1] == pytest.approx(bare[1], abs=0.2)
        without = border_errors(off, xyz, t)
        harmed += without is None or without[0] > bare[0] + 0.003
    # without the column test the camera's dense view of the grass rejects a border or moves it
    # (the VLP-16's few rings on it are outliers to the robust fit)
    assert harmed >= 1 or sensor == "vlp16"
    # tracking off stays the thesis' per-frame pipeline: no column test
    thesis = dataclasses.replace(COLUMN, tracking="off")
    assert border_errors(thesis, xyz, t) == border_errors(RowsConfig(tracking="off"), xyz, t)


def test_a_low_box_in_the_lane_is_no_row_but_still_an_obstacle():
    box = Box((2.0, -0.3, 0.0), (2.4, 0.3, 0.6))  # 0.6 m fruit-box stack on the lane centre
    xyz, t = d435_cloud(vineyard(width=WIDTH, boxes=(box,)), intr=D435_QUARTER)
    res = RowDetector(COLUMN).detect(xyz, t, 0.0)
    assert res.status is RowStatus.OK
    assert res.left.y(2.2) == pytest.approx(WIDTH / 2, abs=0.03) and res.right.y(2.2) == pytest.approx(-WIDTH / 2, abs=0.03)
    on_box = (res.obstacles[:, 0] > 1.9) & (res.obstacles[:, 0] < 2.5) & (np.abs(res.obstacles[:, 1]) < 0.4)
    assert on_box.any()


def test_a_canopy_lower_than_the_column_top_needs_the_test_off():
    """Rows lower than ``crop_column_min_top`` (young vines, low crops) are not seen with it: the
    default (0) sees them."""
    low = Scene(tuple(Wall(w.line, z_lo=0.4, z_hi=0.7) for w in vineyard(width=WIDTH).walls))
    xyz, t = d435_cloud(low, intr=D435_QUARTER)
    assert RowDetector(COLUMN).detect(xyz, t, 0.0).status is not RowStatus.OK
    res = RowDetector(RowsConfig()).detect(xyz, t, 0.0)
    assert res.status is RowStatus.OK
    assert res.left.y(2.5) == pytest.approx(WIDTH / 2, abs=0.03)
