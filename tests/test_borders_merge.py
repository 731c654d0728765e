"""Step "remaining contours united with the closest one": ``borders._merge_into_extremes``
against a brute-force nearest-pair reference."""

import cv2
import numpy as np
import pytest

from rowbag.perceive import borders
from rowbag.perceive.grid import contours


def brute_force_members(outlines: list[np.ndarray], order: np.ndarray) -> dict[str, list[int]]:
    def gap(a: np.ndarray, b: np.ndarray) -> float:
        return float(np.sqrt(((a[:, None, :] - b[None, :, :]) ** 2).sum(axis=2)).min())

    members = {borders.LEFT: [int(order[0])], borders.RIGHT: [int(order[-1])]}
    rest = [int(k) for k in order[1:-1]]
    while rest:
        gaps = {(k, s): gap(outlines[k], np.vstack([outlines[m] for m in members[s]]))
                for k in rest for s in (borders.LEFT, borders.RIGHT)}
        k, side = min(gaps, key=lambda ks: (gaps[ks], ks))
        members[side].append(k)
        rest.remove(k)
    return members


@pytest.mark.parametrize("seed", range(25))
def test_merge_matches_brute_force_nearest_pairs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = (rng.random((int(rng.integers(30, 100)), int(rng.integers(30, 160)))) < 0.006).astype(np.uint8) * 255
    grid = cv2.dilate(grid, np.ones((int(rng.integers(1, 5)),) * 2, np.uint8))  # blobs, not only dots
    outlines, _ = contours(grid)
    if len(outlines) < 3:
        pytest.skip("fewer than three contours")
    order = rng.permutation(len(outlines))
    got = borders._merge_into_extremes([np.array([k]) for k in range(len(outlines))], outlines, order)
    want = brute_force_members(outlines, order)
    assert got.left.tolist() == sorted(want[borders.LEFT])
    assert got.right.tolist() == sorted(want[borders.RIGHT])
    assert got.how == "many"
