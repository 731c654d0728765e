"""Replay (issue 15): a 0.25 m box on the lane among tall grass blades, approached by a scripted
driver and recorded by the simulator, replayed by rowbag: obstacle points in >= 90 % of the
frames that see the box within 4 m, and the command slows or steers away from it once it is in
the NMPC's reach (compared with the same replay with the NMPC blind to obstacles)."""

from __future__ import annotations

import csv
import json

import numpy as np

from rowbag.config import Config
from rowbag.replay import replay_bag
from rowbag.sim.obstacle_scenes import build_scene
from rowbag.sim.simulate import SimOptions, simulate


def test_replayed_low_box_among_grass_gives_obstacles_and_a_reaction(tmp_path):
    scene = build_scene("box_0.25", "tall_grass", seed=2)
    box = scene.body
    cfg = Config()
    # scripted approach from -1.5 m to ~1.3 m before the box's near face (0.4 m/s, 10 Hz)
    opts = SimOptions(world="straight", sensor="vlp16", driver="scripted", duration=18.0, targets=0, seed=2)
    res = simulate(opts, cfg, tmp_path / "box.mcap", world=scene.world)
    truth = json.loads(res.truth.read_text())
    replay_bag(res.mcap, tmp_path / "out", cfg, timings=False, progress=False, mcap=False)
    with open(tmp_path / "out" / "frames.csv") as f:
        rows = list(csv.DictReader(f))
    t0 = truth["start_time"]
    pt, px = np.asarray(truth["poses"]["t"]), np.asarray(truth["poses"]["x"])
    near_face = box.centre[0] - box.size[0] / 2
    gap = near_face - np.interp([float(r["t"]) + t0 for r in rows], pt, px)
    n_obs = np.array([int(r["n_obstacles"]) for r in rows])
    v = np.array([float(r["v_cmd"]) for r in rows])
    w = np.array([float(r["w_cmd"]) for r in rows])
    seen = (gap <= 4.0) & (gap >= 2.3)  # the VLP-16's lowest beam sees the box's top from ~2.2 m
    assert seen.sum() >= 20
    assert np.mean(n_obs[seen] > 0) >= 0.9
    # the reaction, against the same replay with the NMPC blind to obstacles: while the box is
    # within the NMPC's reach (1.2-2.3 m; the obstacle memory holds it once the lowest beam
    # passes over it) the command slows or steers differently, and only then
    blind_cfg = cfg.replace(nmpc={"max_obstacles": 0})
    replay_bag(res.mcap, tmp_path / "blind", blind_cfg, timings=False, progress=False, mcap=False)
    with open(tmp_path / "blind" / "frames.csv") as f:
        blind = list(csv.DictReader(f))
    assert [r["t"] for r in blind] == [r["t"] for r in rows]
    vb = np.array([float(r["v_cmd"]) for r in blind])
    wb = np.array([float(r["w_cmd"]) for r in blind])
    react = (v < vb - 0.05) | (np.abs(w - wb) > 0.05)
    near = gap < 2.3
    assert near.sum() >= 10
    assert react[near].mean() >= 0.3
    assert not react[gap > 5.0].any()  # before the box is in reach the two agree
