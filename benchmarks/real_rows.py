"""Row detection on REAL recordings, against what is known about their rows. Prints JSON.

    python benchmarks/real_rows.py                      # the recordings under ../shared/field/
    python benchmarks/real_rows.py --bag run.mcap --left 1.0 --right -1.1 [--slope-deg 0]

Each recording is replayed (open loop) with the default configuration and the ``VARIANTS``
beside it (``rows.tracking: off``, points ahead of the sensor only), and scored per frame against the recording's known rows: border
direction (deg from the rover's x axis), lane-facing border offsets at x = 0 (m, left +), and
the command the NMPC would have given (the platforms drove straight along the row). Figures:
fraction of frames with usable lines, median / p95 absolute slope error, median absolute
offset error, frame-to-frame slope jitter (std of the change, deg), width drift (max - min, m)
and the |w_cmd| range over the frames the mission commands (``waiting_frames``: those it waits
for a confident row direction). Recordings that are absent are skipped (a user's machine has no
../shared).

``turned``: the same real frames as a rover turned in the row would see them (the clouds rotated
about base_link's z by ``TURNS_DEG``, the known rows with them): the row detector alone (default
configuration, frames in order, no odometry), per turn: usable fraction, the slope / offset
errors against the turned rows, and the track's median / max confidence (lines below
``rows.min_confidence`` neither start the mission nor are driven for long). A rover enters rows
and recovers from disturbances turned by 10-20 deg; the recordings at hand all drove straight.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from rowbag.config import Config  # noqa: E402

FIELD = Path(__file__).resolve().parents[2] / "shared" / "field"
USABLE = {"ok", "one_side", "predicted"}


@dataclasses.dataclass(frozen=True)
class KnownRows:
    """What is known about a recording's rows, in base_link (hand-measured, see its README)."""

    left: float  # m, lane-facing canopy face of the left row at x = 0
    right: float  # m, of the right row (negative)
    slope_deg: float = 0.0  # row direction from base_link x
    note: str = ""


# ../shared/field/lfuji/README.md: faces y = +1.03 / -0.98 m (+-0.1), rows along x within +-3 deg
KNOWN = {"lfuji/lfuji_vlp16.mcap": KnownRows(1.03, -0.98, 0.0, "LFuji apple orchard, VLP-16 spin axis along the row")}
TARGETS = {"usable_fraction": (">=", 0.90), "slope_err_median_deg": ("<=", 3.0), "slope_err_p95_deg": ("<=", 7.0),
           "offset_err_median_m": ("<=", 0.10), "w_cmd_abs_max": ("<=", 0.15)}


# the default, the thesis' per-frame pipeline on the same crop, and both seeing only ahead of the
# sensor (min_x 0: rowbag's default before row tracking)
VARIANTS = {"default": {}, "tracking_off": {"tracking": "off"},
            "tracking_off_front_only": {"tracking": "off", "min_x": 0.0},
            "tracking_on_front_only": {"min_x": 0.0}}


def _floats(rows: list[dict[str, str]], key: str) -> np.ndarray:
    return np.array([float(r[key]) if r[key] not in ("", None) else math.nan for r in rows])


def score(frames: list[dict[str, str]], known: KnownRows) -> dict:
    status = [r["row_status"] for r in frames]
    usable = np.array([s in USABLE for s in status])
    slopes, offsets = [], []
    for a_key, b_key, want in (("a_l", "b_l", known.left), ("a_r", "b_r", known.right)):
        a, b = _floats(frames, a_key), _floats(frames, b_key)
        ang = np.degrees(np.arctan(a))
        slopes.append(np.where(usable, np.abs(ang - known.slope_deg), np.nan))
        offsets.append(np.where(usable, np.abs(b - want), np.nan))
    se, oe = np.concatenate(slopes), np.concatenate(offsets)
    se, oe = se[np.isfinite(se)], oe[np.isfinite(oe)]
    ang_l = np.degrees(np.arctan(_floats(frames, "a_l")))
    jitter = np.diff(ang_l[usable]) if usable.sum() > 2 else np.array([])
    width = _floats(frames, "width")[usable]
    # |w_cmd| over the frames the mission commands: waiting for confident lines is w = 0 by design
    waiting = np.array([r["mission_state"] == "waiting" for r in frames], bool)
    w_signed = _floats(frames, "w_cmd")[~waiting]
    w_cmd = np.abs(w_signed)
    conf = _floats(frames, "row_confidence")
    out = {
        "frames": len(frames),
        "usable_fraction": round(float(usable.mean()), 3) if frames else 0.0,
        "status_counts": {s: status.count(s) for s in sorted(set(status))},
        "slope_err_median_deg": round(float(np.median(se)), 2) if se.size else None,
        "slope_err_p95_deg": round(float(np.percentile(se, 95)), 2) if se.size else None,
        "offset_err_median_m": round(float(np.median(oe)), 3) if oe.size else None,
        "slope_jitter_deg": round(float(np.std(jitter)), 2) if jitter.size else None,
        "width_drift_m": round(float(np.ptp(width)), 3) if width.size else None,
        "width_range_m": [round(float(width.min()), 3), round(float(width.max()), 3)] if width.size else None,
        "w_cmd_abs_max": round(float(np.nanmax(w_cmd)), 3) if w_cmd.size else None,
        "w_cmd_range": [round(float(np.nanmin(w_signed)), 3), round(float(np.nanmax(w_signed)), 3)] if w_cmd.size else None,
        "waiting_frames": int(waiting.sum()),  # the mission waits (v = w = 0) for a confident row direction
        "confidence_median": round(float(np.nanmedian(conf)), 3) if np.isfinite(conf).any() else None,
    }
    out["targets_met"] = {k: (out[k] is not None and (out[k] >= v if op == ">=" else out[k] <= v))
                          for k, (op, v) in TARGETS.items()}
    return out


TURNS_DEG = (-20.0, -10.0, 0.0, 10.0, 20.0)


def bag_clouds(bag: Path, cfg: Config) -> tuple[list[tuple[float, np.ndarray]], np.ndarray]:
    """The bag's clouds (stamp, sensor-frame xyz) and its base_link <- sensor transform."""
    from rowbag.io.decode import pointcloud2_to_xyz_cloud, tf_to_transforms
    from rowbag.io.reader import open_bag
    from rowbag.io.roles import detect_roles
    from rowbag.io.tf import TfTree, sensor_to_base

    tree, clouds, frame = TfTree(), [], ""
    with open_bag(bag) as b:
        roles = detect_roles(b.topics, cfg.topics)
        for m in b.messages([t for t in (roles.cloud, roles.tf_static, roles.tf) if t]):
            if m.topic == roles.cloud:
                c = pointcloud2_to_xyz_cloud(m.msg)
                clouds.append((c.stamp, c.xyz))
                frame = c.frame_id
            else:
                for t in tf_to_transforms(m.msg, static=m.topic == roles.tf_static):
                    tree.add(t)
    return clouds, sensor_to_base(tree, frame, cfg.frames)


def turned(bag: Path, known: KnownRows) -> dict:
    """Row detection on the frames rotated by each of ``TURNS_DEG`` (see the module doc)."""
    from rowbag.geometry import pose_matrix
    from rowbag.perceive import RowDetector

    cfg = Config()
    clouds, t = bag_clouds(bag, cfg)
    out = {}
    for deg in TURNS_DEG:
        d = math.radians(deg)
        rot = pose_matrix(0.0, 0.0, 0.0, 0.0, 0.0, d)
        det = RowDetector(cfg.rows)
        slopes, offsets, usable, conf = [], [], 0, []
        for stamp, xyz in clouds:
            r = det.detect(xyz, rot @ t, stamp)
            conf.append(r.confidence)
            if not (r.status.value in USABLE and r.left is not None and r.right is not None):
                continue
            usable += 1
            for line, face in ((r.left, known.left), (r.right, known.right)):
                slopes.append(abs(math.degrees(math.atan(line.a)) - known.slope_deg - deg))
                # the turned face line y = tan(d) x + face / cos(d); offset error perpendicular to it
                offsets.append(abs(line.b - face / math.cos(d)) * math.cos(d))
        se, oe = np.array(slopes), np.array(offsets)
        out[f"{deg:+g}"] = {
            "usable_fraction": round(usable / len(clouds), 3) if clouds else 0.0,
            "slope_err_median_deg": round(float(np.median(se)), 2) if se.size else None,
            "slope_err_p95_deg": round(float(np.percentile(se, 95)), 2) if se.size else None,
            "offset_err_median_m": round(float(np.median(oe)), 3) if oe.size else None,
            # the track's confidence: the mission drives lines below rows.min_confidence slowly, and does not start on them
            "confidence_median": round(float(np.nanmedian(conf)), 3) if np.isfinite(conf).any() else None,
            "confidence_max": round(float(np.nanmax(conf)), 3) if np.isfinite(conf).any() else None,
        }
    return out


def replay_frames(bag: Path, cfg: Config) -> list[dict[str, str]]:
    from rowbag.replay import replay_bag

    with tempfile.TemporaryDirectory() as tmp:
        replay_bag(bag, Path(tmp), cfg, timings=False, mcap=False, progress=False, pipeline="off")
        with open(Path(tmp) / "frames.csv", newline="") as f:
            return list(csv.DictReader(f))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", type=Path, help="a recording with known rows (with --left/--right)")
    ap.add_argument("--left", type=float)
    ap.add_argument("--right", type=float)
    ap.add_argument("--slope-deg", type=float, default=0.0)
    args = ap.parse_args()
    if args.bag is not None:
        if args.left is None or args.right is None:
            ap.error("--bag needs --left and --right")
        recordings = {str(args.bag): (args.bag, KnownRows(args.left, args.right, args.slope_deg))}
    else:
        recordings = {name: (FIELD / name, k) for name, k in KNOWN.items()}
    report: dict = {"targets": {k: f"{op} {v}" for k, (op, v) in TARGETS.items()}, "recordings": {}}
    for name, (path, known) in recordings.items():
        if not path.exists():
            report["recordings"][name] = {"skipped": f"{path} not found"}
            continue
        entry: dict = {"known": dataclasses.asdict(known)}
        for label, rows in VARIANTS.items():
            cfg = Config()
            cfg = dataclasses.replace(cfg, rows=dataclasses.replace(cfg.rows, **rows))
            entry[label] = score(replay_frames(path, cfg), known)
        entry["turned"] = turned(path, known)
        report["recordings"][name] = entry
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
