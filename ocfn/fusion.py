"""Certainty-aware fusion of the stereo depth with a monocular relative depth (paper eq. 3–8).

Stage one aligns the relative depth ``D_rel`` to the cleaned stereo depth ``D_abs`` with a
linear model fitted over the ``N`` stereo pixels (eq. 3–4) and applies it everywhere (eq. 5).
Stage two scores each stereo pixel by its agreement with the scaled prior,
``C = 1 / (1 + |D_abs - D_scaled|)`` in mm, with ``C = 1`` where there is no stereo (eq. 6),
smooths that map with a 9×9 Gaussian into the weight ``w`` (eq. 7) and blends
``D_fused = w·D_scaled + (1 - w)·Interp(D_abs)`` (eq. 8).

Three named modes choose the alignment of stage one; stage two is the same for all:

``paper``
    The paper's fit, exactly: ``D_abs ≈ a·D_rel + b`` by ordinary least squares (eq. 3–4).
``inverse``
    The fit in inverse-depth space, ``1/D_abs ≈ a·R + b`` with ``R`` the prior as inverse depth
    (the prior itself when it predicts inverse depth, like Depth Anything; ``1/D_rel`` when it
    predicts depth), and ``D_scaled = 1/(a·R + b)``. An affine-invariant inverse depth is exactly
    affine in ``1/Z``; the depth-space fit is only approximately right over a narrow range.
``robust``
    The same model in the prior's own space (inverse depth for an inverse-depth prior, depth
    otherwise), fitted by Huber-weighted iteratively reweighted least squares, so that stereo
    mismatches do not pull the scale.

What the product adds: **stereo passes through**. Eq. 8 at a stereo pixel gives
``w·D_scaled + (1 - w)·D_abs``, i.e. it moves the stereo depth toward the prior by
``w·(D_scaled - D_abs)``; ``w`` is close to 1 wherever the two nearly agree, so the fused map
there carries the prior's error, not the stereo's noise, and a plane measured on it is biased by
the prior. In the ``inverse`` and
``robust`` modes (``robust`` is the default) :func:`fuse` therefore ends with a snap: every pixel
with a stereo depth takes that depth, and eq. 8 fills only the holes, so measuring on
``depth.tiff`` is measuring on the stereo wherever the stereo answered. ``paper`` is eq. 3–8
exactly, with no snap, for comparison with the paper.

Speed: eq. 8 needs ``Interp`` only where ``w < 1``, i.e. within 4 px of a stereo pixel that
disagrees with the prior. ``w`` is computed as ``1 - G * (1 - C)`` (``G`` the Gaussian kernel,
which sums to one), so it is exactly 1 wherever the 9×9 window holds no disagreeing stereo
pixel, and the interpolation runs only on the other pixels.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import cv2
import numpy as np

from ocfn.defaults import DEFAULT_FUSION, FUSION_MODES
from ocfn.errors import FrameError, NoStereoMatchesError
from ocfn.interpolate import fill_holes
from ocfn.planefill import MIN_PLANE_FILL_PX, rim_plane_fill
from ocfn.robust import huber_irls

__all__ = [
    "FUSION_MODES",
    "DEFAULT_FUSION",
    "GAUSSIAN_KSIZE",
    "GAUSSIAN_SIGMA",
    "ScaleFit",
    "FusionResult",
    "fit_scale",
    "confidence_map",
    "fusion_weight",
    "fuse",
]

log = logging.getLogger(__name__)

#: eq. 7: a 9×9 Gaussian; sigma is OpenCV's default for that size, 0.3·((9 - 1)/2 - 1) + 0.8
GAUSSIAN_KSIZE = 9
GAUSSIAN_SIGMA = 0.3 * ((GAUSSIAN_KSIZE - 1) * 0.5 - 1) + 0.8
#: IRLS iterations of the robust scale fit (Huber's constant: ocfn.robust.HUBER_K)
_IRLS_ITERATIONS = 8
#: the robust fit uses at most this many stereo pixels (an even, deterministic subsample)
_ROBUST_MAX_POINTS = 1 << 15


@dataclass(frozen=True)
class ScaleFit:
    """The alignment of a relative depth to the stereo depth (eq. 3–4).

    ``space == "depth"``: ``D_scaled = a·x + b``; ``space == "inverse"``:
    ``D_scaled = 1/(a·x + b)``, where ``x`` is the prior in the fit's space.
    """

    a: float
    b: float
    n: int
    space: str = "depth"
    robust: bool = False

    def to_dict(self) -> dict:
        """The fit as plain JSON values (``a``, ``b``, ``n``, ``space``, ``robust``)."""
        return {"a": self.a, "b": self.b, "n": self.n, "space": self.space, "robust": self.robust}


@dataclass
class FusionResult:
    """Output of :func:`fuse`: every intermediate of eq. 5–8, float32, mm where dimensional."""

    depth: np.ndarray
    scaled: np.ndarray
    certainty: np.ndarray
    weight: np.ndarray
    fit: ScaleFit
    timings_s: dict[str, float]
    interp_fraction: float
    warnings: list[str] = field(default_factory=list)
    plane_filled_fraction: float = 0.0


def _linear_fit(
    x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None
) -> tuple[float, float]:
    """Weighted least-squares line ``y ≈ a·x + b`` in float64 (eq. 3–4 when unweighted)."""
    # float64 means, then centred products summed pairwise in float64 (exact enough for float32
    # data); no BLAS call, which threads badly on a busy machine
    if weights is None:
        x_mean = float(np.mean(x, dtype=np.float64))
        y_mean = float(np.mean(y, dtype=np.float64))
        dx = x - x.dtype.type(x_mean)
        sxx = float(np.sum(dx * dx, dtype=np.float64))
        sxy = float(np.sum(dx * (y - y.dtype.type(y_mean)), dtype=np.float64))
    else:
        total = float(weights.sum())
        x_mean = float(np.sum(weights * x)) / total
        y_mean = float(np.sum(weights * y)) / total
        dx = x - x_mean
        wdx = weights * dx
        sxx = float(np.sum(wdx * dx))
        sxy = float(np.sum(wdx * (y - y_mean)))
    if sxx <= 1e-12 * max(1.0, x_mean * x_mean) * x.size:
        return 0.0, y_mean  # a constant prior carries no scale: D_scaled = mean stereo depth
    a = sxy / sxx
    return a, y_mean - a * x_mean


def _huber_fit(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Huber IRLS line fit; the scale of the residuals is re-estimated by the MAD each round."""
    x, y = x.astype(np.float64), y.astype(np.float64)
    coef = huber_irls(lambda weights: np.array(_linear_fit(x, y, weights)),
                      lambda c: y - (c[0] * x + c[1]), np.array(_linear_fit(x, y)),
                      iterations=_IRLS_ITERATIONS, centred=False, rtol=1e-9, floor=1e-12)
    return float(coef[0]), float(coef[1])


def fit_scale(
    relative: np.ndarray, stereo_depth: np.ndarray, *, space: str = "depth", robust: bool = False
) -> ScaleFit:
    """Fit the scale ``a`` and offset ``b`` of a relative depth over the stereo pixels (eq. 3–4).

    Parameters
    ----------
    relative : ndarray, shape (H, W), float32
        The prior ``x`` in the fit's space (depth-like for ``space="depth"``, inverse-depth-like
        for ``space="inverse"``); finite everywhere.
    stereo_depth : ndarray, shape (H, W), float32, mm
        Cleaned stereo depth ``D_abs``, NaN where none.
    space : {"depth", "inverse"}
        Fit ``D_abs ≈ a·x + b`` (eq. 3–4) or ``1/D_abs ≈ a·x + b``.
    robust : bool
        Huber IRLS instead of ordinary least squares.

    Returns
    -------
    ScaleFit
    """
    if space not in ("depth", "inverse"):
        raise ValueError(f"space must be 'depth' or 'inverse', got {space!r}")
    valid = np.isfinite(stereo_depth)
    n = int(np.count_nonzero(valid))
    if n == 0:
        raise NoStereoMatchesError("no stereo pixel to fit the monocular scale to (N = 0)")
    if robust and n > _ROBUST_MAX_POINTS and relative.ndim == 2:
        # an even, deterministic subsample: every step-th pixel in both directions
        step = int(np.ceil(np.sqrt(n / _ROBUST_MAX_POINTS)))
        sub_depth = stereo_depth[::step, ::step]
        sub_valid = np.isfinite(sub_depth)
        x = relative[::step, ::step][sub_valid]
        y = sub_depth[sub_valid]
    else:
        x = relative[valid]
        y = stereo_depth[valid]
    if space == "inverse":
        y = 1.0 / y
    a, b = _huber_fit(x, y) if robust else _linear_fit(x, y)
    return ScaleFit(a=float(a), b=float(b), n=n, space=space, robust=robust)


def apply_scale(prior: np.ndarray, fit: ScaleFit, *, far_mm: float) -> np.ndarray:
    """``D_scaled`` (eq. 5, or its inverse-depth form), float32 mm; clipped to ``(0, far_mm]``."""
    scaled = fit.a * prior.astype(np.float32) + np.float32(fit.b)
    if fit.space == "inverse":
        np.maximum(scaled, np.float32(1.0 / far_mm), out=scaled)
        np.reciprocal(scaled, out=scaled)
    return scaled.astype(np.float32, copy=False)


def confidence_map(stereo_depth: np.ndarray, scaled: np.ndarray) -> np.ndarray:
    """Certainty ``C = 1 / (1 + |D_abs - D_scaled|)`` (mm), 1 where there is no stereo (eq. 6)."""
    certainty = np.abs(stereo_depth - scaled)
    certainty += np.float32(1.0)
    np.reciprocal(certainty, out=certainty)
    certainty[~np.isfinite(stereo_depth)] = 1.0
    return certainty


def fusion_weight(certainty: np.ndarray) -> np.ndarray:
    """Weight ``w``: the 9×9 Gaussian (sigma 1.7 px) smoothing of ``C`` (eq. 7), float32.

    Computed as ``1 - G * (1 - C)`` with OpenCV's reflect-101 border, which equals ``G * C``
    because the kernel sums to one, and is exactly 1 far from disagreeing stereo pixels.
    """
    doubt: np.ndarray = np.float32(1.0) - certainty
    doubt = cv2.GaussianBlur(
        doubt,
        (GAUSSIAN_KSIZE, GAUSSIAN_KSIZE),
        GAUSSIAN_SIGMA,
        borderType=cv2.BORDER_REFLECT_101,
    )
    np.clip(doubt, 0.0, 1.0, out=doubt)
    return np.float32(1.0) - doubt


def _prior_in_space(relative: np.ndarray, kind: str, space: str) -> np.ndarray:
    """The prior as depth-like or inverse-depth-like values for a fit in ``space``."""
    natural = "inverse" if kind == "inverse_depth" else "depth"
    if natural == space:
        return relative
    if np.any(relative <= 0):
        raise FrameError(
            f"a {kind} prior must be positive everywhere to be fitted in {space} space; "
            f"its minimum is {float(relative.min()):.6g}"
        )
    return np.float32(1.0) / relative


def fuse(
    relative: np.ndarray,
    stereo_depth: np.ndarray,
    *,
    mode: str = DEFAULT_FUSION,
    kind: str = "depth",
    keep_stereo: bool | None = None,
    guide: np.ndarray | None = None,
    plane_fill: bool = False,
    plane_fill_min_px: int = MIN_PLANE_FILL_PX,
    plane_fill_inner_px: int = 0,
) -> FusionResult:
    """Fuse a relative depth with the cleaned stereo depth (paper eq. 3–8).

    Parameters
    ----------
    relative : ndarray, shape (H, W), float32
        The monocular prior ``D_rel``, finite everywhere.
    stereo_depth : ndarray, shape (H, W), float32, mm
        Cleaned stereo depth ``D_abs``, NaN where none; at least one finite pixel.
    mode : {"paper", "inverse", "robust"}
        How stage one aligns the prior (module docstring).
    kind : {"depth", "inverse_depth"}
        What the prior's values are like.
    keep_stereo : bool or None, optional
        Where the stereo depth has a value, the fused depth is that value; eq. 8's blend fills
        the other pixels (module docstring, "What the product adds"). None (default): on for
        ``"inverse"`` and ``"robust"``, off for ``"paper"``, which stays eq. 3–8 exactly.
    guide : ndarray, shape (H, W), optional
        The rectified left image: ``Interp`` then splits a hole at the strongest significant
        image edge in it instead of bridging it with a ramp (:func:`ocfn.interpolate.fill_holes`).
        Default None: the scan-line interpolation of the paper's ``Interp``.
    plane_fill : bool
        In each hole of at least ``plane_fill_min_px`` whose stereo rim is one plane,
        ``D_scaled`` is that plane (:func:`ocfn.planefill.rim_plane_fill`), so eq. 8 fills the
        hole with it. Off by default (and not part of the paper's eq. 3–8).
    plane_fill_min_px, plane_fill_inner_px : int
        The least hole area the plane fill considers, and the distance from a hole inside
        which its rim's stereo is not used (the pipeline passes the refinement's reach).

    Returns
    -------
    FusionResult
        ``depth`` is ``D_fused`` (eq. 8), ``weight`` is ``w`` (eq. 7), ``certainty`` is ``C``
        (eq. 6), ``scaled`` is ``D_scaled`` (eq. 5); ``timings_s`` has ``fit``, ``confidence``,
        ``smoothing``, ``interpolation`` and ``blend``.
    """
    if mode not in FUSION_MODES:
        raise ValueError(f"fusion mode must be one of {', '.join(FUSION_MODES)}; got {mode!r}")
    if kind not in ("depth", "inverse_depth"):
        raise ValueError(f"prior kind must be 'depth' or 'inverse_depth', got {kind!r}")
    relative = np.asarray(relative)
    stereo_depth = np.asarray(stereo_depth, dtype=np.float32)
    if relative.ndim != 2 or relative.shape != stereo_depth.shape:
        raise FrameError(
            f"relative depth {relative.shape} and stereo depth {stereo_depth.shape} must be "
            "2-D maps of the same shape"
        )
    relative = relative.astype(np.float32, copy=False)
    if not np.isfinite(relative).all():
        raise FrameError(
            "the monocular prior holds NaN or inf values; it must be finite everywhere"
        )
    timings: dict[str, float] = {}
    warnings: list[str] = []

    t0 = time.perf_counter()
    if mode == "inverse":  # the prior as inverse depth, fitted to 1/D_abs
        space = "inverse"
        prior = _prior_in_space(relative, kind, space)
    else:  # paper: the raw prior fitted to D_abs (eq. 3-4); robust: in the prior's own space
        space = "inverse" if (mode == "robust" and kind == "inverse_depth") else "depth"
        prior = relative
    fit = fit_scale(prior, stereo_depth, space=space, robust=(mode == "robust"))
    if fit.a == 0.0:
        warnings.append("the monocular prior is constant over the stereo pixels: scale a set to 0")
        log.debug("fuse: constant prior, falling back to the mean stereo depth (a = 0)")
    log.debug("fuse: mode %s, %s fit in %s space on %d px: a = %.6g, b = %.6g", mode,
              "robust" if fit.robust else "least-squares", space, fit.n, fit.a, fit.b)
    far_mm = 10.0 * float(np.nanmax(stereo_depth)) if space == "inverse" else np.inf
    scaled = apply_scale(prior, fit, far_mm=far_mm)
    t1 = time.perf_counter()
    timings["fit"] = t1 - t0
    plane_filled = 0.0
    if plane_fill:  # holes in one plane take that plane (ocfn.planefill)
        planes = rim_plane_fill(stereo_depth, min_area_px=plane_fill_min_px,
                                inner_px=plane_fill_inner_px)
        np.copyto(scaled, planes.depth, where=np.isfinite(planes.depth))
        plane_filled = planes.fraction
        log.debug("fuse: %d of %d holes of >= %d px filled with their rim's plane (%.1f %% of "
                  "the view)", planes.filled, planes.holes, plane_fill_min_px,
                  100.0 * plane_filled)
        now = time.perf_counter()
        timings["plane_fill"] = now - t1
        t1 = now

    certainty = confidence_map(stereo_depth, scaled)
    t2 = time.perf_counter()
    timings["confidence"] = t2 - t1

    weight = fusion_weight(certainty)
    t3 = time.perf_counter()
    timings["smoothing"] = t3 - t2

    needed = weight < 1.0
    interp = fill_holes(stereo_depth, where=needed, guide=guide)
    t4 = time.perf_counter()
    timings["interpolation"] = t4 - t3

    # D_fused = D_scaled + (1 - w)·(Interp - D_scaled): dense, with 0 where Interp is not needed
    correction = interp - scaled
    correction *= np.float32(1.0) - weight
    np.copyto(correction, np.float32(0.0), where=~needed)
    fused = scaled + correction
    if keep_stereo is None:
        keep_stereo = mode != "paper"
    if keep_stereo:  # the product's snap: stereo pixels pass through (module docstring)
        answered = np.isfinite(stereo_depth)
        np.copyto(fused, stereo_depth, where=answered)
    timings["blend"] = time.perf_counter() - t4
    return FusionResult(
        depth=fused,
        scaled=scaled,
        certainty=certainty,
        weight=weight,
        fit=fit,
        timings_s=timings,
        interp_fraction=float(np.count_nonzero(needed)) / needed.size,
        warnings=warnings,
        plane_filled_fraction=plane_filled,
    )
