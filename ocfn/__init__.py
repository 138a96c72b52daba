"""The Optical Clue Fusion Network depth pipeline and plane/region measurements.

Pure functions on arrays and a calibration; imports nothing from the rest of the product.
The public names below are loaded on first use, so ``import ocfn`` (and ``ocfn --help``) stays
light: NumPy and OpenCV are imported only when a pipeline name is touched.

>>> import ocfn
>>> ocfn.PipelineOptions().mono
'guided'
"""

from __future__ import annotations

import importlib
import logging

from ocfn.errors import CalibrationError, FrameError, ModelError, NoStereoMatchesError, OcfnError

# the modules log at debug level (stage timings, fallbacks) to logging.getLogger(__name__); the
# application decides where that goes: nothing is printed by default
logging.getLogger(__name__).addHandler(logging.NullHandler())

#: public name -> the module that defines it
_LAZY = {
    "Calibration": "ocfn.calibration",
    "ViewCalibration": "ocfn.calibration",
    "load_calibration": "ocfn.calibration",
    "save_calibration": "ocfn.calibration",
    "split_views": "ocfn.calibration",
    "PipelineOptions": "ocfn.options",
    "DepthResult": "ocfn.pipeline",
    "run_pipeline": "ocfn.pipeline",
    "run_pipeline_rectified": "ocfn.pipeline",
    "FUSION_MODES": "ocfn.fusion",
    "DEFAULT_FUSION": "ocfn.fusion",
    "fuse": "ocfn.fusion",
    "fill_holes": "ocfn.interpolate",
    "MonoDepth": "ocfn.mono",
    "load_mono": "ocfn.mono",
    "PlaneFit": "ocfn.measure",
    "PlaneRegion": "ocfn.measure",
    "fit_plane": "ocfn.measure",
    "grid_planes": "ocfn.measure",
    "region_grid": "ocfn.measure",
    "segment_planes": "ocfn.measure",
}

__all__ = [
    "CalibrationError",
    "FrameError",
    "ModelError",
    "NoStereoMatchesError",
    "OcfnError",
    *_LAZY,
]


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ocfn' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
