"""open3d must import on a fresh machine without a system libusb (plain pip install)."""

from __future__ import annotations

import subprocess
import sys


def test_open3d_imports_through_rowbag_in_a_clean_process() -> None:
    code = "from rowbag.o3d import o3d; import numpy as np; pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.zeros((3, 3)))); print(len(pc.points))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "3"


def test_preload_uses_the_wheel_when_the_system_has_no_libusb(monkeypatch) -> None:
    import ctypes
    import ctypes.util

    import libusb_package

    import rowbag.o3d as mod

    loaded = []
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    monkeypatch.setattr(ctypes, "CDLL", lambda path, mode=0: loaded.append(path))
    mod._preload_libusb()
    assert loaded == [str(libusb_package.get_library_path())]
