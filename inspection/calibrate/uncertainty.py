"""Standard uncertainties (k = 1) of a stereo calibration's parameters.

The stated covariance is clustered by frame (a sandwich estimator): each frame's board pose
and corner errors are one draw, independent of the other frames', while the corners of one frame
may share errors (printing, lighting, the corner detector's bias, a rendering's texel grid), so
neighbouring corners' residuals are not independent. The Gauss-Newton covariance
``σ² (JᵀJ)⁻¹``, which assumes every corner coordinate independent, is recorded beside it.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from inspection.calibrate.noise import MIN_PIXEL_NOISE_DN

_VIEW_NAMES = ("fx_px", "fy_px", "cx_px", "cy_px")


def _n_dist(fit_k3: bool) -> int:
    """Distortion coefficients fitted per view: k1 k2 p1 p2 (and k3)."""
    return 5 if fit_k3 else 4


def _unpack(p: np.ndarray, nd: int):
    nv = 4 + nd

    def view(q):
        K = np.array([[q[0], 0, q[2]], [0, q[1], q[3]], [0, 0, 1]], np.float64)
        dist = np.zeros(5)
        dist[:nd] = q[4:nv]
        return K, dist
    Kl, dl = view(p[0:nv])
    Kr, dr = view(p[nv:2 * nv])
    g = 2 * nv
    return Kl, dl, Kr, dr, p[g:g + 3], p[g + 3:g + 6]


def _residuals(p, objs, lp, rp, nd: int) -> np.ndarray:
    Kl, dl, Kr, dr, rv, T = _unpack(p, nd)
    g = 2 * (4 + nd) + 6
    R = cv2.Rodrigues(rv)[0]
    out = []
    for f, (o, a, b) in enumerate(zip(objs, lp, rp, strict=True)):
        rf, tf = p[g + 6 * f: g + 3 + 6 * f], p[g + 3 + 6 * f: g + 6 + 6 * f]
        pl, _ = cv2.projectPoints(o, rf, tf, Kl, dl)
        Rr = R @ cv2.Rodrigues(rf)[0]
        pr, _ = cv2.projectPoints(o, cv2.Rodrigues(Rr)[0], R @ tf + T, Kr, dr)
        out.append((pl - a).ravel())
        out.append((pr - b).ravel())
    return np.concatenate(out)


def _rectified_focal(p: np.ndarray, size: tuple[int, int], nd: int) -> float:
    from ocfn.rectify import DEFAULT_ALPHA

    Kl, dl, Kr, dr, rv, T = _unpack(p, nd)
    _, _, P1, _, _, _, _ = cv2.stereoRectify(Kl, dl, Kr, dr, size, cv2.Rodrigues(rv)[0],
                                             T.reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY,
                                             alpha=DEFAULT_ALPHA, newImageSize=size)
    return float(P1[0, 0])


def corner_noise_variance(r: np.ndarray, ids: list[np.ndarray], inner: tuple[int, int]
                          ) -> float:
    """Variance (px²) of the corners' independent noise, from the fit's residuals ``r``.

    Along each board row, the second difference ``r[i] − 2 r[i+1] + r[i+2]`` of three
    neighbouring corners' residuals cancels the model's smooth misfit and keeps 6 σ² of white
    corner noise; pooled over x and y, both views and every frame.
    """
    cols = inner[0]
    out, at = [], 0
    for frame_ids in ids:
        n = len(frame_ids)
        for _ in range(2):  # left view, then right view
            res = r[at:at + 2 * n].reshape(n, 2)
            at += 2 * n
            pos = {int(k): i for i, k in enumerate(frame_ids)}
            for k, i in pos.items():
                if k % cols <= cols - 3 and k + 1 in pos and k + 2 in pos:
                    out.append(res[i] - 2 * res[pos[k + 1]] + res[pos[k + 2]])
    if len(out) < 10:
        return float("nan")
    return float(np.mean(np.square(out)) / 6.0)


def frame_clustered_covariance(J: np.ndarray, r: np.ndarray, frames: list[slice],
                               A_inv: np.ndarray | None = None) -> np.ndarray:
    """Sandwich covariance of a least-squares fit, clustered by frame (Bell-McCaffrey CR2).

    ``A⁻¹ (Σ_f J_fᵀ r̃_f r̃_fᵀ J_f) A⁻¹`` with ``A = JᵀJ``, ``J_f``, ``r_f`` frame ``f``'s rows
    of the Jacobian and residuals and ``r̃_f = (I − H_ff)^(-1/2) r_f`` (``H_ff = J_f A⁻¹ J_fᵀ``,
    pseudo-inverse root: a frame's own pose fits some of its residuals away exactly). It assumes
    the frames independent and nothing about the corners within a frame: correlated corner
    errors are counted as they are (positively correlated ones raise σ, anti-correlated ones
    lower it); with independent corner noise it agrees with the Gauss-Newton ``σ² A⁻¹``. Its own
    relative uncertainty is about ``1/√(2 (frames − 1))``. ``A_inv``: ``(JᵀJ)⁻¹`` when the caller
    has it already.
    """
    if A_inv is None:
        A_inv = np.linalg.pinv(J.T @ J)
    meat = np.zeros_like(A_inv)
    for rows in frames:
        Jf, rf = J[rows], r[rows]
        w, V = np.linalg.eigh(np.eye(len(rf)) - Jf @ A_inv @ Jf.T)
        inv_root = np.where(w > 1e-8, 1.0 / np.sqrt(np.clip(w, 1e-8, None)), 0.0)
        score = Jf.T @ (V @ (inv_root * (V.T @ rf)))
        meat += np.outer(score, score)
    return A_inv @ meat @ A_inv


def stereo_uncertainty(objs, lp, rp, Kl, dl, Kr, dr, R, T, rvecs, tvecs,
                       size: tuple[int, int], ids: list[np.ndarray] | None = None,
                       inner: tuple[int, int] | None = None, fit_k3: bool = False,
                       corner_noise_var: list[tuple[np.ndarray, np.ndarray]] | None = None,
                       pixel_noise: list[tuple[Any, Any]] | None = None) -> dict[str, Any]:
    """Standard uncertainties (k = 1) of the stereo fit's parameters.

    ``J`` is the central-difference Jacobian of the reprojection residuals at the optimum over
    both views' fx, fy, cx, cy, k1, k2, p1, p2 (and k3 with ``fit_k3``), the rotation vector,
    T and every frame's board pose. The stated σ come from the frame-clustered sandwich
    covariance (:func:`frame_clustered_covariance`); the Gauss-Newton ``σ² (JᵀJ)⁻¹`` with
    ``σ² = Σr² / (m − n)`` (independent corners, OpenCV's convention) is recorded under
    ``gauss_newton``. ``corner_noise_px`` is the corners' white noise from the residuals'
    second differences along the rows (:func:`corner_noise_variance`). The baseline's σ is
    ``T``'s projected on its direction; the rectified focal length's (``P1[0, 0]`` of
    ``stereoRectify`` as :mod:`ocfn.rectify` calls it) by first-order propagation. A
    coefficient held fixed (k3 unless ``fit_k3``) has σ 0.

    With ``corner_noise_var`` (per frame, the left and right view's (N, 2) variances of every
    corner coordinate from the sensor noise alone, px²: :mod:`inspection.calibrate.noise`) the
    block ``sensor_noise`` holds the covariance that noise alone puts on the parameters of this
    unweighted fit, the sandwich ``A⁻¹ Jᵀ diag(v) J A⁻¹``: the **repeatability**, what
    calibrations of the same poses captured again scatter by. The stated σ (the clustered
    covariance) also hold the corners' errors fixed by the scene, which a re-captured board
    does not repeat.
    ``pixel_noise`` (per frame, each view's :class:`~inspection.calibrate.noise.PixelNoise`)
    is recorded with it.
    """
    nd = _n_dist(fit_k3)
    nv = 4 + nd
    ng = 2 * nv + 6
    start = [Kl[0, 0], Kl[1, 1], Kl[0, 2], Kl[1, 2], *np.ravel(dl)[:nd],
             Kr[0, 0], Kr[1, 1], Kr[0, 2], Kr[1, 2], *np.ravel(dr)[:nd],
             *cv2.Rodrigues(np.asarray(R, np.float64))[0].ravel(), *np.ravel(T)]
    for rv, tv in zip(rvecs, tvecs, strict=True):
        start += [*np.ravel(rv), *np.ravel(tv)]
    p0 = np.asarray(start, np.float64)
    objs = [np.asarray(o, np.float64).reshape(-1, 3) for o in objs]
    lp = [np.asarray(a, np.float64).reshape(-1, 1, 2) for a in lp]
    rp = [np.asarray(b, np.float64).reshape(-1, 1, 2) for b in rp]
    r0 = _residuals(p0, objs, lp, rp, nd)
    steps = np.maximum(np.abs(p0) * 1e-6, 1e-7)
    J = np.empty((r0.size, p0.size))
    for k in range(p0.size):
        d = np.zeros_like(p0)
        d[k] = steps[k]
        J[:, k] = (_residuals(p0 + d, objs, lp, rp, nd) - _residuals(p0 - d, objs, lp, rp, nd)
                   ) / (2 * steps[k])
    frames, at = [], 0
    for o in objs:
        frames.append(slice(at, at + 4 * len(o)))  # x, y of every corner in both views
        at += 4 * len(o)
    dof = max(r0.size - p0.size, 1)
    s2_fit = float(r0 @ r0) / dof
    s2_white = (corner_noise_variance(r0, ids, inner) if ids is not None and inner is not None
                else float("nan"))
    A_inv = np.linalg.pinv(J.T @ J)
    cov_gn = s2_fit * A_inv
    cov_cl = frame_clustered_covariance(J, r0, frames, A_inv)
    # stereoRectify's focal is only smooth on steps well above its internal precision
    lens = [1e-4, 1e-4, 1e-5, 1e-5, 1e-5][:nd]
    rect_steps = [1e-4 * p0[0], 1e-4 * p0[1], 0.05, 0.05, *lens,
                  1e-4 * p0[nv], 1e-4 * p0[nv + 1], 0.05, 0.05, *lens,
                  1e-5, 1e-5, 1e-5, *([1e-4 * float(np.linalg.norm(T))] * 3)]
    grad = np.zeros(ng)
    for k in range(ng):
        d = np.zeros_like(p0)
        d[k] = rect_steps[k]
        grad[k] = (_rectified_focal(p0 + d, size, nd) - _rectified_focal(p0 - d, size, nd)) / (
            2 * rect_steps[k])
    T = np.ravel(T).astype(np.float64)
    g = T / np.linalg.norm(T)

    def summary(cov: np.ndarray) -> dict[str, Any]:
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))

        def view(o):
            out: dict[str, Any] = {n: float(sd[o + i]) for i, n in enumerate(_VIEW_NAMES)}
            out["dist"] = [float(v) for v in sd[o + 4:o + nv]] + [0.0] * (5 - nd)
            return out
        t = slice(2 * nv + 3, 2 * nv + 6)
        return {"left": view(0), "right": view(nv),
                "rvec_rad": [float(v) for v in sd[2 * nv:2 * nv + 3]],
                "T_mm": [float(v) for v in sd[t]],
                "baseline_mm": float(np.sqrt(max(g @ cov[t, t] @ g, 0.0))),
                "rectified_focal_px": float(np.sqrt(max(grad @ cov[:ng, :ng] @ grad, 0.0)))}

    held = "" if fit_k3 else "; k3 fixed at 0"
    extra: dict[str, Any] = {}
    if corner_noise_var is not None and len(corner_noise_var) == len(objs):
        v = np.concatenate([np.concatenate([np.asarray(vl, np.float64).ravel(),
                                            np.asarray(vr, np.float64).ravel()])
                            for vl, vr in corner_noise_var])
        if v.size == r0.size and not np.isfinite(v).all():
            extra["sensor_noise"] = {
                "measured": False,
                "reason": "the frames hold no measurable sensor noise (below "
                          f"{MIN_PIXEL_NOISE_DN:g} DN at the board's median level in some view: "
                          "lossy-compressed frames lose it); the repeatability is not stated"}
        elif v.size == r0.size:
            cov_noise = A_inv @ (J.T @ (v[:, None] * J)) @ A_inv
            per_view = [np.mean([np.mean(np.asarray(pair[k])) for pair in corner_noise_var])
                        for k in (0, 1)]
            extra["sensor_noise"] = {
                "measured": True,
                "method": "the repeatability: A^-1 J^T diag(v) J A^-1, v each corner "
                          "coordinate's variance from the sensor noise alone (a parametric "
                          "bootstrap: the view's own pixel noise added again, the corners "
                          "measured again)",
                "corner_noise_px": {"left": float(np.sqrt(per_view[0])),
                                    "right": float(np.sqrt(per_view[1]))},
                **({"pixel_noise_dn2": {
                    side: {"offset": float(np.median([p[k].offset_dn2 for p in pixel_noise])),
                           "shot_per_dn": float(np.median([p[k].shot_dn for p in pixel_noise]))}
                    for k, side in enumerate(("left", "right"))}} if pixel_noise else {}),
                **summary(cov_noise),
            }
    return {
        "method": "frame-clustered sandwich covariance of the joint stereo fit (CR2: "
                  "A^-1 sum_f J_f^T r~_f r~_f^T J_f A^-1, A = J^T J, J the central-difference "
                  f"Jacobian of the reprojection residuals at the optimum; m = {r0.size} "
                  f"residuals, n = {p0.size} parameters, {len(objs)} frames){held}",
        "frames": len(objs),
        "residual_rms_px": float(np.sqrt(s2_fit)),
        "corner_noise_px": float(np.sqrt(s2_white)) if np.isfinite(s2_white) else None,
        **summary(cov_cl),
        "gauss_newton": {"method": "sigma^2 (J^T J)^-1, sigma^2 = SSR/(m-n) = "
                                   f"({np.sqrt(s2_fit):.4g} px)^2 (independent corners)",
                         **summary(cov_gn)},
        **extra,
    }
