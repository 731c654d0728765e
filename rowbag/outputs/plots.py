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


def plot_track(path: Path, row: Any, desired: Any, runs: list[tuple[str, dict[str, Any]]]) -> None:
    """GPS tracks vs the row centre line and the desired path, in UTM (relative to the row start)."""
    e0, n0 = row.start
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.plot([row.start[0] - e0, row.end[0] - e0], [row.start[1] - n0, row.end[1] - n0], "k-", lw=2, label="row centre")
    if desired.start != row.start:
        ax.plot([desired.start[0] - e0, desired.end[0] - e0], [desired.start[1] - n0, desired.end[1] - n0],
                "g--", lw=1.5, label="desired path")
    for name, s in runs:
        en, inw = s["en"], s["in_window"]
        ax.plot(en[:, 0] - e0, en[:, 1] - n0, ".", ms=2, color="0.7")
        ax.plot(en[inw, 0] - e0, en[inw, 1] - n0, "-", lw=1, label=name)
    ax.set_xlabel(f"easting - {e0:.1f} [m] (UTM {row.zone.label})")
    ax.set_ylabel(f"northing - {n0:.1f} [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title("GPS track vs row")
    _save(fig, path)


def plot_lateral_error(path: Path, runs: list[tuple[str, dict[str, Any]]], row_length: float) -> None:
    """Lateral error (left positive) w.r.t. the desired path along the row."""
    fig, ax = plt.subplots(figsize=(8, 4))
    for name, s in runs:
        inw = s["in_window"]
        ax.plot(s["along"][inw], s["error"][inw], "-", lw=1, label=name)
    ax.axhline(0.0, color="k", lw=1)
    ax.set_xlim(0.0, row_length)
    ax.set_xlabel("distance along the row [m]")
    ax.set_ylabel("lateral error [m] (left +)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title("Lateral error along the row")
    _save(fig, path)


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
