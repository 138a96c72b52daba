"""A calibration capture's own fit: the run's board frames calibrated into ``calibrated.json``."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import runformat
from inspection.errors import CameraError
from inspection.recipe import CaptureSpec
from inspection.store import RunStore, read_frame

if TYPE_CHECKING:
    from ocfn.calibration import Calibration


def solve_calibration(store: RunStore, spec: CaptureSpec, reference: Calibration
                      ) -> dict[str, Any]:
    """Calibrate from the run's board frames (``inspection.calibrate``) into ``calibrated.json``.

    Parameters
    ----------
    store : the run folder, whose journal names the frames
    spec : the recipe's ``[capture]`` table (board and square size, mm)
    reference : the calibration the run started with (its view layout; the values compared)

    Returns
    -------
    dict
        The fit's summary for the manifest: RMS reprojection error (px), frames used and failed,
        and the baseline (mm) and fx (px) found beside those of ``reference``. A fit above the
        RMS limit (``rms_gate``, as ``ocfn calibrate``) writes no file and says why.
    """
    from inspection.calibrate import Layout, calibrate_stereo, rms_gate
    from ocfn.calibration import DEFAULT_MAX_RMS_PX, save_calibration

    frames = [(path, read_frame(store.path(path)))
              for entry in store.manifest["steps"] for path in entry.get("frames", [])]
    try:
        fit = calibrate_stereo(frames, board=spec.board, square_mm=spec.square_mm,
                               layout=Layout.from_calibration(reference))
    except CameraError as exc:
        return {"rms_px": None, "error": str(exc), "frames_used": 0}
    gate = rms_gate(fit, DEFAULT_MAX_RMS_PX)
    if gate is not None:  # above the RMS limit, as ``ocfn calibrate``: no file, and why
        return {"rms_px": None, "error": f"{gate}; no {runformat.CALIBRATED} written",
                "frames_used": len(fit.used), "failed": fit.failed}
    save_calibration(fit.calibration, store.path(runformat.CALIBRATED))
    new = fit.calibration
    fx_ref, fx_new = float(reference.left.K[0][0]), float(new.left.K[0][0])
    return {"file": runformat.CALIBRATED, "rms_px": fit.rms_px, "frames_used": len(fit.used),
            "failed": fit.failed, "baseline_mm": float(new.baseline_mm),
            "reference_baseline_mm": float(reference.baseline_mm),
            "baseline_error_pct": 100.0 * (new.baseline_mm - reference.baseline_mm)
            / reference.baseline_mm,
            "fx_px": fx_new, "reference_fx_px": fx_ref,
            "fx_error_pct": 100.0 * (fx_new - fx_ref) / fx_ref}


__all__ = ["solve_calibration"]
