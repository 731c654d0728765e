"""The thesis' "Input Seg" variant (issue 15): crop / not-crop masks, rows from the crop points,
obstacles from the whole cloud; the excess-green mask and a pluggable ONNX model."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from rowbag.config import RowsConfig
from rowbag.errors import ConfigError
from rowbag.perceive import RowDetector
from rowbag.perceive.vegetation import OnnxSegmenter, exg_mask
from rowbag.sim.obstacle_scenes import BODY_AT, approach_frames, build_scene, score
from rowbag.types import RowStatus

FOLIAGE = [(55, 120, 35), (75, 140, 45), (40, 95, 30), (95, 130, 50), (120, 150, 60)]  # simulator greens
NOT_CROP = [(105, 90, 60), (95, 70, 45), (120, 110, 100), (175, 205, 235), (10, 20, 5)]  # ground, trunk, box, sky, black


def test_exg_mask_separates_green_from_soil_wood_and_sky():
    rgb = np.array(FOLIAGE + NOT_CROP, np.uint8)
    assert exg_mask(rgb, 0.08, 60.0).tolist() == [True] * len(FOLIAGE) + [False] * len(NOT_CROP)
    img = rgb[None].repeat(4, axis=0)  # an image gives an image-shaped mask
    assert exg_mask(img, 0.08, 60.0).shape == img.shape[:2]
    assert exg_mask(np.zeros((0, 3), np.uint8), 0.08, 60.0).shape == (0,)


def _frame(body="box_0.30"):
    scene = build_scene(body, "none", seed=3)
    (f,) = list(approach_frames(scene, "d435", start=BODY_AT - 3.0, stop=BODY_AT - 3.0))
    return scene, f


def test_exg_rows_from_crop_points_obstacles_from_the_whole_cloud():
    scene, f = _frame()
    off = RowDetector(RowsConfig()).detect(f.xyz, f.sensor_to_base, f.stamp)
    seg = RowDetector(RowsConfig(input_seg="exg")).detect(f.xyz, f.sensor_to_base, f.stamp, rgb=f.rgb)
    assert off.status is RowStatus.OK and seg.status is RowStatus.OK
    assert abs(seg.left.y(2.0) - off.left.y(2.0)) < 0.15 and abs(seg.right.y(2.0) - off.right.y(2.0)) < 0.15
    assert score(scene, f, seg.obstacles).hit  # the grey box is not crop, but still an obstacle


def test_rows_see_only_the_crop_mask():
    _, f = _frame()
    det = RowDetector(RowsConfig(input_seg="exg"))
    t = f.sensor_to_base
    y_base = (f.xyz @ t[:3, :3].T + t[:3, 3])[:, 1]
    res = det.detect(f.xyz, t, f.stamp, crop=y_base < 0)  # the left row is masked out
    assert res.status is RowStatus.ONE_SIDE
    assert RowDetector(RowsConfig()).detect(f.xyz, t, f.stamp, crop=y_base < 0).status is RowStatus.OK  # off: ignored


def test_bad_input_seg_config_is_a_config_error():
    with pytest.raises(ConfigError, match="rows.input_seg"):
        RowDetector(RowsConfig(input_seg="cnn"))
    with pytest.raises(ConfigError, match="rows.seg_model"):
        RowDetector(RowsConfig(input_seg="onnx"))


def _green_model(path, threshold=0.08):
    """A 1x1 convolution: class 1 score = 2G - R - B - threshold (R + G + B), class 0 = 0."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    t = threshold
    w = np.array([[[[0.0]], [[0.0]], [[0.0]]], [[[-1 - t]], [[2 - t]], [[-1 - t]]]], np.float32)  # (2, 3, 1, 1)
    graph = helper.make_graph(
        [helper.make_node("Conv", ["image", "w"], ["scores"])], "green",
        [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, None, None])],
        [helper.make_tensor_value_info("scores", TensorProto.FLOAT, [1, 2, None, None])],
        [numpy_helper.from_array(w, "w")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))
    return path


def test_onnx_segmenter_runs_a_model_given_by_path(tmp_path):
    pytest.importorskip("onnxruntime")
    model = _green_model(tmp_path / "green.onnx")
    img = np.zeros((48, 64, 3), np.uint8)
    img[:, :32] = FOLIAGE[0]
    img[:, 32:] = NOT_CROP[0]
    mask = OnnxSegmenter(model, (32, 24), crop_class=1).mask(img)
    assert mask.shape == (48, 64) and mask[:, :30].all() and not mask[:, 34:].any()
    assert not OnnxSegmenter(model, (32, 24), crop_class=0).mask(img)[:, :30].any()


def test_onnx_input_seg_on_a_depth_image(tmp_path):
    pytest.importorskip("onnxruntime")
    scene = build_scene("box_0.30", "none", seed=3)
    (f,) = list(approach_frames(scene, "d435", start=BODY_AT - 3.0, stop=BODY_AT - 3.0))
    rgb, depth, intr = f.image
    cfg = RowsConfig(input_seg="onnx", seg_model=str(_green_model(tmp_path / "green.onnx")), seg_input_size=[160, 90])
    res = RowDetector(cfg).detect_depth(depth, intr, f.sensor_to_base, rgb=rgb.rgb)
    exg = RowDetector(dataclasses.replace(cfg, input_seg="exg")).detect_depth(depth, intr, f.sensor_to_base, rgb=rgb.rgb)
    assert res.status is RowStatus.OK and score(scene, f, res.obstacles).hit
    assert abs(res.left.y(2.0) - exg.left.y(2.0)) < 0.05  # the model is the exg rule
