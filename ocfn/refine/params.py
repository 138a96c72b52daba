"""The settings of the sub-pixel refinement (:func:`ocfn.refine.refine_disparity`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ocfn.defaults import DEFAULT_ON_REJECT, ON_REJECT

__all__ = ["ON_REJECT", "RefineParams"]


@dataclass(frozen=True)
class RefineParams:
    """Settings of :func:`refine_disparity`.

    Attributes
    ----------
    iterations : int
        Gauss-Newton iterations (2 by default: from SGBM's start the mean error after 2 equals
        that after 8 to 1e-5 px).
    window : int
        Odd side of the square aggregation window, px.
    sigma : float
        Gaussian pre-blur of both views, px (0 disables).
    highpass : int
        Side of the box whose local mean is subtracted from both views, px (0 disables).
    normalise : bool
        With ``highpass``: each pre-filtered view divided by its own root mean square over
        the same box (:func:`~ocfn.refine.prefilter.equalise_contrast`), so that the data term
        is the zero-mean normalised SSD of image correlation (Ncorr, DICe), blind to a contrast
        that varies slowly between the views (exposure, vignetting, shading). Off by default:
        on the 25 Middlebury scenes it answers more (``disparity.pfm`` bad-2.0 53.44 -> 46.58 %),
        but it gives the low-contrast parts of a window as much weight as its texture, and on
        the virtual rig's cards the depth error grows (median 0.020 -> 0.033 mm) and the stated
        uncertainty covers fewer card depths (54 of 54 -> 48 of 54, ``benchmarks/coverage.py``).
        Set ``VerifyParams(normalise=...)`` alike, so that both share one pre-filtering.
        Measured in ``docs/stereo.md`` ("Local contrast equalisation").
    max_change : float
        Largest accepted move away from the SGBM disparity, px (0.5: where SGBM found the right
        match its sub-pixel error is below half a pixel; a larger move is another minimum).
    min_texture : float
        Windows whose mean squared gradient is below this fraction of the image's are dropped.
    tol : float
        Stop early once no disparity moves by more than this, px.
    max_spread : float or None
        Pixels whose window holds start disparities whose residual from the window's best
        plane (``model="affine"``) or mean (``"constant"``) has a standard deviation above this
        (px) straddle a depth edge: they are neither refined nor used to refine their
        neighbours, and take a shifted window's plane where one fits (None refines everywhere).
    model : str
        The window's shape function: ``"affine"`` (default: disparity and its gradient where
        the window needs it, see ``plane_spread``) or ``"constant"`` (one disparity per window,
        no shifted windows).
    plane_spread : float
        With ``model="affine"``, windows whose start disparities spread about their mean by
        less than this (std, px) keep the constant fit for their centre value (a slope below
        ~0.1 px/px): on a fronto-parallel textured plane the plane's two extra unknowns raise
        the texture-correlated error (a resolution sweep's residual 2.2 -> 3.1 µm).
    plane_slope : float or None
        With ``model="affine"``: from the second pass on, a window whose first-pass estimates
        slope by more than this (px/px, the gradient's magnitude; measured over 3 windows on
        3 × 3 px block means, where one plane fits them within 0.25 px) takes the plane too,
        whatever its start's spread. At ~0.1 px/px the spread sits at ``plane_spread`` and
        SGBM's noise decides; where the window is cut by the edge of the start (a hole,
        SGBM's blind band) the constant fit is off by the slope times its valid pixels'
        centroid offset (+0.15 px next to SGBM's blind band at 0.1 px/px). None: the spread
        alone decides.
    robust : bool
        Tukey weights on the pixels' residuals (constant: 4.685 × 1.4826 × the median
        |residual| over the image, at least a quarter of the view's RMS): a pixel whose own
        3×3 neighbourhood keeps less than 0.25 of its weight on average matches nothing (an
        occlusion, a window across two surfaces) and is rejected, and so is a pixel given a
        shifted window's plane whose own weight there is below 0.25. They do not weigh the fit.
    warp_step : float or None
        With ``model="affine"``: after the first pass, the pixels where the first pass's
        estimates slope (over 3 windows), rounded to this step (px/px), by ``warp_from`` or
        more along x or y are refined on a right view pre-filtered with the kernels mapped
        through their bin's warp
        (:func:`~ocfn.refine.prefilter.warped_prefilter`): a filter applied alike to both
        views does not commute with the warp between them on a slant. None filters alike
        everywhere.
    warp_from : float
        The least binned slope, px/px (0.15: the bins from 0.2 px/px up; at 0.1 px/px the
        warped pre-filter moved the mean error by nothing, ``benchmarks/slant_prefilter.py``,
        and a bin costs a filtered copy of the right view's part it covers).
    on_reject : str
        What a valid pixel that is not refined (an edge, no texture, no convergence) gets:
        ``"nan"`` (default) no disparity; ``"start"`` its SGBM start value, except where it
        matches nothing (the ``robust`` test: occluded, or a window across two surfaces) or its
        match leaves the right view (NaN there); ``"keep"`` its start value everywhere.
        :func:`~ocfn.refine.refine_with_mask` says which pixels were refined, and measurements
        use those alone (:meth:`ocfn.pipeline.DepthResult.measured_stereo_depth`), so a kept
        start value never enters one; the fusion uses every answer. Measured
        (``benchmarks/middlebury.py --on-reject``, 25 real Middlebury scenes, a hole counted
        as bad; before the contrast equalisation, ``normalise``): ``"nan"`` answers 47.9 % of
        the pixels (bad-2.0 53.3 %, mean error on the answered 0.54 px; fused map bad-2.0
        23.8 %), ``"start"`` 63.8 % (39.3 %, 0.77 px;
        19.0 %), ``"keep"`` 77.1 % (28.4 %, 1.10 px; 17.3 %). On the virtual rig's cards
        ``"start"`` brings back SGBM's mismatches on the weakly textured far cards into the
        fused map, on which the cards are found: the card test's largest error rose from 0.04 %
        to 0.18 %. Hence the default.
    second_look : bool
        Refine once more, on the views without the pre-blur (``sigma`` 0), the valid pixels
        this refinement did not refine, and give those it then refines its estimate
        (:func:`~ocfn.refine.second_look`; :func:`ocfn.pipeline.run_pipeline` calls it). The
        pre-blur lowers the interpolation's bias on the noise floor (the fronto-parallel bias
        of ``benchmarks/subpixel_bias.py``), but on real views its data term moves many right
        SGBM matches by more than ``max_change``, and it blurs away fine grain that the
        unblurred views still match. The pixels of the second look are answers, not
        measurements: they keep ``refined`` False, so
        :meth:`ocfn.pipeline.DepthResult.measured_stereo_depth` leaves them out, and the
        fusion uses them. Off by default: it refines the view a second time (on the
        1200 × 1200 speed scene 175 ms more, after the refinement's 149 ms), and on the
        rig's plain surfaces it answers some of SGBM's mismatches. Measured in
        ``docs/stereo.md`` ("A second look without the pre-blur").
    """

    iterations: int = 2
    window: int = 9
    sigma: float = 1.0
    highpass: int = 15
    normalise: bool = False
    max_change: float = 0.5
    min_texture: float = 1e-3
    tol: float = 1e-4
    max_spread: float | None = 0.5
    model: str = "affine"
    plane_spread: float = 0.25
    plane_slope: float | None = 0.05
    robust: bool = True
    warp_step: float | None = 0.1
    warp_from: float = 0.15
    on_reject: str = DEFAULT_ON_REJECT
    second_look: bool = False

    @property
    def reach_px(self) -> int:
        """How far from a depth edge the other surface can still pull a refined disparity, px.

        The support of one refined pixel: half the high-pass box (its local mean), half the
        window and three pre-blur sigmas. A pixel nearer than this to an occluding outline
        is matched on views that mix the two surfaces (``docs/stereo.md``); measurements that
        must not see that mix trim it (the card recipe's ``edge_margin_px``).
        """
        return self.highpass // 2 + self.window // 2 + math.ceil(3 * self.sigma)

    def __post_init__(self) -> None:
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")
        if self.window < 1 or self.window % 2 == 0:
            raise ValueError(f"window must be odd and >= 1, got {self.window}")
        if self.highpass < 0 or (self.highpass and self.highpass % 2 == 0):
            raise ValueError(f"highpass must be 0 or odd, got {self.highpass}")
        if self.sigma < 0 or self.max_change <= 0:
            raise ValueError("sigma must be >= 0 and max_change > 0")
        if self.warp_step is not None and not self.warp_step > 0:
            raise ValueError(f"warp_step must be > 0 or None, got {self.warp_step}")
        if self.model not in ("affine", "constant"):
            raise ValueError(f"model must be 'affine' or 'constant', got {self.model!r}")
        if not isinstance(self.normalise, bool) or not isinstance(self.second_look, bool):
            raise ValueError(f"normalise and second_look must be true or false, got "
                             f"{self.normalise!r} and {self.second_look!r}")
        if self.on_reject not in ON_REJECT:
            raise ValueError(f"on_reject must be one of {', '.join(map(repr, ON_REJECT))}, "
                             f"got {self.on_reject!r}")

