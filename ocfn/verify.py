"""Match verification: drop disparities whose match is not distinct from nearby shifts.

On a surface whose only texture is sensor noise (plain paper, plaster) SGBM still reports a
disparity: every candidate costs about the same, the smoothness term links neighbouring pixels
into large patches of one arbitrary disparity, and those patches pass the left-right check (both
directions see the same flat cost volume), the speckle filter and the 200 px cleaning. The same
happens along a horizontal edge (a stroke of a printed letter): the edge matches equally well at
every shift along x (the aperture problem), while a box of it still has a high grey-level
contrast, so a texture gate on the image alone cannot tell.

:func:`distinct_matches` looks at the match itself. For every pixel it compares the window cost
of its own disparity with the cost of the same window shifted by a few pixels along the epipolar
line:

    ratio = SSD_W(d) / min_k SSD_W(d + k),   k in ±shifts_px,
    SSD_W(d) = sum_W (L(x) - R(x - d))^2

on both views after the refinement's pre-filter (Gaussian blur, local mean removed). A real
match of a texture with signal variance s² under noise variance n² has ``ratio ≈ n² / (s² + n²)``
(0 without noise); a match in noise, or along a horizontal edge, has ``ratio ≈ 1``. Pixels with
``ratio > max_ratio`` become NaN. Nothing about the camera is assumed: the test is relative to
the image's own cost at other shifts, so it needs no noise model.

The default is deliberately loose (21 px window, shifts ±3 px, ``max_ratio`` 0.95): it runs
after the refinement, which already drops most gross mismatches (their Lucas-Kanade estimate
walks away from SGBM's value), and it must keep the correct but noisy matches on weakly textured
surfaces (the cards at 250-270 mm), whose ratio is 0.6-0.9 per window. It removes 75-85 % of
the pixels of a noise patch, which splits it into pieces that the 200 px cleaning drops; a
stricter setting (window 9, shifts (2, 3), 0.5) removes > 99 % but also most weak textures.
Measured on the virtual rig in ``docs/pipeline.md``.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ocfn.bspline import row_coordinates
from ocfn.errors import FrameError
from ocfn.pool import halo, shared_pool, strips
from ocfn.refine.prefilter import prefilter_pair

__all__ = ["VerifyParams", "distinct_matches", "match_ratio"]

log = logging.getLogger(__name__)

_STRIP = 128  # rows per work item of the costs (plus half a window either side)


class VerifyParams:
    """Settings of :func:`distinct_matches`.

    Parameters
    ----------
    window : int
        Odd side of the square cost window, px (21).
    shifts_px : tuple of int
        Positive shifts along x compared with the match (each is used with both signs); larger
        than the pre-blurred texture's correlation length (3 px).
    max_ratio : float
        Largest accepted ``SSD(d) / min SSD(d ± k)`` (0.95).
    sigma : float
        Gaussian pre-blur of both views, px (as the refinement's).
    highpass : int
        Side of the box whose local mean is removed from both views, px (odd, 0 disables).
    normalise : bool
        Local contrast equalised after the high-pass (as the refinement's ``normalise``,
        :func:`ocfn.refine.prefilter`; off by default).
    """

    __slots__ = ("window", "shifts_px", "max_ratio", "sigma", "highpass", "normalise")

    def __init__(self, *, window: int = 21, shifts_px: tuple[int, ...] = (3,),
                 max_ratio: float = 0.95, sigma: float = 1.0, highpass: int = 15,
                 normalise: bool = False) -> None:
        if not isinstance(window, int) or window < 1 or window % 2 == 0:
            raise ValueError(f"window must be an odd integer >= 1 px, got {window!r}")
        shifts = tuple(int(k) for k in shifts_px)
        if not shifts or any(k < 1 for k in shifts):
            raise ValueError(f"shifts_px must be positive whole pixels, got {shifts_px!r}")
        if not 0 < max_ratio <= 1:
            raise ValueError(f"max_ratio must be in (0, 1], got {max_ratio}")
        if sigma < 0:
            raise ValueError(f"sigma must be >= 0 px, got {sigma}")
        if highpass < 0 or (highpass and highpass % 2 == 0):
            raise ValueError(f"highpass must be 0 or an odd number of px, got {highpass}")
        self.window = window
        self.shifts_px = shifts
        self.max_ratio = float(max_ratio)
        self.sigma = float(sigma)
        self.highpass = int(highpass)
        if not isinstance(normalise, bool):
            raise ValueError(f"normalise must be true or false, got {normalise!r}")
        self.normalise = normalise

    def __repr__(self) -> str:
        return (f"VerifyParams(window={self.window}, shifts_px={self.shifts_px}, "
                f"max_ratio={self.max_ratio}, sigma={self.sigma}, highpass={self.highpass}, "
                f"normalise={self.normalise})")

    def __eq__(self, other: object) -> bool:
        return isinstance(other, VerifyParams) and repr(self) == repr(other)

    def __hash__(self) -> int:
        return hash(repr(self))


def _shift_columns(image: np.ndarray, shift: int) -> np.ndarray:
    """``out(x) = image(x - shift)``, the edge column repeated where that leaves the image."""
    if shift == 0:
        return image
    out = np.empty_like(image)
    if shift > 0:
        out[:, shift:] = image[:, :-shift]
        out[:, :shift] = image[:, :1]
    else:
        out[:, :shift] = image[:, -shift:]
        out[:, shift:] = image[:, -1:]
    return out


def match_ratio(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                params: VerifyParams | None = None, *, prefiltered: bool = False) -> np.ndarray:
    """``SSD_W(d) / min_k SSD_W(d ± k)`` per pixel (module docstring), float32.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        Rectified views, any numeric dtype (full bit depth is best), grey or BGR.
    disparity : ndarray, shape (H, W), float, px
        ``x_left - x_right``, NaN where unknown.
    params : VerifyParams, optional
    prefiltered : bool
        The views are already :func:`ocfn.refine.prefilter` ed with ``params.sigma`` and
        ``params.highpass`` (and ``params.normalise``; float32), e.g. shared with the refinement.

    Returns
    -------
    ndarray, shape (H, W), float32
        The ratio; NaN where the disparity is unknown or the window has no texture at any
        shift (every cost zero).

    Raises
    ------
    FrameError
        Shapes differ or an image holds NaN/inf.
    """
    params = params or VerifyParams()
    disparity = np.asarray(disparity, dtype=np.float32)
    if prefiltered:
        L, R = np.asarray(left), np.asarray(right)
        for name, view in (("left view", L), ("right view", R)):
            if view.ndim != 2 or view.dtype != np.float32:
                raise FrameError(f"{name}: a prefiltered view must be 2-D float32, got "
                                 f"{view.dtype} {view.shape}")
    else:
        L, R = prefilter_pair(left, right, sigma=params.sigma, highpass=params.highpass,
                              normalise=params.normalise)
    if L.shape != R.shape or L.shape != disparity.shape:
        raise FrameError(f"match verification needs equal shapes, got left {L.shape}, right "
                         f"{R.shape}, disparity {disparity.shape}")
    h, w = L.shape
    valid = np.isfinite(disparity)
    xs = np.arange(w, dtype=np.float32)[None, :]
    base = np.subtract(xs, disparity)  # x - d, and x where the disparity is unknown
    unknown = ~valid
    if unknown.any():
        base[unknown] = np.broadcast_to(xs, (h, w))[unknown] - np.nan_to_num(disparity[unknown])
    ys = row_coordinates(h, w)
    win = (params.window, params.window)
    half = params.window // 2
    shifts = [0] + [s for k in params.shifts_px for s in (k, -k)]
    pool = shared_pool()
    # R(x - d - k) is the right view moved by k columns, sampled at x - d: one map for all
    moved = list(pool.map(lambda k: _shift_columns(R, k), shifts))
    flat = L.ravel()
    level = float(np.dot(flat, flat)) / max(flat.size, 1)
    floor = np.float32(1e-12 * max(level, 1e-30))
    ratio = np.full((h, w), np.nan, np.float32)

    def strip(rows: tuple[int, int]) -> None:
        # The costs of one strip of rows, computed on the strip and `half` rows either side:
        # the window sums of the strip's own rows are exactly those of the whole image (the
        # image border is reflected only where the strip touches it). Strips run on all cores.
        r0, r1 = rows
        a0, a1, o0, o1 = halo(rows, h, half)
        costs = []
        for shifted in moved:
            warped: np.ndarray = cv2.remap(shifted, base[a0:a1], ys[a0:a1], cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_REFLECT)
            warped -= L[a0:a1]
            warped *= warped
            box = cv2.boxFilter(warped, -1, win, normalize=True, borderType=cv2.BORDER_REFLECT)
            costs.append(box[o0:o1])
        own, nearest, *others = costs
        for c in others:
            np.minimum(nearest, c, out=nearest)
        textured = nearest > floor
        textured &= valid[r0:r1]
        np.divide(own, nearest, out=ratio[r0:r1], where=textured)

    list(pool.map(strip, strips(h, _STRIP)))
    return ratio


def distinct_matches(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                     params: VerifyParams | None = None, *,
                     prefiltered: bool = False) -> np.ndarray:
    """The disparity with matches that are not distinct along the epipolar line set to NaN.

    Parameters
    ----------
    left, right : ndarray, shape (H, W)
        Rectified views (full bit depth is best).
    disparity : ndarray, shape (H, W), float, px
        E.g. the refined disparity, NaN where unknown.
    params : VerifyParams, optional
    prefiltered : bool
        As for :func:`match_ratio`.

    Returns
    -------
    ndarray, shape (H, W), float32, px
        A copy of ``disparity``, NaN where it was NaN or where :func:`match_ratio` exceeds
        ``params.max_ratio`` (or is undefined).
    """
    params = params or VerifyParams()
    ratio = match_ratio(left, right, disparity, params, prefiltered=prefiltered)
    out = np.array(disparity, dtype=np.float32, copy=True)
    out[~(ratio <= np.float32(params.max_ratio))] = np.nan
    if log.isEnabledFor(logging.DEBUG):
        before = int(np.count_nonzero(np.isfinite(disparity)))
        log.debug("distinct_matches: %d of %d matches dropped (ratio above %g)",
                  before - int(np.count_nonzero(np.isfinite(out))), before, params.max_ratio)
    return out
