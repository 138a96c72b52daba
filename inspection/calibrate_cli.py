"""``ocfn calibrate``: stereo calibration from chessboard frames.

Usage::

    ocfn calibrate FRAMES... --board 9x6 --square 4.0 --out calib.json
                   [--template CALIB.json | --roi X,Y,W,H --roi X,Y,W,H [--pixel-pitch MM]]

``FRAMES`` are raw frames (8/16-bit PNG or TIFF, both views side by side) or folders of them.
Where the views lie comes from, in this order: ``--template`` (an existing calibration of the
same camera: its ``raw_size``, ROIs and pixel pitch), two ``--roi`` options (left view first;
``raw_size`` is the frames' size), or else the reference rig's layout (3072×1300 with two
1200×1200 views, as the virtual rig renders).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from inspection.errors import CameraError

_FRAME_SUFFIXES = (".png", ".tif", ".tiff")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` sub-command."""
    p = subparsers.add_parser(
        "calibrate", help="stereo calibration from chessboard frames",
        description="Find the chessboard in both views of each raw frame, run a stereo "
                    "calibration and write the calibration file (ARCHITECTURE §3).")
    p.add_argument("frames", nargs="+", metavar="FRAME", help="raw frames or folders of them")
    p.add_argument("--board", required=True, metavar="COLSxROWS",
                   help="inner corners of the chessboard, e.g. 9x6")
    p.add_argument("--square", required=True, type=float, metavar="MM",
                   help="side of one square, mm")
    p.add_argument("--out", required=True, metavar="CALIB.json", help="calibration file to write")
    p.add_argument("--template", metavar="CALIB.json",
                   help="take raw_size, ROIs and pixel pitch from this calibration")
    p.add_argument("--roi", action="append", metavar="X,Y,W,H",
                   help="a view's ROI in the raw frame; give it twice, left view first")
    p.add_argument("--pixel-pitch", type=float, default=None, metavar="MM",
                   help="sensor pixel pitch with --roi, mm (default 0.0024)")
    p.set_defaults(func=run)


def _roi(text: str) -> tuple[int, int, int, int]:
    try:
        x, y, w, h = (int(v) for v in text.split(","))
    except ValueError:
        raise CameraError(f"--roi must be X,Y,W,H (four integers, px), got {text!r}") from None
    if w <= 0 or h <= 0 or x < 0 or y < 0:
        raise CameraError(f"--roi {text!r}: x, y must be >= 0 and w, h > 0 px")
    return x, y, w, h


def _expand(paths: list[str]) -> list[Path]:
    files: list[Path] = []
    for item in paths:
        p = Path(item)
        if p.is_dir():
            inside = sorted(q for q in p.iterdir() if q.suffix.lower() in _FRAME_SUFFIXES)
            if not inside:
                raise CameraError(f"folder {item!r} holds no PNG/TIFF frames")
            files.extend(inside)
        elif p.is_file():
            files.append(p)
        else:
            raise CameraError(f"frame {item!r} does not exist")
    return files


def run(args: argparse.Namespace) -> int:
    """Handler of ``ocfn calibrate``."""
    from inspection.calibrate import Layout, calibrate_stereo, parse_board
    from ocfn.calibration import load_calibration, save_calibration
    from ocfn.errors import FrameError
    from ocfn.io import read_frame

    board = parse_board(args.board)
    files = _expand(args.frames)
    frames, unreadable = [], []
    for f in files:
        try:
            frames.append((f.name, read_frame(f)))
        except FrameError as exc:
            unreadable.append({"name": f.name, "reason": str(exc)})
    if args.template and args.roi:
        raise CameraError("give either --template or --roi, not both")
    if args.template:
        layout = Layout.from_calibration(load_calibration(args.template))
        source = f"template {args.template}"
    elif args.roi:
        if len(args.roi) != 2:
            raise CameraError(f"--roi must be given twice (left, right), got {len(args.roi)}")
        if not frames:
            raise CameraError("no readable frame to take the raw size from")
        h, w = frames[0][1].shape[:2]
        pitch = 0.0024 if args.pixel_pitch is None else args.pixel_pitch
        if not pitch > 0:
            raise CameraError(f"--pixel-pitch must be > 0 mm, got {pitch}")
        layout = Layout((w, h), _roi(args.roi[0]), _roi(args.roi[1]), pitch)
        source = "--roi"
    else:
        layout = Layout.reference()
        source = "the reference rig layout"
    print(f"layout from {source}: raw {layout.raw_size[0]}x{layout.raw_size[1]}, "
          f"left roi {list(layout.left_roi)}, right roi {list(layout.right_roi)}")
    fit = calibrate_stereo(frames, board=board, square_mm=args.square, layout=layout,
                           progress=True, metadata={"layout_source": source})
    fit.failed[:0] = unreadable
    fit.calibration.metadata["fit"]["frames_failed"] = [f["name"] for f in fit.failed]
    out = save_calibration(fit.calibration, args.out)
    print(f"{'frame':<28} {'left rms px':>12} {'right rms px':>13}")
    for row in fit.per_frame:
        print(f"{row['name']:<28} {row['left_rms_px']:>12.3f} {row['right_rms_px']:>13.3f}")
    for row in fit.failed:
        print(f"{row['name']:<28} FAILED: {row['reason']}")
    cal = fit.calibration
    print(f"frames used {len(fit.per_frame)}, failed {len(fit.failed)}; "
          f"overall RMS reprojection error {fit.rms_px:.3f} px")
    print(f"fx left {cal.left.K[0, 0]:.2f} px, right {cal.right.K[0, 0]:.2f} px; "
          f"baseline {cal.baseline_mm:.4f} mm")
    print(f"wrote {out}")
    return 0
