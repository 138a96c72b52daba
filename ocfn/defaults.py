"""Defaults the command line states, in a module that imports nothing.

The parsers of ``ocfn depth`` and ``ocfn calibrate`` read them from here, so that building them
imports neither NumPy nor OpenCV; :mod:`ocfn.fusion`, :mod:`ocfn.calibration` and
:mod:`ocfn.refine` re-export them.
"""

from __future__ import annotations

#: the named fusion modes (see :mod:`ocfn.fusion`)
FUSION_MODES: tuple[str, ...] = ("paper", "inverse", "robust")
#: the default mode, chosen by ``benchmarks/fusion_modes.py`` (see ``docs/pipeline.md``)
DEFAULT_FUSION = "robust"
#: the largest RMS reprojection error (px) of a calibration fit taken without a warning
DEFAULT_MAX_RMS_PX = 1.0
#: what a pixel the sub-pixel refinement does not refine gets (see ocfn.refine.RefineParams)
ON_REJECT: tuple[str, ...] = ("nan", "start", "keep")
#: the default: no disparity (measured in ``docs/stereo.md``, "Where the answers go")
DEFAULT_ON_REJECT = "nan"

__all__ = ["DEFAULT_FUSION", "DEFAULT_MAX_RMS_PX", "DEFAULT_ON_REJECT", "FUSION_MODES",
           "ON_REJECT"]
