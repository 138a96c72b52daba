"""``ocfn veil``: measure the veil of unfocused light and add it to a calibration.

``ocfn veil FRAME --calib CALIB.json --out CALIB_WITH_VEIL.json``

FRAME is a raw capture of a small bright target on a black field (on the virtual rig the
``veil-target`` scene) taken with the camera the calibration describes. The measured focusing
efficiency, veil diameter and black level (:func:`ocfn.veil.measure_veil`) are written as the
new calibration's ``metadata["veil"]``; everything else is copied. The input calibration is
never changed, and an existing OUT is refused unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
from pathlib import Path

__all__ = ["register", "run_veil"]


def register(subparsers) -> None:
    """Add the ``veil`` sub-command to the ``ocfn`` dispatcher."""
    parser = subparsers.add_parser(
        "veil",
        help="measure the unfocused light's veil from a bright-target capture",
        description="Measure the veil of unfocused light (focusing efficiency, the veil's "
        "diameter on the sensor, the black level) from one raw capture of a small bright "
        "target on a black field, and write a copy of the calibration with it in "
        "metadata.veil. ocfn depth and ocfn run then take the veil out of every raw frame "
        "before matching (docs/pipeline.md).",
    )
    parser.add_argument("frame", type=Path, help="raw frame of the bright target on black")
    parser.add_argument("--calib", required=True, type=Path,
                        help="the camera's calibration JSON (its ROIs say where the views lie)")
    parser.add_argument("--out", required=True, type=Path,
                        help="where to write the calibration with metadata.veil")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    parser.set_defaults(func=run_veil)


def run_veil(args: argparse.Namespace) -> int:
    """Handler of ``ocfn veil``; 0 when the calibration is written."""
    from ocfn.calibration import load_calibration, save_calibration
    from ocfn.errors import CalibrationError
    from ocfn.io import read_frame
    from ocfn.veil import measure_veil

    cal = load_calibration(args.calib)
    out = Path(args.out)
    if out.resolve() == Path(args.calib).resolve():
        raise CalibrationError(f"--out {out} is the input calibration; write the measured one "
                               "to a new file")
    if out.exists() and not args.overwrite:
        raise CalibrationError(f"--out {out} exists; pass --overwrite to replace it")
    frame = read_frame(args.frame)
    if (frame.shape[1], frame.shape[0]) != tuple(cal.raw_size):
        raise CalibrationError(
            f"{args.frame}: the frame is {frame.shape[1]}x{frame.shape[0]} px but {args.calib} "
            f"describes a {cal.raw_size[0]}x{cal.raw_size[1]} px raw frame")
    fit = measure_veil(frame, (cal.left.roi, cal.right.roi))
    v = fit.veil
    print(f"focusing efficiency {100 * v.efficiency:.2f} %, veil diameter {v.diameter_px:.1f} "
          f"px, black level {v.black_level_dn:.2f} DN; target {fit.target_dn:.0f} DN above "
          f"black, model residual {fit.rms_dn:.3f} DN RMS on {fit.dark_cells} dark cells")
    meta = {**cal.metadata, "veil": fit.metadata(source=Path(args.frame).name)}
    written = save_calibration(replace(cal, metadata=meta), out)
    print(f"wrote {written}")
    return 0
