"""Sensors computed from the terrain heightmap in compiled (numba) code, for all envs at once.

Importing this package selects numba's ``workqueue`` threading layer unless ``NUMBA_THREADING_LAYER`` is
set explicitly: numba's OpenMP/TBB workers spin after each parallel region and take cores from MuJoCo's
physics threads (measured +45 % step time, docs/sensors.md); workqueue workers sleep.
"""

from __future__ import annotations

import os
import warnings

import numba

if "NUMBA_THREADING_LAYER" not in os.environ:
    try:
        from numba.np.ufunc import parallel as _numba_parallel

        _launched = bool(getattr(_numba_parallel, "_is_initialized", False))
    except ImportError:  # pragma: no cover - layout of numba internals changed
        _launched = False
    if _launched and numba.threading_layer() != "workqueue":
        warnings.warn(
            f"numba's threading layer {numba.threading_layer()!r} was started before taga.envs.sensors was "
            "imported; its spinning workers slow MuJoCo's physics threads. Import taga.envs.sensors first or "
            "set NUMBA_THREADING_LAYER=workqueue.",
            stacklevel=2,
        )
    else:
        numba.config.THREADING_LAYER = "workqueue"

from taga.envs.sensors.depth import DepthCamera, DepthCameraCfg, DepthDegradeCfg, degrade_depth, render_depth  # noqa: E402
from taga.envs.sensors.height_scan import HeightScanCfg, height_scan  # noqa: E402
from taga.envs.sensors.heightmap import Heightmap  # noqa: E402

__all__ = [
    "DepthCamera",
    "DepthCameraCfg",
    "DepthDegradeCfg",
    "Heightmap",
    "HeightScanCfg",
    "degrade_depth",
    "height_scan",
    "render_depth",
]
