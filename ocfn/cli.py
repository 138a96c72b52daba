"""``ocfn depth``: depth maps from one raw frame or an already rectified pair (ARCHITECTURE §4).

``ocfn depth FRAME --calib CALIB.json --out DIR [--mono guided|none|onnx:MODEL.onnx]``
``ocfn depth --left L.png --right R.png --calib CALIB.json --out DIR``

Writes ``depth.tiff``, ``stereo_depth.tiff``, ``confidence.tiff`` (float32), ``disparity.pfm``
(``inf`` where unknown) and ``summary.json`` into DIR. Everything is written into a temporary
folder beside DIR that is renamed to DIR at the end, so a failure leaves nothing half-written;
an existing DIR is refused unless ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import exitcodes
from ocfn.defaults import DEFAULT_FUSION, DEFAULT_ON_REJECT, FUSION_MODES, ON_REJECT
from ocfn.outdir import OUTPUT_FILES, check_output_folder, make_staging, publish

__all__ = ["OUTPUT_FILES", "register", "run_depth"]

BIT_DEPTHS = (8, 10, 12, 14, 16)  # ocfn.image.BIT_DEPTHS, repeated so the parser imports no NumPy


def _depth_range(text: str) -> tuple[float, float] | str:
    """Parse ``MIN,MAX`` (mm) or ``auto``."""
    if text.strip().lower() == "auto":
        return "auto"
    try:
        near, far = (float(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected MIN,MAX in mm (e.g. 200,350) or auto, got {text!r}"
        ) from None
    if not (0 < near < far < float("inf")):
        raise argparse.ArgumentTypeError(f"need 0 < MIN < MAX mm, got {near},{far}")
    return near, far


def _pixel_count(text: str) -> int:
    """Parse a whole number of pixels, 0 or more."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of px, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a number of px >= 0, got {text!r}")
    return value


def register(subparsers) -> None:
    """Add the ``depth`` sub-command to the ``ocfn`` dispatcher."""
    parser = subparsers.add_parser(
        "depth",
        help="depth maps from a raw frame (or a rectified pair) and a calibration",
        description="Run the OCFN depth pipeline on one raw frame (both views side by side) or "
        "on an already rectified pair, and write depth.tiff, stereo_depth.tiff, "
        "confidence.tiff, disparity.pfm and summary.json into the output folder. A result "
        "whose depth is not metric (thin stereo support, a scene outside the depth range "
        "searched, a prior that does not fit the stereo) is said so on stderr and in "
        "summary.json (warnings, depth_is_metric: false); --strict refuses it.",
    )
    parser.add_argument(
        "frame",
        nargs="?",
        help="raw frame holding both views side by side, where the calibration's left.roi and "
        "right.roi say (default layout); 8/16-bit PNG or TIFF, or 8-bit JPEG (read with a "
        "warning: lossy compression biases sub-pixel matching); grey or colour",
    )
    parser.add_argument("--left", help="rectified left view (instead of FRAME; same file types)")
    parser.add_argument("--right", help="rectified right view (instead of FRAME)")
    parser.add_argument(
        "--calib",
        required=True,
        help="calibration: ocfn JSON (ARCHITECTURE §3); with --left/--right also a Middlebury "
        "calib.txt or a minimal rectified JSON (format ocfn-rectified/1: fx_px, cx_left_px, "
        "cx_right_px, cy_px, baseline_mm)",
    )
    parser.add_argument("--out", required=True, help="output folder (must not exist)")
    parser.add_argument(
        "--mono",
        default="guided",
        help="monocular prior: guided (default: edge-aware propagation of the stereo depth, "
        "no model), none, onnx:MODEL.onnx, or onnx (model path from OCFN_MONO_MODEL)",
    )
    parser.add_argument(
        "--fusion",
        default=DEFAULT_FUSION,
        choices=FUSION_MODES,
        help=f"fusion mode (default {DEFAULT_FUSION}; 'paper' is eq. 3-8 exactly)",
    )
    parser.add_argument(
        "--depth-range",
        type=_depth_range,
        metavar="MIN,MAX",
        help="working depth range in mm for the disparity search, or auto (default: the "
        "calibration's metadata depth_range_mm, else auto: a coarse pass on downsampled views "
        "over every disparity the calibration allows finds the scene's band, then the "
        "full-resolution search runs on it with a margin)",
    )
    parser.add_argument(
        "--bit-depth",
        type=int,
        choices=BIT_DEPTHS,
        help="significant bits of the frames, for grey levels in [0, 1] (default: a PNG's sBIT "
        "chunk, else the calibration's metadata bit_depth, else the file's: 8 or 16)",
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help=f"exit with status {exitcodes.NOT_METRIC} and write nothing when the depth is not "
        "metric (default: write it, with the warnings)",
    )
    parser.add_argument(
        "--min-region-px", type=_pixel_count, default=200,
        help="cleaning threshold, px (default 200)"
    )
    parser.add_argument(
        "--no-refine", action="store_true", help="skip the sub-pixel disparity refinement"
    )
    parser.add_argument(
        "--on-reject", choices=ON_REJECT, default=DEFAULT_ON_REJECT,
        help="what a matched pixel that the refinement cannot refine gets: nan (no disparity), "
        "start (SGBM's value, except where it matches nothing: denser, less precise) or keep "
        "(SGBM's value); summary.json's refined_fraction says how many were refined "
        f"(default {DEFAULT_ON_REJECT})")
    parser.add_argument(
        "--second-look", action="store_true",
        help="refine the pixels the refinement left unrefined once more, on the views without "
        "its pre-blur: a denser disparity and depth map on real views (answers, not "
        "measurements; summary.json's second_look_fraction says how many), at the cost of a "
        "second refinement (default off)")
    parser.add_argument(
        "--normalise", action="store_true",
        help="equalise each view's local contrast before the refinement and the verification "
        "(the zero-mean normalised SSD): more answers on views that differ in exposure or "
        "shading; on the card rig it costs accuracy (default off)")
    parser.add_argument(
        "--plane-fill", action="store_true",
        help="fill each hole whose stereo all round it lies on one plane with that plane (parts "
        "made of planes; summary.json's plane_filled_fraction says how much; default off: the "
        "prior fills every hole)")
    parser.add_argument(
        "--no-veil", action="store_true",
        help="keep the veil of unfocused light in a raw frame even when the calibration's "
        "metadata.veil describes it (written by 'ocfn veil'; default: taken out before matching; "
        "a rectified pair is always used as given)")
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an --out folder that 'ocfn depth' wrote before (never a "
                        "folder holding other files or an input)")
    parser.set_defaults(func=run_depth)


def _write_outputs(folder: Path, result) -> None:
    from ocfn.io import write_float_tiff, write_pfm

    write_float_tiff(folder / "depth.tiff", result.depth)
    write_float_tiff(folder / "stereo_depth.tiff", result.stereo_depth)
    write_float_tiff(folder / "confidence.tiff", result.confidence)
    write_pfm(folder / "disparity.pfm", result.disparity, nan_to_inf=True)
    text = json.dumps(result.summary(), indent=2)
    (folder / "summary.json").write_text(text + "\n", encoding="utf-8")


def _print_report(result, out: Path, stream) -> None:
    timings = result.timings_s
    print(f"{'stage':<14} {'ms':>9}", file=stream)
    for stage, seconds in timings.items():
        if stage != "total":
            print(f"{stage:<14} {seconds * 1e3:9.1f}", file=stream)
    print(f"{'total':<14} {timings['total'] * 1e3:9.1f}", file=stream)
    fit = result.fit
    height, width = result.depth.shape
    print(
        f"{width}x{height} px, stereo on {100 * result.valid_fraction:.1f} % of the pixels, "
        f"mono {result.options.mono}, fusion {result.options.fusion}: "
        f"a = {fit['a']:.6g}, b = {fit['b']:.6g}, N = {fit['n']}",
        file=stream,
    )
    summary = result.summary()
    if summary["depth_mm"]:
        unit = "mm" if result.depth_is_metric else "(relative)"
        stats = summary["depth_mm"]
        print(
            f"depth {unit}: min {stats['min']:.3f}, median {stats['median']:.3f}, "
            f"max {stats['max']:.3f}",
            file=stream,
        )
    rng = summary.get("depth_range") or {}
    if rng.get("depth_range_mm"):
        near, far = rng["depth_range_mm"]
        band = rng.get("disparity_band_px") or [float("nan")] * 2
        print(
            f"depth range ({rng.get('source')}): {_mm(near)} to {_mm(far)} mm, disparities "
            f"{band[0]:.1f}..{band[1]:.1f} px",
            file=stream,
        )
    if out is not None:
        print(f"wrote {', '.join(OUTPUT_FILES)} to {out}", file=stream)


def _mm(value) -> str:
    return "inf" if value is None else f"{value:.1f}"


def _print_warnings(warnings, stream) -> None:
    for warning in warnings:
        print(f"warning: {warning}", file=stream)


def _model_path(mono: str) -> str | None:
    """The model file of ``--mono onnx:PATH`` (an input ``--overwrite`` must never delete)."""
    return mono[len("onnx:"):] if mono.startswith("onnx:") else None


def run_depth(args: argparse.Namespace) -> int:
    """Handler of ``ocfn depth``; returns the exit status."""
    from ocfn.errors import OcfnError
    from ocfn.pipeline import PipelineOptions
    from ocfn.refine import RefineParams
    from ocfn.verify import VerifyParams

    rectified = args.left is not None or args.right is not None
    if rectified and (args.left is None or args.right is None):
        raise OcfnError("--left and --right go together: give both rectified views")
    if rectified == (args.frame is not None):
        raise OcfnError("give either FRAME or --left L --right R, not both and not neither")
    out = check_output_folder(
        args.out, overwrite=args.overwrite,
        inputs=(args.frame, args.left, args.right, args.calib, _model_path(args.mono)))
    try:
        options = PipelineOptions(
            mono=args.mono,
            fusion=args.fusion,
            depth_range_mm=args.depth_range,
            min_region_px=args.min_region_px,
            refine=not args.no_refine,
            refinement=RefineParams(on_reject=args.on_reject,
                                    second_look=args.second_look, normalise=args.normalise),
            verify=VerifyParams(normalise=args.normalise),
            bit_depth=args.bit_depth,
            plane_fill=args.plane_fill,
            veil=not args.no_veil,
        )
    except ValueError as exc:
        raise OcfnError(str(exc)) from exc
    result, read_warnings, said = _compute(args, options)
    warnings = [*read_warnings, *result.warnings]
    result.warnings[:] = warnings
    if args.strict and not result.depth_is_metric:
        _print_warnings([w for w in warnings if w not in said], sys.stderr)
        print(
            f"error: the depth is not metric; --strict: nothing written to {out} "
            f"(exit status {exitcodes.NOT_METRIC})",
            file=sys.stderr,
        )
        return exitcodes.NOT_METRIC
    staging = make_staging(out)
    try:
        _write_outputs(staging, result)
        publish(staging, out, args.overwrite)
    except FileExistsError:
        shutil.rmtree(staging, ignore_errors=True)
        raise OcfnError(f"output folder {out} appeared while running; not replaced") from None
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    _print_report(result, out, sys.stdout)
    _print_warnings([w for w in warnings if w not in said], sys.stderr)
    return exitcodes.OK


def _compute(args: argparse.Namespace, options):
    """Read the inputs and run the pipeline.

    Returns the result, the readers' and the calibration's warnings, and those of them already
    printed (a poor calibration is said before the computation starts).
    """
    from ocfn.calibration import rms_warning
    from ocfn.errors import FrameError
    from ocfn.io import FrameFile, read_image
    from ocfn.pipeline import run_pipeline, run_pipeline_rectified
    from ocfn.rectified_calib import load_any_calibration

    if args.left is not None:
        left, right = read_image(args.left), read_image(args.right)
        views: tuple[FrameFile, ...] = (left, right)
        size = (left.image.shape[1], left.image.shape[0])
        calibration = load_any_calibration(args.calib, size_px=size)
    else:
        frame = read_image(args.frame)
        views = (frame,)
        calibration = load_any_calibration(args.calib)
    declared = [v.bit_depth for v in views if v.bit_depth is not None]
    if options.bit_depth is None and declared:
        options = replace(options, bit_depth=max(declared))
    warnings = [w for v in views for w in v.warnings]
    said: list[str] = []
    if (rms := rms_warning(calibration, source=args.calib)) is not None:
        # said at once (before a long computation) and kept in summary.json's warnings
        print(f"warning: {rms}", file=sys.stderr)
        warnings.append(rms)
        said.append(rms)
    if args.left is not None:
        result = run_pipeline_rectified(left.image, right.image, calibration, options)
    else:
        try:
            result = run_pipeline(frame.image, calibration, options)
        except FrameError as exc:  # the frame's size or type: name the files it concerns
            raise FrameError(f"{args.frame}: {exc} (calibration {args.calib})") from exc
    return result, warnings, said
