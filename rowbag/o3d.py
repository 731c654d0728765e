"""Import open3d on machines without a system libusb.

open3d's wheel links against ``libusb-1.0.so.0`` at import time. A fresh Debian machine does not
have it, so we preload the copy shipped by the ``libusb-package`` wheel (a hard dependency of
rowbag) into the global symbol namespace before importing open3d. Everything in rowbag imports
open3d through this module: ``from rowbag.o3d import o3d``.
"""

from __future__ import annotations

import ctypes
import ctypes.util


def _preload_libusb() -> None:
    if ctypes.util.find_library("usb-1.0"):
        return
    try:
        import libusb_package
    except ImportError:  # pragma: no cover - dependency is declared in pyproject
        return
    path = libusb_package.get_library_path()
    if path is not None:
        ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)


_preload_libusb()

import open3d as o3d  # noqa: E402

o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)

__all__ = ["o3d"]
