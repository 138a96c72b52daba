"""The options of the depth pipeline (:func:`ocfn.pipeline.run_pipeline`), validated."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ocfn.fusion import DEFAULT_FUSION, FUSION_MODES
from ocfn.image import BIT_DEPTHS
from ocfn.refine import RefineParams
from ocfn.stereo import StereoParams
from ocfn.verify import VerifyParams

__all__ = ["PipelineOptions"]


@dataclass(frozen=True)
class PipelineOptions:
    """Options of :func:`run_pipeline`; every field has a default.

    Attributes
    ----------
    mono : str
        ``"guided"`` (default), ``"none"``, ``"onnx:PATH"`` or ``"onnx"`` (path from
        ``OCFN_MONO_MODEL``).
    fusion : str
        A fusion mode of :data:`ocfn.fusion.FUSION_MODES` (``"paper"`` is eq. 3–8 exactly).
    depth_range_mm : (float, float), "auto" or None
        Working depth range for the disparity search, mm. None (default): the calibration's
        ``metadata["depth_range_mm"]``, else ``"auto"``: found by a coarse pass over the whole
        disparity interval the calibration allows (:mod:`ocfn.autorange`).
    min_region_px : int
        Cleaning: stereo components smaller than this are dropped (the paper's 200 px).
    refine : bool
        Run the unbiased sub-pixel refinement.
    stereo, refinement : StereoParams, RefineParams
        Settings of the matcher and of the refinement.
    verify : VerifyParams or None
        Settings of the match verification (:mod:`ocfn.verify`); None skips it.
    bit_depth : int or None
        The frames' declared bit depth (8, 10, 12, 14 or 16); None: the calibration's
        ``metadata["bit_depth"]``, else the container's (:mod:`ocfn.image`).
    plane_fill : bool
        Fill each hole of at least ``min_region_px`` whose stereo rim is one plane with that
        plane (:mod:`ocfn.planefill`), for parts made of planes; off by default.
    veil : bool
        Take the veil of unfocused light out of the raw frame before matching when the
        calibration's ``metadata["veil"]`` describes it (:mod:`ocfn.veil`); on by default. Raw
        frames only: a rectified pair is used as given.
    """

    mono: str = "guided"
    fusion: str = DEFAULT_FUSION
    depth_range_mm: tuple[float, float] | None = None
    min_region_px: int = 200
    refine: bool = True
    stereo: StereoParams = field(default_factory=StereoParams)
    refinement: RefineParams = field(default_factory=RefineParams)
    verify: VerifyParams | None = field(default_factory=VerifyParams)
    bit_depth: int | None = None
    plane_fill: bool = False
    veil: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.mono, str) or not self.mono:
            raise ValueError(f"mono must be 'guided', 'none' or 'onnx:PATH', got {self.mono!r}")
        if self.fusion not in FUSION_MODES:
            raise ValueError(
                f"fusion must be one of {', '.join(FUSION_MODES)}, got {self.fusion!r}"
            )
        if self.bit_depth is not None and self.bit_depth not in BIT_DEPTHS:
            raise ValueError(f"bit_depth must be one of {BIT_DEPTHS}, got {self.bit_depth!r}")
        if isinstance(self.depth_range_mm, str):
            if self.depth_range_mm != "auto":
                raise ValueError(
                    f"depth_range_mm must be (min, max) in mm or 'auto', got "
                    f"{self.depth_range_mm!r}")
        elif self.depth_range_mm is not None:
            try:
                near, far = (float(v) for v in self.depth_range_mm)
            except (TypeError, ValueError):
                raise ValueError(
                    f"depth_range_mm must be (min, max) in mm, got {self.depth_range_mm!r}"
                ) from None
            if not (np.isfinite(near) and np.isfinite(far) and 0 < near < far):
                raise ValueError(f"depth_range_mm needs 0 < min < max mm, got ({near}, {far})")
            object.__setattr__(self, "depth_range_mm", (near, far))
        if not isinstance(self.min_region_px, int) or self.min_region_px < 0:
            raise ValueError(f"min_region_px must be an integer >= 0, got {self.min_region_px!r}")
