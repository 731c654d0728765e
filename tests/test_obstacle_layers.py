"""``obstacles.body_layers``: per-body lowest / highest voxel layer, against a per-voxel loop."""

import cv2
import numpy as np
import pytest

from rowbag.perceive import obstacles
from rowbag.perceive.grid import occupancy_grid


def reference_layers(index: np.ndarray, shape: tuple[int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n, labels, _, _ = cv2.connectedComponentsWithStats(occupancy_grid(index, shape), connectivity=8, ltype=cv2.CV_32S)
    labels = labels.ravel()
    bottom, top = np.full(n, shape[2], np.int64), np.full(n, -1, np.int64)
    for v in index.tolist():
        cell, layer = divmod(v, shape[2])
        b = labels[cell]
        bottom[b], top[b] = min(bottom[b], layer), max(top[b], layer)
    return labels, bottom, top


@pytest.mark.parametrize("seed", range(40))
def test_body_layers_match_a_per_voxel_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    shape = (int(rng.integers(1, 25)), int(rng.integers(1, 25)), int(rng.integers(1, 10)))
    size = int(rng.integers(1, np.prod(shape) // 3 + 2))
    index = rng.choice(np.prod(shape), size=size, replace=False)  # unsorted on purpose
    labels, bottom, top = reference_layers(index, shape)
    got_bottom, got_top = obstacles.body_layers(index, shape[2], labels, labels.max() + 1)
    np.testing.assert_array_equal(got_bottom, bottom)
    np.testing.assert_array_equal(got_top, top)


def test_solid_bodies_keeps_a_tall_post_and_drops_a_blade_tip() -> None:
    shape = (20, 20, 12)
    post = [(5 * 20 + 5) * 12 + z for z in range(8)]  # one cell, 8 layers
    blade = [(15 * 20 + 15) * 12 + 6]  # one voxel
    index = np.array(blade + post, np.int64)
    keep = obstacles.solid_bodies(index, shape, min_extent=6, min_rise=6)
    assert keep.tolist() == [False] + [True] * 8


def reference_solid(index: np.ndarray, shape: tuple[int, int, int], min_extent: int, min_rise: int) -> np.ndarray:
    """``solid_bodies`` with OpenCV's component statistics for the bounding boxes (its first form)."""
    n, labels, stats, _ = cv2.connectedComponentsWithStats(occupancy_grid(index, shape), connectivity=8, ltype=cv2.CV_32S)
    labels, bottom, top = reference_layers(index, shape)
    extent = np.maximum(stats[:, cv2.CC_STAT_WIDTH], stats[:, cv2.CC_STAT_HEIGHT])
    solid = (extent >= min_extent) | (top - bottom + 1 >= min_rise)
    return solid[labels[index // shape[2]]]


@pytest.mark.parametrize("seed", range(40))
def test_solid_bodies_match_opencv_component_statistics(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    shape = (int(rng.integers(1, 40)), int(rng.integers(1, 40)), int(rng.integers(1, 10)))
    size = int(rng.integers(1, np.prod(shape) // 4 + 2))
    index = rng.choice(np.prod(shape), size=size, replace=False)
    if seed % 2:
        index = np.sort(index)  # the pipeline's voxels come sorted
    extent, rise = int(rng.integers(2, 8)), int(rng.integers(2, 8))
    want = reference_solid(index, shape, extent, rise)
    np.testing.assert_array_equal(obstacles.solid_bodies(index, shape, extent, rise), want)
