"""PNG plots of evaluate (matplotlib, Agg backend, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

_META = {"Software": None}  # no version string in the file: byte-identical across runs


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=110, metadata=_META)
    plt.close(fig)


def plot_track(path: Path, runs: list[tuple[str, dict[str, Any]]], offset: float = 0.0, half_width: float = 0.0,
               vineyard: Any = None, lane_bounds: tuple[float, float] | None = None) -> None:
    """Top: the tracks in UTM (equal axes) with the rows they were scored against, the surveyed
    vines and vine rows. Bottom: each pass in its row's frame (station, lateral offset) with the
    cross-row axis exaggerated, so a weave of centimetres is visible, with the row centre, the
    desired path, the lane's bounds (shaded), the free space's borders (± half the row width) and
    the surveyed vine rows."""
    rows = [s["row"] for _, s in runs if s.get("row") is not None]
    ref = rows[0] if rows else None
    e0, n0 = ref.start if ref is not None else (0.0, 0.0)
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 9), gridspec_kw={"height_ratios": [3, 2]})
    if vineyard is not None:
        for r in vineyard.rows:
            ax.plot(r.vines[:, 0] - e0, r.vines[:, 1] - n0, "o", ms=3, color="darkgreen")
            ax.plot(r.line.points[:, 0] - e0, r.line.points[:, 1] - n0, "-", lw=1, color="darkgreen", alpha=0.6)
    drawn = set()
    for row in rows:
        if row.name in drawn:
            continue
        drawn.add(row.name)
        pts = row.points
        ax.plot(pts[:, 0] - e0, pts[:, 1] - n0, "k-", lw=1.5, label="row centre" if len(drawn) == 1 else None)
        if offset:
            d = row.offset(offset).points
            ax.plot(d[:, 0] - e0, d[:, 1] - n0, "g--", lw=1, label="desired path" if len(drawn) == 1 else None)
    for name, s in runs:
        en, inw = s["en"], s["in_window"]
        ax.plot(en[:, 0] - e0, en[:, 1] - n0, ".", ms=1.5, color="0.7")
        ax.plot(np.where(inw, en[:, 0] - e0, np.nan), np.where(inw, en[:, 1] - n0, np.nan), "-", lw=1, label=name)
        bx.plot(np.where(inw, s["along"], np.nan), np.where(inw, s["lateral"], np.nan), "-", lw=1, label=name)
    zone = ref.zone.label if ref is not None else ""
    ax.set_xlabel(f"easting - {e0:.1f} [m] (UTM {zone})")
    ax.set_ylabel(f"northing - {n0:.1f} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=6, loc="best")
    ax.set_title("GPS track vs rows")
    bx.axhline(0.0, color="k", lw=1.5, label="row centre")
    if offset:
        bx.axhline(offset, color="g", ls="--", lw=1, label="desired path")
    if lane_bounds is not None:
        bx.axhspan(*lane_bounds, color="g", alpha=0.08, lw=0, label="lane (borders moved in by the safety margin)")
    if half_width > 0:
        for k, y in enumerate((-half_width, half_width)):
            bx.axhline(y, color="darkgreen", lw=2, alpha=0.5, label="free-space borders" if k == 0 else None)
    extent = half_width
    if vineyard is not None:
        driven = {s["row"].name for _, s in runs if s.get("row") is not None}
        widths = [g.width for g in vineyard.gaps if g.name in driven]
        if widths:
            w2 = float(np.median(widths)) / 2.0
            for k, y in enumerate((-w2, w2)):
                bx.axhline(y, color="darkgreen", ls=":", lw=1.5, label="vine rows (survey)" if k == 0 else None)
            extent = max(extent, w2)
    if extent > 0:
        bx.set_ylim(-1.15 * extent, 1.15 * extent)
    bx.legend(fontsize=6, loc="upper right")
    bx.set_xlabel("station along the row [m] (direction of travel)")
    bx.set_ylabel("lateral offset [m] (left +, axis exaggerated)")
    bx.grid(True, alpha=0.3)
    bx.set_title("Passes in the row frame (cross-row axis exaggerated)")
    _save(fig, path)


def plot_lateral_error(path: Path, runs: list[tuple[str, dict[str, Any]]]) -> None:
    """Lateral error (left positive) w.r.t. the desired path along the row, per pass."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, s in runs:
        inw = s["in_window"]
        ax.plot(s["along"][inw], s["error"][inw], "-", lw=1, label=name)
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xlabel("station along the row [m]")
    ax.set_ylabel("lateral error [m] (left +)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title("Lateral error along the row")
    _save(fig, path)


def _spans(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """(start, end) times of the runs where ``mask`` holds."""
    edges = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return [(float(t[a]), float(t[max(b - 1, a)])) for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1))]


def plot_commands(path: Path, runs: list[tuple[str, dict[str, Any]]]) -> None:
    """Commanded (rowbag from a replay's frames.csv, recorded cmd_vel) vs actual (odometry) v and
    ω over time."""
    from rowbag.outputs.frames_csv import float_column, read_frames_csv

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for name, s in runs:
        frames = s.get("frames")
        if frames is not None and Path(frames).is_file():
            cols = read_frames_csv(frames)
            t = np.asarray(float_column(cols, "t"))
            source = np.asarray(cols.get("control_source", [""] * t.size))
            for kind, colour in (("pause", "orange"), ("fallback", "red")):
                for k, (a, b) in enumerate(_spans(t, source == kind)):
                    for ax in axes:
                        ax.axvspan(a, b, color=colour, alpha=0.15, lw=0,
                                   label=f"{name} {kind}" if k == 0 and ax is axes[0] else None)
            for ax, q in zip(axes, ("v", "w")):
                ax.plot(t, float_column(cols, f"{q}_cmd"), "-", lw=1, label=f"{name} rowbag")
                ax.plot(t, float_column(cols, f"{q}_rec_cmd"), ":", lw=1, label=f"{name} recorded cmd")
                ax.plot(t, float_column(cols, f"{q}_odom"), "-", lw=0.8, alpha=0.7, label=f"{name} odometry")
        else:
            for key, style, label in (("recorded_cmd", ":", "recorded cmd"), ("odom", "-", "odometry")):
                series = s.get(key)
                if series is not None:
                    axes[0].plot(series.t, series.v, style, lw=0.8, label=f"{name} {label}")
                    axes[1].plot(series.t, series.w, style, lw=0.8, label=f"{name} {label}")
    axes[0].set_ylabel("v [m/s]")
    axes[1].set_ylabel("ω [rad/s]")
    axes[1].set_xlabel("time since bag start [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0].set_title("Commanded vs actual")
    _save(fig, path)
