"""Semi-global block matching on a rectified pair, with a left-right consistency check.

The search range comes from the rectified geometry and a working depth range
(:func:`disparity_range`), never from a constant. Matching is OpenCV's ``StereoSGBM`` in
``MODE_SGBM_3WAY``, chosen by measurement on this 2-core machine (1200x1200 views, 96
disparities, block 5): 3WAY 111 ms (the only mode that uses both cores), SGBM 359 ms, HH4 337 ms
and HH 780 ms, and the HH modes hold ~0.47 GB more memory. The left-right check is SGBM's own
(``disp12MaxDiff``): the right view's disparity is taken from the same cost volume and a pixel is
dropped when the two disagree by more than ``disp12_max_diff`` px — Hirschmüller's check at no
extra matching cost. ``lr_check="full"`` runs a second matcher on the right view instead.

Disparities are ``x_left - x_right`` in px on the left view's grid, float32, NaN where unknown.
SGBM's own sub-pixel value (a parabola through three costs) is biased toward whole pixels; see
:mod:`ocfn.refine` for the unbiased refinement.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import cv2
import numpy as np

from ocfn.errors import NoStereoMatchesError
from ocfn.image import matching_pair
from ocfn.rectify import StereoGeometry

DEFAULT_DEPTH_RANGE_MM = (150.0, 500.0)
"""Working depth range :func:`disparity_range` falls back to when called with none at all:
150 mm to 500 mm, the paper's tests (212.5 mm resolution target, cards 220-270 mm) with room on
both sides. The pipeline never uses it: without a range it finds one (:mod:`ocfn.autorange`)."""

MAX_NUM_DISPARITIES = 512

_MODES = {
    "3way": cv2.StereoSGBM_MODE_SGBM_3WAY,
    "sgbm": cv2.StereoSGBM_MODE_SGBM,
    "hh": cv2.StereoSGBM_MODE_HH,
    "hh4": cv2.StereoSGBM_MODE_HH4,
}


#: px: how far outside the working depth range's disparities a match may lie (sub-pixel slack)
ACCEPT_TOLERANCE_PX = 0.5


@dataclass(frozen=True)
class DisparityRange:
    """The disparity search range of SGBM, px: ``[min_disparity, min_disparity + num)``.

    ``accept_px``, when set, is the interval of disparities the working depth range asked for
    (``(d_far, d_near)``, px): the search is wider (a margin, rounded out to 16 disparities), and
    a match in that margin lies outside the working depth range. Such a match is a cost minimum
    pushed against the edge of the search, the typical false match on a plain surface:
    :func:`within_working_range` drops matches more than ``ACCEPT_TOLERANCE_PX`` outside it.
    """

    min_disparity: int
    num_disparities: int
    accept_px: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.num_disparities <= 0 or self.num_disparities % 16:
            raise ValueError(
                f"num_disparities must be a positive multiple of 16, got {self.num_disparities}")
        if self.accept_px is not None and not self.accept_px[0] <= self.accept_px[1]:
            raise ValueError(f"accept_px must be (low, high) with low <= high, got "
                             f"{self.accept_px}")

    @property
    def max_disparity(self) -> int:
        """The largest disparity searched, px."""
        return self.min_disparity + self.num_disparities - 1


@dataclass(frozen=True)
class StereoParams:
    """SGBM settings. ``P1``/``P2`` are scaled by the channels and the block area.

    Attributes
    ----------
    block_size : int
        Odd matching block size, px.
    p1, p2 : float
        Smoothness penalties per channel and block pixel: SGBM gets
        ``P1 = p1 * channels * block_size**2`` (small disparity changes) and likewise ``P2``
        (large ones), OpenCV's recommended 8 and 32.
    uniqueness_ratio : int
        Margin in % by which the best cost must beat the second best.
    speckle_window, speckle_range : int
        Speckle filter: regions of up to ``speckle_window`` px whose disparity varies by more
        than ``speckle_range`` px are removed (0 disables).
    disp12_max_diff : int
        Left-right check tolerance, px (negative disables the check).
    pre_filter_cap : int
        Clip of SGBM's x-derivative pre-filter.
    mode : str
        ``"3way"`` (default, both cores), ``"sgbm"``, ``"hh"`` or ``"hh4"``.
    lr_check : str
        ``"internal"`` (SGBM's own check through ``disp12_max_diff``) or ``"full"`` (a second
        matcher on the right view; about twice the time).
    margin_px : int
        Disparities added on both sides of the range computed from the depth range.
    min_texture : float
        Pixels whose block (``block_size`` square) of the 8-bit matching image has a standard
        deviation below this many grey levels are dropped: on a flat or saturated patch every
        disparity costs the same and SGBM would still report one.
    """

    block_size: int = 5
    p1: float = 8.0
    p2: float = 32.0
    uniqueness_ratio: int = 10
    speckle_window: int = 100
    speckle_range: int = 2
    disp12_max_diff: int = 1
    pre_filter_cap: int = 63
    mode: str = "3way"
    lr_check: str = "internal"
    margin_px: int = 2
    min_texture: float = 0.5

    def __post_init__(self) -> None:
        if self.block_size < 1 or self.block_size % 2 == 0:
            raise ValueError(f"block_size must be odd and >= 1, got {self.block_size}")
        if self.mode not in _MODES:
            raise ValueError(f"mode must be one of {sorted(_MODES)}, got {self.mode!r}")
        if self.lr_check not in ("internal", "full"):
            raise ValueError(f"lr_check must be 'internal' or 'full', got {self.lr_check!r}")
        if not 0 < self.p1 < self.p2:
            raise ValueError(f"need 0 < p1 < p2, got p1={self.p1}, p2={self.p2}")


def _depth_range(depth_range_mm, metadata) -> tuple[float, float]:
    if depth_range_mm is None and isinstance(metadata, Mapping):
        depth_range_mm = metadata.get("depth_range_mm")
    if depth_range_mm is None:
        return DEFAULT_DEPTH_RANGE_MM
    try:
        zmin, zmax = (float(v) for v in depth_range_mm)
    except (TypeError, ValueError):
        raise ValueError(f"depth_range_mm must be (min, max) in mm, got {depth_range_mm!r}") \
            from None
    if not (math.isfinite(zmin) and math.isfinite(zmax) and 0 < zmin < zmax):
        raise ValueError(f"depth_range_mm must satisfy 0 < min < max, got {depth_range_mm!r}")
    return zmin, zmax


def disparity_range(geometry: StereoGeometry, depth_range_mm=None, metadata=None, *,
                    margin_px: int = 2) -> DisparityRange:
    """The SGBM search range for a working depth range.

    ``d = fx * B / Z - doffs`` (px) at both ends of the range, widened by ``margin_px`` and
    rounded out to a multiple of 16 disparities. The unwidened interval is kept as
    ``accept_px``: matches outside the working depth range are dropped.

    Parameters
    ----------
    geometry : StereoGeometry
        ``fx`` (px), baseline (mm) and ``doffs`` of the rectified pair.
    depth_range_mm : (float, float), optional
        Nearest and farthest depth of interest, mm. Else ``metadata["depth_range_mm"]``, else
        :data:`DEFAULT_DEPTH_RANGE_MM`.
    metadata : mapping, optional
        The calibration's metadata.
    margin_px : int

    Returns
    -------
    DisparityRange

    Raises
    ------
    ValueError
        A malformed depth range, or one that needs more than 512 disparities.
    """
    zmin, zmax = _depth_range(depth_range_mm, metadata)
    d_far = float(geometry.disparity_for_depth(zmax))
    d_near = float(geometry.disparity_for_depth(zmin))
    lo = math.floor(d_far) - margin_px
    num = 16 * math.ceil((math.ceil(d_near) + margin_px - lo + 1) / 16)
    if num > MAX_NUM_DISPARITIES:
        raise ValueError(
            f"depth range {zmin}-{zmax} mm needs {num} disparities (fx {geometry.fx_px:.1f} px, "
            f"baseline {geometry.baseline_mm} mm): more than {MAX_NUM_DISPARITIES}; pass a "
            "narrower depth_range_mm")
    return DisparityRange(lo, num, accept_px=(d_far, d_near))


def prepare_pair(left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Grey uint8 versions of a rectified pair for SGBM (:func:`ocfn.image.matching_pair`)."""
    return matching_pair(left, right)


def _matcher(search: DisparityRange, params: StereoParams, channels: int = 1):
    area = channels * params.block_size ** 2
    return cv2.StereoSGBM.create(
        minDisparity=search.min_disparity, numDisparities=search.num_disparities,
        blockSize=params.block_size, P1=int(round(params.p1 * area)),
        P2=int(round(params.p2 * area)), disp12MaxDiff=params.disp12_max_diff,
        preFilterCap=params.pre_filter_cap, uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=params.speckle_window, speckleRange=params.speckle_range,
        mode=_MODES[params.mode])


def compute_disparity(left: np.ndarray, right: np.ndarray, search: DisparityRange,
                      params: StereoParams = StereoParams()) -> np.ndarray:
    """SGBM disparity of a rectified pair, left-right checked.

    Parameters
    ----------
    left, right : ndarray, shape (H, W) or (H, W, 3|4)
        Rectified views, uint8/uint16/float (colour is converted to grey; see
        :func:`prepare_pair`).
    search : DisparityRange
        From :func:`disparity_range`.
    params : StereoParams

    Returns
    -------
    disparity : ndarray, shape (H, W), float32, px
        ``x_left - x_right`` on the left view's grid (SGBM's 1/16-px values); NaN where SGBM
        found no match, the left-right check failed, or the search window leaves the image.
        All-NaN when nothing matched (see :func:`require_matches`).
    """
    l8, r8 = prepare_pair(left, right)
    matcher = _matcher(search, params)
    raw = matcher.compute(l8, r8)
    disp = raw.astype(np.float32) * np.float32(1 / 16)
    invalid = raw < search.min_disparity * 16
    if params.lr_check == "full":
        # The right view's disparity: match the mirrored pair (flipped right view as the
        # reference); disparities stay positive and the search range is the same. SGBM is
        # blind in the mirrored views' first min+num columns, the right view's last ones,
        # whose partners are left pixels seen by both views: the mirrored pair is padded
        # there with zeros, and the columns whose blocks reach the padding's edge are dropped.
        right_matcher = _matcher(search, StereoParams(**{**params.__dict__,
                                                         "disp12_max_diff": -1}))
        pad = max(0, search.min_disparity + search.num_disparities)
        mirrored = [cv2.copyMakeBorder(np.ascontiguousarray(v[:, ::-1]), 0, 0, pad, 0,
                                       cv2.BORDER_CONSTANT, value=0) for v in (r8, l8)]
        raw_r = right_matcher.compute(*mirrored)[:, pad:][:, ::-1].copy()
        raw_r[:, raw_r.shape[1] - params.block_size:] = -1 + search.min_disparity * 16
        disp_r = np.where(raw_r < search.min_disparity * 16, np.float32(np.nan),
                          raw_r.astype(np.float32) / 16)
        h, w = disp.shape
        xs = np.arange(w, dtype=np.float32)[None, :] - np.where(invalid, 0, disp)
        xr = np.clip(np.rint(xs).astype(np.intp), 0, w - 1)
        back = np.take_along_axis(disp_r, xr, axis=1)
        invalid |= (xs < 0) | ~(np.abs(back - disp) <= max(params.disp12_max_diff, 0) + 0.5)
    if params.min_texture > 0:
        invalid |= _local_std(l8, params.block_size) < params.min_texture
    disp[invalid] = np.nan
    return disp


def compute_disparity_full_width(left: np.ndarray, right: np.ndarray, search: DisparityRange,
                                 params: StereoParams = StereoParams()) -> np.ndarray:
    """:func:`compute_disparity` without SGBM's blind band on the left of the view.

    SGBM reports nothing in the first ``min_disparity + num_disparities`` columns, however small
    the scene's disparity there. Both 8-bit views (:func:`prepare_pair`, scaled before padding)
    are padded on the left by that many columns of zeros, so the blind band falls on the
    padding; the result is cropped back. Matches whose right pixel would lie left of the right
    view (``d > x``) cannot be real and are dropped, and so are the first ``block_size``
    columns, whose blocks reach the padding's edge (an edge at the same place in both views,
    matched at ``d = 0``).

    Parameters and returns as :func:`compute_disparity`.
    """
    l8, r8 = prepare_pair(left, right)
    pad = max(0, search.min_disparity + search.num_disparities)
    if pad:
        l8 = cv2.copyMakeBorder(l8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
        r8 = cv2.copyMakeBorder(r8, 0, 0, pad, 0, cv2.BORDER_CONSTANT, value=0)
    disparity = np.ascontiguousarray(compute_disparity(l8, r8, search, params)[:, pad:])
    disparity[:, :params.block_size] = np.nan
    columns = np.arange(disparity.shape[1], dtype=np.float32)[None, :]
    with np.errstate(invalid="ignore"):
        disparity[disparity > columns] = np.nan
    return disparity


def within_working_range(disparity: np.ndarray, search: DisparityRange) -> np.ndarray:
    """Drop matches more than ``ACCEPT_TOLERANCE_PX`` outside ``search.accept_px``.

    Apply it after the sub-pixel refinement and the verification, not before: those stages
    reject pixels whose window straddles a disparity jump, and a false match at the edge of the
    search is such a jump for its (also false) neighbours. Dropped first, it would let them pass.

    Parameters
    ----------
    disparity : ndarray, shape (H, W), float32, px
        NaN where unknown.
    search : DisparityRange
        With ``accept_px`` (as :func:`disparity_range` returns it); without, nothing is dropped.

    Returns
    -------
    ndarray, shape (H, W), float32, px
        A copy with the out-of-range matches set to NaN.
    """
    out = np.array(disparity, dtype=np.float32, copy=True)
    if search.accept_px is not None:
        low, high = search.accept_px
        with np.errstate(invalid="ignore"):
            out[(out < low - ACCEPT_TOLERANCE_PX) | (out > high + ACCEPT_TOLERANCE_PX)] = np.nan
    return out


def _local_std(image: np.ndarray, size: int) -> np.ndarray:
    f = image.astype(np.float32)
    mean = cv2.blur(f, (size, size), borderType=cv2.BORDER_REFLECT)
    sq = cv2.blur(f * f, (size, size), borderType=cv2.BORDER_REFLECT)
    np.subtract(sq, mean * mean, out=sq)
    np.maximum(sq, 0, out=sq)
    return np.sqrt(sq)


def valid_fraction(disparity: np.ndarray) -> float:
    """Fraction of pixels with a finite disparity, in [0, 1]."""
    return float(np.isfinite(disparity).mean()) if disparity.size else 0.0


def require_matches(disparity: np.ndarray, *, min_fraction: float = 0.0) -> np.ndarray:
    """Return ``disparity`` unchanged, or raise when it has (almost) no valid pixel.

    Raises
    ------
    NoStereoMatchesError
        No finite disparity at all, or fewer than ``min_fraction`` of the pixels.
    """
    frac = valid_fraction(disparity)
    if frac == 0.0 or frac < min_fraction:
        raise NoStereoMatchesError(
            f"stereo matching found valid disparities on {100 * frac:.3f} % of "
            f"{disparity.shape[1]}x{disparity.shape[0]} px (need > {100 * min_fraction:.3f} %): "
            "no texture, wrong depth range, or views that do not overlap")
    return disparity


__all__ = [
    "DEFAULT_DEPTH_RANGE_MM",
    "DisparityRange",
    "StereoParams",
    "compute_disparity",
    "compute_disparity_full_width",
    "disparity_range",
    "prepare_pair",
    "require_matches",
    "valid_fraction",
    "within_working_range",
]
