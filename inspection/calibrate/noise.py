"""How much of the corners' error is the sensor's noise: a parametric bootstrap per view.

A corner's error has two parts. One is fixed by the scene as it was captured (the print, its
grain, the optics, a rendering's texel grid): it comes back if the same pose is captured again.
The other is the sensor's noise, drawn anew with every capture. The fit's residuals hold both,
so the covariance from them (:mod:`inspection.calibrate.uncertainty`) is what a *re-captured*
board scatters by. What repeated captures of the *same* poses scatter by — the repeatability —
needs the noise part alone, and the residuals cannot split it off. It is measured here:

1. **The pixel noise** of each view, as the sensor makes it: variance ``a + b·I`` (read noise
   and shot noise) from the view itself. The 3 × 3 Laplacian-type mask ``[1 −2 1; −2 4 −2;
   1 −2 1]`` cancels any locally linear or quadratic image and leaves 36 σ² of white noise; its
   robust spread (MAD) on the view's smoothest pixels, in bins of brightness, gives σ²(I), to
   which a line is fitted (:func:`pixel_noise`).
2. **The corners' response** to that noise: the view is given ``draws`` further noise fields of
   that variance, and its corners are measured again the way they were measured (the same
   ``cornerSubPix`` window from the found corners, for a chessboard; the ChArUco detector
   again, for a ChArUco board); each coordinate's variance over the draws is its response
   (:func:`corner_noise`). The view's own noise is still in every draw and makes the response
   larger than a clean view's would be (measured on the rig: 1.22–1.26× in variance, since the
   ``cornerSubPix`` equations weigh every pixel's gradient, noise included). The same is
   measured on the view with one more noise field in it (twice the noise), and the pooled
   variance extrapolated linearly back to no noise of its own, ``2 V₁ − V₂`` (the rig: 0.86–1.16×
   the spread of real repeated captures of one pose; the extrapolation factor ``2 − V₂/V₁`` is
   held in [0.5, 1]).

The corner coordinates' variances so found go into the middle of the fit's sandwich,
``A⁻¹ Jᵀ diag(v) J A⁻¹`` (``A = JᵀJ``: the fit is unweighted), which gives the covariance the
sensor noise alone puts on the parameters
(:func:`inspection.calibrate.uncertainty.stereo_uncertainty`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cv2
import numpy as np

from inspection.calibrate.board import Board
from inspection.calibrate.corners import ViewCorners, refine_chessboard, stretch_limits, to_8bit
from ocfn.image import grey

#: noise fields drawn per view, at each of the two noise levels (module doc)
DRAWS = 6

#: below this pixel noise (DN, at the board's median level) the view holds no measurable sensor
#: noise: less than its integer steps carry, as in lossy-compressed (JPEG) frames, whose
#: compression removes the noise from flat areas
MIN_PIXEL_NOISE_DN = 0.5

_LAPLACE = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float32)


@dataclass(frozen=True)
class PixelNoise:
    """Variance of one pixel's noise, ``offset_dn2 + shot_dn · I`` (DN², I the value in DN).

    ``shot_dn`` is the shot noise's DN per electron-equivalent; ``offset_dn2`` the intercept at
    I = 0, the read noise less the shot noise's share of the black level (so it may be
    negative: a sensor's values start at its black level, not at 0).
    """

    offset_dn2: float
    shot_dn: float

    def sigma(self, image: np.ndarray) -> np.ndarray:
        """Standard deviation of the noise at every pixel of ``image`` (DN), float32."""
        var = self.offset_dn2 + self.shot_dn * np.clip(image.astype(np.float32), 0.0, None)
        return np.sqrt(np.clip(var, 0.0, None)).astype(np.float32)


def pixel_noise(view: np.ndarray, *, bins: int = 16) -> PixelNoise:
    """The view's pixel noise, ``σ²(I) = a + b·I``, from the view itself (module doc, step 1).

    The smoothest quarter of the pixels (smallest gradient of the view smoothed with σ = 3 px) is
    split into ``bins`` brightness bins of equal width (over its 0.5–99.5 % range); in each
    with 200 pixels or more, ``(1.4826 · MAD)² / 36`` of the Laplacian-type response estimates
    σ²; a line through the bins (least squares weighted by their counts, ``b ≥ 0``, positive
    over the bins' range; else the bins' mean) is the model.
    """
    img = grey(np.asarray(view), name="view").astype(np.float32)
    lap = cv2.filter2D(img, -1, _LAPLACE, borderType=cv2.BORDER_REFLECT)[1:-1, 1:-1]
    # smoothed enough that the selection of flat pixels hardly depends on their own noise
    # (selecting on a noisy gradient keeps the pixels whose noise happens to be small)
    smooth = cv2.GaussianBlur(img, (0, 0), 3.0)
    grad = np.hypot(cv2.Sobel(smooth, cv2.CV_32F, 1, 0), cv2.Sobel(smooth, cv2.CV_32F, 0, 1))
    level, grad = smooth[1:-1, 1:-1].ravel(), grad[1:-1, 1:-1].ravel()
    lap = lap.ravel()
    flat = grad <= np.quantile(grad, 0.25)
    level, lap = level[flat], lap[flat]
    lo, hi = np.quantile(level, [0.005, 0.995])
    edges = np.linspace(lo, hi, bins + 1) if hi > lo else np.array([lo, lo + 1.0])
    means, variances, counts = [], [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = (level >= a) & (level <= b)
        if sel.sum() < 200:
            continue
        x = lap[sel]
        mad = float(np.median(np.abs(x - np.median(x))))
        means.append(float(level[sel].mean()))
        variances.append((1.4826 * mad) ** 2 / 36.0)
        counts.append(float(sel.sum()))
    if not means:
        return PixelNoise(0.0, 0.0)
    m, v, n = np.asarray(means), np.asarray(variances), np.asarray(counts)
    shot, offset = 0.0, float(np.average(v, weights=n))
    if len(m) >= 2 and np.ptp(m) > 0:
        b, a = np.polyfit(m, v, 1, w=np.sqrt(n))
        if b >= 0 and a + b * m.min() > 0:
            shot, offset = float(b), float(a)
    return PixelNoise(offset, shot)


def _remeasure(img8: np.ndarray, found: ViewCorners, board: Board, origin: np.ndarray
               ) -> np.ndarray:
    """The found corners measured again on ``img8``, a part of the view whose top-left pixel is
    ``origin`` (module doc, step 2); (N, 2) px in the view, NaN where a corner is lost."""
    if board.kind == "charuco":
        detector = cv2.aruco.CharucoDetector(board.cv_charuco())
        corners, ids, _, _ = detector.detectBoard(img8)
        out = np.full((len(found.ids), 2), np.nan, np.float64)
        if ids is None:
            return out
        pos = {int(k): i for i, k in enumerate(ids.ravel())}
        pts = corners.reshape(-1, 2) + origin
        for j, k in enumerate(found.ids):
            if int(k) in pos:
                out[j] = pts[pos[int(k)]]
        return out
    start = found.points.reshape(-1, 2) - origin
    refined = refine_chessboard(img8, start, board.inner).reshape(-1, 2)
    return refined.astype(np.float64) + origin


def corner_noise(view: np.ndarray, found: ViewCorners, board: Board, *, draws: int = DRAWS,
                 rng: np.random.Generator | None = None) -> tuple[np.ndarray, PixelNoise]:
    """Variance (px²) of each of ``found``'s corner coordinates from the sensor noise alone.

    ``draws`` noise fields of the view's own pixel noise (:func:`pixel_noise`, measured on the
    part of the view that holds the board: the corners' extent and a square's width around it)
    are added to that part, which is stretched to 8 bits as the whole view was; the corners are
    measured again as they were found. Returns every corner's x and y variance over the draws,
    (N, 2), scaled by the view's extrapolation to no noise of its own (module doc; a corner
    lost in every draw gets the mean of the others), with the noise model; all NaN when the
    view's pixel noise is below :data:`MIN_PIXEL_NOISE_DN` (nothing to bootstrap from). Each
    entry is good to about ``√(2 / (draws − 1))`` alone and far better summed over a fit's
    corners.
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    img = grey(np.asarray(view), name="view")
    limits = stretch_limits(img)
    pts = found.points.reshape(-1, 2)
    if len(pts) >= 2:
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        margin = float(np.median(gaps)) + 8.0  # a square and the refinement's reach
    else:
        margin = 32.0
    h, w = img.shape
    x0, y0 = (max(0, int(np.floor(v - margin))) for v in pts.min(axis=0))
    x1, y1 = int(min(w, np.ceil(pts[:, 0].max() + margin))), int(min(h, np.ceil(
        pts[:, 1].max() + margin)))
    part = img[y0:y1, x0:x1]
    model = pixel_noise(part)  # the board's own squares span the brightness that matters
    if float(model.sigma(np.array([np.median(part)]))[0]) < MIN_PIXEL_NOISE_DN:
        return np.full((len(pts), 2), np.nan), model
    origin = np.array([x0, y0], np.float64)
    sigma = model.sigma(part)
    top = float(np.iinfo(img.dtype).max) if np.issubdtype(img.dtype, np.integer) else np.inf

    def noisy(base: np.ndarray) -> np.ndarray:
        out = np.clip(base + sigma * rng.standard_normal(part.shape, np.float32), 0.0, top)
        return np.rint(out).astype(img.dtype) if np.issubdtype(img.dtype, np.integer) else out

    def spread(base: np.ndarray) -> np.ndarray:
        """Each corner coordinate's variance over ``draws`` noise fields added to ``base``."""
        pts = np.stack([_remeasure(to_8bit(noisy(base), limits), found, board, origin)
                        for _ in range(max(2, draws))])
        with warnings.catch_warnings():  # a corner seen in fewer than two draws: NaN
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanvar(pts, axis=0, ddof=1)

    once = part.astype(np.float32)
    twice = once + sigma * rng.standard_normal(part.shape, np.float32)
    v1, v2 = spread(once), spread(twice)
    ok1, ok2 = np.isfinite(v1), np.isfinite(v2)
    if not ok1.any() or not ok2.any():
        return np.full(v1.shape, np.nan), model
    # the view's own noise adds to the response; extrapolate the pooled spread to none (below)
    m1, m2 = float(v1[ok1].mean()), float(v2[ok2].mean())
    factor = min(1.0, max(0.5, 2.0 - m2 / m1)) if m1 > 0 else 1.0
    var = np.where(ok1, v1, m1) * factor
    return var, model
