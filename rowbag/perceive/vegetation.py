"""Crop / not-crop masks for the thesis' "Input Seg" variant (5.2.1, last paragraph).

With ``rows.input_seg`` on, RGB-D input is segmented first: the row borders are built from the
crop points only, obstacles from the whole cloud (``RowDetector``). Two segmenters:

- ``exg``: no model. The excess-green index of the chromatic coordinates,
  ExG = (2G - R - B) / (R + G + B), above ``rows.exg_threshold`` and brighter than
  ``rows.exg_min_brightness`` (R + G + B), on points with a valid depth (a cloud's points are
  the valid pixels; for an image, the depth image's finite pixels). Per point or per pixel, two
  OpenCV passes.
- ``onnx``: a segmentation model given by path (``rows.seg_model``), run with onnxruntime (the
  optional extra ``rowbag[seg]``) on the colour image resized to ``rows.seg_input_size``
  (NCHW float32 RGB in [0, 1]); the output is per-class scores (N, C, H, W) or class ids
  (N, H, W); crop pixels are those of class ``rows.seg_crop_class``, resized back (nearest).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from rowbag.config import RowsConfig
from rowbag.errors import ConfigError, InputError

INPUT_SEG = ("off", "exg", "onnx")


def exg_mask(rgb: np.ndarray, threshold: float, min_brightness: float) -> np.ndarray:
    """Bool mask of green pixels / points; ``rgb`` (..., 3) uint8, mask of shape ``rgb.shape[:-1]``."""
    shape = rgb.shape[:-1]
    px = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1, 1, 3)
    if px.shape[0] == 0:
        return np.zeros(shape, bool)
    # (2G - R - B - threshold (R + G + B), R + G + B): one OpenCV matrix pass over float32 pixels
    t = float(threshold)
    m = np.array([[-1.0 - t, 2.0 - t, -1.0 - t], [1.0, 1.0, 1.0]], np.float32)
    out = cv2.transform(px.astype(np.float32), m)
    ok = cv2.inRange(out, (1e-6, float(min_brightness)), (np.inf, np.inf))
    return (ok.reshape(-1) != 0).reshape(shape)


class OnnxSegmenter:
    """A crop-segmentation model in ONNX format (onnxruntime, CPU)."""

    def __init__(self, path: str | Path, input_size: tuple[int, int], crop_class: int) -> None:
        try:
            import onnxruntime as ort
        except ImportError:
            raise ConfigError("rows.input_seg 'onnx' needs onnxruntime: pip install 'rowbag[seg]'") from None
        path = Path(path)
        if not path.is_file():
            raise InputError(f"segmentation model not found: {path}")
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = 1
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types
            raise InputError(f"segmentation model {path}: {str(exc).splitlines()[0]}") from None
        self.input = self.session.get_inputs()[0].name
        self.width, self.height = int(input_size[0]), int(input_size[1])
        self.crop_class = int(crop_class)

    def mask(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W) bool crop mask of an (H, W, 3) uint8 RGB image."""
        h, w = rgb.shape[:2]
        x = cv2.resize(rgb, (self.width, self.height), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0
        out = self.session.run(None, {self.input: x.transpose(2, 0, 1)[None]})[0]
        out = np.asarray(out)
        if out.ndim == 4:  # (N, C, H, W) scores
            labels = out[0].argmax(axis=0)
        elif out.ndim == 3:  # (N, H, W) class ids
            labels = out[0]
        else:
            raise InputError(f"segmentation model output has shape {out.shape}, expected (N, C, H, W) or (N, H, W)")
        crop = (labels == self.crop_class).astype(np.uint8)
        return cv2.resize(crop, (w, h), interpolation=cv2.INTER_NEAREST).astype(bool)


def check_config(cfg: RowsConfig) -> None:
    if cfg.input_seg not in INPUT_SEG:
        raise ConfigError(f"config key 'rows.input_seg' must be one of {list(INPUT_SEG)}")
    if cfg.input_seg == "onnx" and not cfg.seg_model:
        raise ConfigError("config key 'rows.seg_model' must name an ONNX file when rows.input_seg is 'onnx'")
    if len(cfg.seg_input_size) != 2 or min(cfg.seg_input_size) < 1:
        raise ConfigError("config key 'rows.seg_input_size' must be [width, height] >= 1")
