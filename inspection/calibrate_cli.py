"""``ocfn calibrate``: stereo calibration from chessboard or ChArUco frames.

Usage::

    ocfn calibrate FRAMES... --board 9x6 --square 4.0 --out calib.json
                   [--template CALIB.json | --roi X,Y,W,H --roi X,Y,W,H [--pixel-pitch MM]]
    ocfn calibrate --left 'L*.png' --right 'R*.png' --board 9x6 --square 4.0 --out calib.json
    ocfn calibrate FRAMES... --board charuco:11x8 --square 5 --marker 3.7 \\
                   --dictionary DICT_5X5_100 --out calib.json
                   [--max-rms-px 1.0] [--force]

``FRAMES`` are raw frames (8/16-bit PNG or TIFF, or JPEG; grey or colour; both views side by
side) or folders of them. ``--left`` / ``--right`` take separate view images instead (files,
folders or quoted glob patterns, the same rules for both), paired by sorted file name; the
views' ROIs are then ``0,0,W,H`` and ``W,0,W,H`` of a side-by-side frame unless ``--template`` or
``--roi`` says otherwise. Where the views lie in a raw frame comes from, in this order:
``--template`` (an existing calibration of the same camera: its ``raw_size``, ROIs and pixel
pitch), two ``--roi`` options (left view first; ``raw_size`` is the frames' size), or else the
reference rig's layout (3072×1300 with two 1200×1200 views, as the virtual rig renders).

Quality gate: when the fit's overall RMS reprojection error exceeds ``--max-rms-px`` (default
1.0) the command exits 1, names the worst frames and writes nothing; ``--force`` writes the
calibration anyway with ``metadata.fit.forced = true`` (``ocfn depth`` and ``ocfn run`` then
warn).
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from inspection.errors import CameraError
from ocfn.defaults import DEFAULT_MAX_RMS_PX

if TYPE_CHECKING:
    import numpy as np

_FRAME_SUFFIXES = (".png", ".tif", ".tiff", ".jpg", ".jpeg")

def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` sub-command."""
    p = subparsers.add_parser(
        "calibrate", help="stereo calibration from chessboard or ChArUco frames",
        description="Find the board in both views of each frame, run a stereo calibration and\n"
                    "write the calibration file (ARCHITECTURE §3).\n\n"
                    "Without --roi or --template, raw frames are assumed to have the reference\n"
                    "rig's layout: 3072x1300 px with two 1200x1200 views (with --left/--right:\n"
                    "the two images side by side).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="examples:\n"
               "  ocfn calibrate frames/ --board 9x6 --square 4 --out calib.json\n"
               "  ocfn calibrate --left 'L*.jpg' --right 'R*.jpg' --board 9x6 --square 25 "
               "--out calib.json\n"
               "  ocfn calibrate frames/*.png --board charuco:11x8 --square 5 --marker 3.7 "
               "--dictionary DICT_5X5_100 --out calib.json")
    p.add_argument("frames", nargs="*", metavar="FRAME",
                   help="raw side-by-side frames (PNG, TIFF, JPEG) or folders of them")
    p.add_argument("--left", action="append", metavar="PATTERN",
                   help="left view images: files, folders or a quoted glob (with --right; "
                        "paired by sorted name)")
    p.add_argument("--right", action="append", metavar="PATTERN",
                   help="right view images, as --left")
    p.add_argument("--board", required=True, metavar="BOARD",
                   help="a chessboard's inner corners COLSxROWS (e.g. 9x6), or a ChArUco "
                        "board's squares charuco:COLSxROWS (e.g. charuco:11x8)")
    p.add_argument("--square", required=True, type=float, metavar="MM",
                   help="side of one square, mm")
    p.add_argument("--marker", type=float, default=None, metavar="MM",
                   help="side of a ChArUco board's ArUco markers, mm")
    p.add_argument("--dictionary", default=None, metavar="NAME",
                   help="a ChArUco board's ArUco dictionary (default DICT_5X5_100)")
    p.add_argument("--out", required=True, metavar="CALIB.json", help="calibration file to write")
    p.add_argument("--template", metavar="CALIB.json",
                   help="take raw_size, ROIs and pixel pitch from this calibration")
    p.add_argument("--roi", action="append", metavar="X,Y,W,H",
                   help="a view's ROI in the raw frame; give it twice, left view first")
    p.add_argument("--pixel-pitch", type=float, default=None, metavar="MM",
                   help="sensor pixel pitch with --roi or --left/--right, mm (default 0.0024)")
    p.add_argument("--max-rms-px", type=float, default=DEFAULT_MAX_RMS_PX, metavar="PX",
                   help="largest overall RMS reprojection error accepted (default "
                        f"{DEFAULT_MAX_RMS_PX:g}); above it nothing is written and the exit "
                        "status is 1")
    p.add_argument("--force", action="store_true",
                   help="write the calibration even above --max-rms-px (flagged in its "
                        "metadata)")
    p.set_defaults(func=run)


def _roi(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise CameraError(f"--roi must be X,Y,W,H (four integers, px), got {text!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0:
        raise CameraError(f"--roi {text!r}: x, y must be >= 0 and w, h > 0 px")
    return x, y, w, h


def _expand(paths: list[str], what: str = "frame") -> list[Path]:
    """Files of ``paths``: files as given, folders' image files and glob matches, sorted."""
    files: list[Path] = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            inside = sorted(q for q in p.iterdir()
                            if q.is_file() and q.suffix.lower() in _FRAME_SUFFIXES)
            if not inside:
                raise CameraError(f"folder {item!r} holds no PNG/TIFF/JPEG {what}s")
            files.extend(inside)
        elif p.is_file():
            files.append(p)
        elif glob.has_magic(item):
            matches = sorted(Path(m) for m in glob.glob(item) if Path(m).is_file())
            if not matches:
                raise CameraError(f"{what} pattern {item!r} matches no file")
            files.extend(matches)
        else:
            raise CameraError(f"{what} {item!r} does not exist")
    return files


def _read(files: list[Path], unreadable: list[dict[str, str]]) -> dict[Path, np.ndarray]:
    from ocfn.errors import FrameError
    from ocfn.io import read_frame

    out: dict[Path, np.ndarray] = {}
    for f in files:
        try:
            out[f] = read_frame(f)
        except FrameError as exc:
            unreadable.append({"name": f.name, "reason": str(exc)})
    return out


def run(args: argparse.Namespace) -> int:
    """Handler of ``ocfn calibrate``; 0 when written, 1 when the fit fails the RMS gate."""
    from inspection.calibrate import Layout, calibrate_stereo, make_board, rms_gate
    from ocfn.calibration import load_calibration, save_calibration

    board = make_board(args.board, square_mm=args.square, marker_mm=args.marker,
                       dictionary=args.dictionary)
    if not args.max_rms_px > 0:
        raise CameraError(f"--max-rms-px must be > 0 px, got {args.max_rms_px}")
    if args.template and args.roi:
        raise CameraError("give either --template or --roi, not both")
    if args.roi and len(args.roi) != 2:
        raise CameraError(f"--roi must be given twice (left, right), got {len(args.roi)}")
    pairs = bool(args.left or args.right)
    if pairs and args.frames:
        raise CameraError("give either raw FRAMEs or --left/--right view images, not both")
    if pairs and not (args.left and args.right):
        raise CameraError("--left and --right go together: give both views' images")
    if not pairs and not args.frames:
        raise CameraError("give raw FRAMEs (or folders) or --left/--right view images")
    pitch = 0.0024 if args.pixel_pitch is None else args.pixel_pitch
    if not pitch > 0:
        raise CameraError(f"--pixel-pitch must be > 0 mm, got {pitch}")

    unreadable: list[dict[str, str]] = []
    # (name, raw frame) or (name, (left, right) view images)
    frames: list[tuple[str, np.ndarray | tuple[np.ndarray, np.ndarray]]]
    if pairs:
        lfiles, rfiles = _expand(args.left, "left image"), _expand(args.right, "right image")
        if len(lfiles) != len(rfiles):
            raise CameraError(f"--left gives {len(lfiles)} image(s) but --right gives "
                              f"{len(rfiles)}; they are paired by sorted name and must match")
        images = _read(lfiles + rfiles, unreadable)
        bad = {u["name"] for u in unreadable}
        frames = [(f"{lf.name}+{rf.name}", (images[lf], images[rf]))
                  for lf, rf in zip(lfiles, rfiles, strict=True)
                  if lf in images and rf in images]
        unreadable.extend({"name": f"{lf.name}+{rf.name}", "reason": "its pair is unreadable"}
                          for lf, rf in zip(lfiles, rfiles, strict=True)
                          if (lf.name in bad) != (rf.name in bad))
    else:
        files = _expand(args.frames)
        images = _read(files, unreadable)
        frames = [(f.name, images[f]) for f in files if f in images]
    if not frames:
        detail = "; ".join(f"{u['name']}: {u['reason']}" for u in unreadable)
        raise CameraError(f"no readable frame among the {len(unreadable)} given ({detail})")
    first = frames[0][1]

    if args.template:
        layout = Layout.from_calibration(load_calibration(args.template))
        source = f"template {args.template}"
    elif args.roi:
        if isinstance(first, tuple):  # --left/--right pairs
            lw, rw = first[0].shape[1], first[1].shape[1]
            h = max(first[0].shape[0], first[1].shape[0])
            w = lw + rw
        else:
            h, w = first.shape[:2]
        layout = Layout((w, h), _roi(args.roi[0]), _roi(args.roi[1]), pitch)
        source = "--roi"
    elif pairs:
        (lh, lw), (rh, rw) = first[0].shape[:2], first[1].shape[:2]
        layout = Layout((lw + rw, max(lh, rh)), (0, 0, lw, lh), (lw, 0, rw, rh), pitch)
        source = "the --left/--right images side by side"
    else:
        layout = Layout.reference()
        source = "the reference rig layout"
    print(f"layout from {source}: raw {layout.raw_size[0]}x{layout.raw_size[1]}, "
          f"left roi {list(layout.left_roi)}, right roi {list(layout.right_roi)}")
    try:
        fit = calibrate_stereo(frames, board=board, layout=layout, progress=True,
                               metadata={"layout_source": source})
    except CameraError as exc:
        if unreadable:
            detail = "; ".join(f"{u['name']}: {u['reason']}" for u in unreadable)
            raise CameraError(f"{exc}; unreadable: {detail}") from None
        raise
    fit.failed[:0] = unreadable
    cal = fit.calibration
    stats = cal.metadata["fit"]
    stats["frames_failed"] = [f["name"] for f in fit.failed]
    stats["max_rms_px"] = float(args.max_rms_px)
    print(f"{'frame':<28} {'left rms px':>12} {'right rms px':>13}")
    for row in fit.per_frame:
        print(f"{row['name']:<28} {row['left_rms_px']:>12.3f} {row['right_rms_px']:>13.3f}")
    for row in fit.failed:
        print(f"{row['name']:<28} FAILED: {row['reason']}")
    u = cal.metadata["uncertainty"]
    print(f"frames used {len(fit.per_frame)}, failed {len(fit.failed)}; "
          f"overall RMS reprojection error {fit.rms_px:.3f} px")
    print(f"fx left {cal.left.K[0, 0]:.2f} ± {u['left']['fx_px']:.2f} px, right "
          f"{cal.right.K[0, 0]:.2f} ± {u['right']['fx_px']:.2f} px; baseline "
          f"{cal.baseline_mm:.4f} ± {u['baseline_mm']:.4f} mm (standard uncertainties)")
    if "sensor_noise" in u and not u["sensor_noise"].get("measured", True):
        print(f"repeatability: not measured: {u['sensor_noise']['reason']}")
    elif "sensor_noise" in u:
        r = u["sensor_noise"]
        print(f"repeatability (the sensor noise alone; same poses captured again): fx left "
              f"± {r['left']['fx_px']:.2f} px, right ± {r['right']['fx_px']:.2f} px; baseline "
              f"± {r['baseline_mm']:.4f} mm; corner noise {r['corner_noise_px']['left']:.4f} / "
              f"{r['corner_noise_px']['right']:.4f} px")
    message = rms_gate(fit, args.max_rms_px, limit="--max-rms-px")
    if message is not None:
        if not args.force:
            print(f"error: {message}; no calibration written (check the board size and the "
                  "frames, or pass --force to write it anyway)", file=sys.stderr)
            return 1
        stats["forced"] = True
        print(f"warning: {message}; written anyway (--force), flagged in metadata.fit.forced",
              file=sys.stderr)
    out = save_calibration(cal, args.out)
    print(f"wrote {out}")
    return 0
