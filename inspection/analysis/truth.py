"""Depth maps against the virtual rig's ground truth (``truth_comparison`` in the journal)."""

from __future__ import annotations

from typing import Any

import numpy as np

from inspection.errors import RunError


def measured_stereo(result: Any) -> np.ndarray:
    """The stereo depth a measurement uses: the refined pixels alone where the result says
    which (:meth:`ocfn.pipeline.DepthResult.measured_stereo_depth`), else ``stereo_depth``."""
    measured = getattr(result, "measured_stereo_depth", None)
    return measured() if callable(measured) else result.stereo_depth


def truth_comparison(result: Any, truth: np.ndarray, labels: np.ndarray | None,
                     names: dict[int, str]) -> dict[str, Any]:
    """Fused (OCFN) and stereo-only depth against the ground truth, whole view and by object.

    The stereo depth is the one measurements use: the refined pixels
    (:meth:`ocfn.pipeline.DepthResult.measured_stereo_depth`) where the result says which.
    """
    stereo = measured_stereo(result)
    out: dict[str, Any] = {"fused": depth_against_truth(result.depth, truth),
                           "stereo": depth_against_truth(stereo, truth)}
    if labels is not None and names:
        out["by_object"] = {
            name: {"fused": depth_against_truth(result.depth, truth, where=labels == label),
                   "stereo": depth_against_truth(stereo, truth, where=labels == label)}
            for label, name in sorted(names.items())}
    return out


def depth_against_truth(depth: np.ndarray, truth: np.ndarray, *,
                        where: np.ndarray | None = None) -> dict[str, float | None]:
    """Coverage and error of a depth map against the virtual rig's ground truth.

    ``coverage`` is the fraction of the pixels that see a surface (finite truth; inside
    ``where`` if given) with a finite depth; ``rmse_mm``, ``mean_error_mm`` (bias),
    ``median_abs_error_mm`` and ``within_1pct`` (share with |error| <= 1 % of the true depth)
    are over those.
    """
    depth = np.asarray(depth, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if depth.shape != truth.shape:
        raise RunError(f"depth {depth.shape} and ground truth {truth.shape} differ in shape")
    seen = np.isfinite(truth) if where is None else np.isfinite(truth) & where
    both = seen & np.isfinite(depth)
    n_seen = int(seen.sum())
    if not both.any():
        return {"coverage": 0.0 if n_seen else None, "rmse_mm": None, "mean_error_mm": None,
                "median_abs_error_mm": None, "within_1pct": None, "n_px": 0}
    error = depth[both] - truth[both]
    return {"coverage": float(both.sum() / n_seen), "rmse_mm": float(np.sqrt(np.mean(error ** 2))),
            "mean_error_mm": float(error.mean()),
            "median_abs_error_mm": float(np.median(np.abs(error))),
            "within_1pct": float(np.mean(np.abs(error) <= 0.01 * truth[both])),
            "n_px": int(both.sum())}


__all__ = ["depth_against_truth", "measured_stereo", "truth_comparison"]
