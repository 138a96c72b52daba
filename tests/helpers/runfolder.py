"""Synthetic run folders that follow ``docs/contracts.md`` section 4 exactly.

The report is built at the same time as the runner, so its tests (and
``benchmarks/report_build.py``) make their own small, realistic run folders: a stage sweep of a
flat target carried by the stage, and a card run with six cards at 220-270 mm. Depth maps hold a
known plane (tilted), a small bump whose height is known, Gaussian noise and a few NaNs; the stereo
depth is noisier and sparser; ``truth/`` holds the noise-free depth.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

FOCAL_PX = 10.4 / 0.0024  # image distance over pixel pitch: the reference rig
BASELINE_MM = 4.0


@dataclass(frozen=True)
class Geometry:
    """Pixel geometry of the synthetic rig: one view of ``width`` x ``height`` px."""

    width: int = 160
    height: int = 120

    @property
    def P1(self) -> np.ndarray:
        return np.array(
            [[FOCAL_PX, 0.0, self.width / 2, 0.0], [0.0, FOCAL_PX, self.height / 2, 0.0],
             [0.0, 0.0, 1.0, 0.0]]
        )


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")


def plane_depth(geometry: Geometry, *, center_mm: float, tilt_x_deg: float = 0.3,
                tilt_y_deg: float = -0.2) -> np.ndarray:
    """Z of a tilted plane seen by the rectified left camera (float64, mm)."""
    v, u = np.mgrid[0 : geometry.height, 0 : geometry.width].astype(np.float64)
    gx = np.tan(np.radians(tilt_x_deg))
    gy = np.tan(np.radians(tilt_y_deg))
    # the ray through (u, v) hits Z = c + gx X + gy Y with X = xn Z, Y = yn Z
    xn = (u - geometry.width / 2) / FOCAL_PX
    yn = (v - geometry.height / 2) / FOCAL_PX
    return center_mm / (1.0 - gx * xn - gy * yn)


def bump_um(geometry: Geometry, *, height_um: float, box: tuple[int, int, int, int]) -> np.ndarray:
    """A Gaussian bump towards the camera (positive = nearer), centred in ``box``."""
    x, y, w, h = box
    v, u = np.mgrid[0 : geometry.height, 0 : geometry.width].astype(np.float64)
    cx, cy = x + 0.3 * w, y + 0.35 * h
    sigma = 0.12 * min(w, h)
    return height_um * np.exp(-((u - cx) ** 2 + (v - cy) ** 2) / (2 * sigma**2))


def _raw_frame(geometry: Geometry, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A 12-bit raw frame with both views side by side: a chessboard shifted by the disparity."""
    w, h, margin = geometry.width, geometry.height, 6
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    disparity = FOCAL_PX * BASELINE_MM / np.nan_to_num(depth, nan=250.0)

    def board(shift):
        cells = (np.floor((u + shift) / 10) + np.floor(v / 10)) % 2
        return 600 + 2800 * cells + rng.normal(0, 25, (h, w))

    frame = np.full((h + 2 * margin, 2 * w + 3 * margin), 80.0)
    frame[margin : margin + h, margin : margin + w] = board(0.0)
    frame[margin : margin + h, 2 * margin + w : 2 * margin + 2 * w] = board(disparity)
    return np.clip(frame, 0, 4095).astype(np.uint16)


def _calibration(geometry: Geometry) -> dict:
    w, h, margin = geometry.width, geometry.height, 6
    K = [[FOCAL_PX, 0.0, w / 2], [0.0, FOCAL_PX, h / 2], [0.0, 0.0, 1.0]]
    return {
        "format": "ocfn-calibration/1",
        "raw_size": [2 * w + 3 * margin, h + 2 * margin],
        "pixel_pitch_mm": 0.0024,
        "left": {"roi": [margin, margin, w, h], "K": K, "dist": [0.0] * 5},
        "right": {"roi": [2 * margin + w, margin, w, h], "K": K, "dist": [0.0] * 5},
        "R": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        "T": [-BASELINE_MM, 0.0, 0.0],
        "metadata": {"created_utc": "2026-12-01T09:00:00Z", "source": "virtual rig"},
    }


def _noisy(depth_mm: np.ndarray, rng: np.random.Generator, *, noise_um: float,
           nan_fraction: float) -> np.ndarray:
    out = depth_mm + rng.normal(0.0, noise_um / 1000.0, depth_mm.shape)
    out[rng.random(depth_mm.shape) < nan_fraction] = np.nan
    return out.astype(np.float32)


def _write_step(run: Path, index: int, geometry: Geometry, depth: np.ndarray,
                stereo: np.ndarray, truth: np.ndarray, rng: np.random.Generator) -> dict:
    frame = _raw_frame(geometry, truth, rng)
    cv2.imwrite(str(run / "frames" / f"step{index:04d}_f00.png"), frame)
    cv2.imwrite(str(run / "depth" / f"step{index:04d}.tiff"), depth)
    cv2.imwrite(str(run / "depth" / f"step{index:04d}_stereo.tiff"), stereo)
    cv2.imwrite(str(run / "truth" / f"step{index:04d}.tiff"), truth.astype(np.float32))
    P1 = geometry.P1
    summary = {
        "timings_s": {"rectify": 0.01, "stereo": 0.2, "mono": 0.1, "fusion": 0.05, "total": 0.36},
        "fit": {"a": 1.0, "b": 0.0, "n": int(np.isfinite(stereo).sum())},
        "valid_fraction": float(np.isfinite(depth).mean()),
        "R1": np.eye(3).tolist(),
        "P1": P1.tolist(),
        "warnings": [],
    }
    _write_json(run / "depth" / f"step{index:04d}.json", summary)
    return {
        "frames": [f"frames/step{index:04d}_f00.png"],
        "depth": f"depth/step{index:04d}.tiff",
        "stereo_depth": f"depth/step{index:04d}_stereo.tiff",
        "summary": f"depth/step{index:04d}.json",
    }


def _plane_stats(depth: np.ndarray, mask: np.ndarray, P1: np.ndarray) -> tuple[float, float, float]:
    """(centre depth mm, rms um, ptv um) of a least-squares plane, the runner's numbers."""
    v, u = np.nonzero(mask & np.isfinite(depth))
    z = depth[v, u].astype(np.float64)
    x = (u - P1[0, 2]) * z / P1[0, 0]
    y = (v - P1[1, 2]) * z / P1[1, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(A, z, rcond=None)
    residual = (z - A @ coef) * 1000.0
    return float(np.median(z)), float(np.sqrt(np.mean(residual**2))), float(np.ptp(residual))


def _recipe_text(name: str, kind: str, extra: str) -> str:
    return (
        f'name = "{name}"\nkind = "{kind}"\noperator = "A. Tester"\n'
        'description = "synthetic run folder for the report tests"\n\n'
        '[rig.camera]\ntype = "virtual"\nscene = "resolution-target"\nseed = 1\n\n'
        '[rig.stage]\nurl = "sim://"\nactuator = "Z925"\n\n'
        f"{extra}"
    )


def _manifest(run_id: str, name: str, kind: str, run: Path, steps: list[dict],
              scene: str) -> dict:
    return {
        "format": "ocfn-run/1",
        "run_id": run_id,
        "software_version": "0.1.0",
        "recipe": {"name": name, "kind": kind, "file": "recipe.toml",
                   "sha256": _sha256(run / "recipe.toml")},
        "calibration": {"file": "calibration.json", "sha256": _sha256(run / "calibration.json"),
                        "created_utc": "2026-12-01T09:00:00Z"},
        "stage": {"url": "sim://", "model": "KDC101", "serial": "27000001", "firmware": "3.0.10",
                  "actuator": "Z925"},
        "camera": {"type": "virtual", "scene": scene, "seed": 1},
        "operator": None,
        "started_utc": "2026-12-12T13:05:01Z",
        "ended_utc": "2026-12-12T13:07:40Z",
        "status": "completed",
        "error": None,
        "steps": steps,
    }


def _new_run(root: Path, run_id: str, geometry: Geometry, recipe: str) -> Path:
    run = Path(root) / run_id
    for sub in ("frames", "depth", "truth", "regions"):
        (run / sub).mkdir(parents=True, exist_ok=True)
    (run / "recipe.toml").write_text(recipe, encoding="utf-8")
    _write_json(run / "calibration.json", _calibration(geometry))
    return run


def make_sweep_run(root: Path, *, n_steps: int = 6, step_um: float = 30.0, size=(160, 120),
                   seed: int = 1, bump_height_um: float = 40.0, noise_um: float = 4.0,
                   fail: bool = False) -> Path:
    """A stage sweep of a tilted flat target at ~212.5 mm: ``n_steps`` steps of ``step_um``.

    The regions are a 2 x 2 grid over the centre of the view; the first region carries a bump of
    ``bump_height_um``. With ``fail`` the slope lies outside its limit and the verdict is FAIL.
    """
    rng = np.random.default_rng(seed)
    geometry = Geometry(*size)
    name = "resolution-30um"
    run_id = f"20261212T130501Z_{name}"
    recipe = _recipe_text(name, "stage_sweep",
                          f"[sweep]\nstart_um = 0.0\nstep_um = {step_um}\nsteps = {n_steps}\n"
                          'regions = { rows = 2, cols = 2 }\n\n'
                          "[acceptance]\nslope = [0.98, 1.02]\nresidual_rms_um = 3.0\n")
    run = _new_run(root, run_id, geometry, recipe)
    w, h = geometry.width, geometry.height
    x0, y0, rw, rh = w // 8, h // 8, (3 * w // 4) // 2, (3 * h // 4) // 2
    boxes = {f"r{r}c{c}": (x0 + c * rw, y0 + r * rh, rw, rh) for r in range(2) for c in range(2)}
    slope_true = 1.05 if fail else 1.0
    manifest_steps, rows, response_steps = [], [], []
    for index in range(n_steps):
        commanded_um = index * step_um
        truth = plane_depth(geometry, center_mm=212.5 + slope_true * commanded_um / 1000.0)
        truth = truth - bump_um(geometry, height_um=bump_height_um, box=boxes["r0c0"]) / 1000.0
        depth = _noisy(truth, rng, noise_um=noise_um, nan_fraction=0.004)
        stereo = _noisy(truth, rng, noise_um=5 * noise_um, nan_fraction=0.35)
        entry = _write_step(run, index, geometry, depth, stereo, truth, rng)
        measured_mm = 5.0 + commanded_um / 1000.0 + rng.normal(0.0, 0.0001)
        manifest_steps.append({"index": index, "commanded_mm": 5.0 + commanded_um / 1000.0,
                               "measured_mm": measured_mm, **entry,
                               "completed_utc": f"2026-12-12T13:05:{10 + index % 50:02d}Z"})
        depths = []
        for region, (x, y, bw, bh) in boxes.items():
            mask = np.zeros((h, w), bool)
            mask[y : y + bh, x : x + bw] = True
            center, rms, ptv = _plane_stats(depth, mask, geometry.P1)
            depths.append(center)
            rows.append([index, region, commanded_um, measured_mm, center, 0.3, -0.2, rms, ptv,
                         int(mask.sum()), float(np.median(truth[mask]))])
        response_steps.append({"index": index, "commanded_um": commanded_um,
                               "depth_mm": float(np.mean(depths)), "regions_mm": depths})
    base = np.array(response_steps[0]["regions_mm"])
    for entry in response_steps:
        # per-region displacement from the first step: its spread is the noise, not the tilt
        shift_um = (np.array(entry.pop("regions_mm")) - base) * 1000.0
        entry["measured_um"] = float(shift_um.mean())
        entry["std_um"] = float(shift_um.std(ddof=1))
        entry["u_um"] = 2.0 * max(entry["std_um"], 0.5) / np.sqrt(len(boxes))
        entry["resolved"] = None if entry["index"] == 0 else True
        entry["p_value"] = None if entry["index"] == 0 else 1e-6
    commanded = np.array([s["commanded_um"] for s in response_steps])
    measured = np.array([s["measured_um"] for s in response_steps])
    slope, offset = np.polyfit(commanded, measured, 1)
    residual = measured - (slope * commanded + offset)
    ss_tot = float(np.sum((measured - measured.mean()) ** 2)) or 1.0
    slope_u = 2.0 * float(np.sqrt(np.sum(residual**2) / max(len(commanded) - 2, 1)
                                  / np.sum((commanded - commanded.mean()) ** 2)))
    rms = float(np.sqrt(np.mean(residual**2)))
    slope_ok = 0.98 <= slope <= 1.02
    criteria = [
        {"name": "slope", "description": "step response slope", "measured": float(slope),
         "uncertainty": slope_u, "unit": "1", "limit": [0.98, 1.02], "comparison": "within",
         "margin": float(min(slope - 0.98, 1.02 - slope)),
         "status": "PASS" if slope_ok else "FAIL"},
        {"name": "residual_rms", "description": "RMS of the step response residuals",
         "measured": rms, "uncertainty": 0.3, "unit": "um", "limit": 3.0, "comparison": "<=",
         "margin": 3.0 - rms, "status": "PASS" if rms <= 3.0 else "FAIL"},
        {"name": "all_resolved", "description": f"every {step_um:g} um step resolved",
         "measured": 1.0, "uncertainty": None, "unit": "1", "limit": 1.0, "comparison": ">=",
         "margin": 0.0, "status": "PASS"},
    ]
    planes = []
    depth0 = cv2.imread(str(run / "depth" / "step0000.tiff"), cv2.IMREAD_UNCHANGED)
    for step_index, depth_map in ((0, depth0),):
        for region, (x, y, bw, bh) in boxes.items():
            mask = np.zeros((h, w), bool)
            mask[y : y + bh, x : x + bw] = True
            center, rms_p, ptv = _plane_stats(depth_map, mask, geometry.P1)
            planes.append({"step": step_index, "region": region, "bbox_px": [x, y, bw, bh],
                           "mask": None, "depth_mm": center, "rms_um": rms_p, "ptv_um": ptv,
                           "tolerance_um": 25.0})
    verdict = "PASS" if all(c["status"] == "PASS" for c in criteria) else "FAIL"
    analysis = _analysis(
        run_id, "stage_sweep", verdict, criteria,
        "Expanded uncertainties (k = 2) combine the spread of the region depths, the stage's "
        "0.2 um minimum increment and the repeatability of the first step.",
        step_response={
            "steps": response_steps,
            "fit": {"slope": float(slope), "slope_u": slope_u, "offset_um": float(offset),
                    "r2": 1.0 - float(np.sum(residual**2)) / ss_tot, "residual_rms_um": rms,
                    "max_deviation_um": float(np.max(np.abs(residual)))},
            "test": "Welch t-test on region depths, p < 0.01",
            "all_resolved": True, "smallest_resolved_step_um": step_um,
            "repeatability_um": 0.8,
        },
        planes=planes,
    )
    _finish(run, analysis, rows, _manifest(run_id, name, "stage_sweep", run, manifest_steps,
                                           "resolution-target"))
    return run


def _analysis(run_id: str, kind: str, verdict: str, criteria: list[dict], statement: str,
              **rest) -> dict:
    """``analysis.json``: its common head, then the kind's own sections (``rest``)."""
    return {"format": "ocfn-analysis/1", "run_id": run_id, "kind": kind, "verdict": verdict,
            "criteria": criteria, "uncertainty_statement": statement, **rest}


def _finish(run: Path, analysis: dict, rows: list[list], manifest: dict) -> None:
    """Write ``analysis.json``, ``results.csv`` and, last as the runner does, the manifest."""
    _write_json(run / "analysis.json", analysis)
    _write_results(run, rows)
    _write_json(run / "manifest.json", manifest)


def _write_results(run: Path, rows: list[list]) -> None:
    header = ("step,region,commanded_um,stage_position_mm,depth_mm,tilt_x_deg,tilt_y_deg,"
              "rms_um,ptv_um,n_px,truth_depth_mm")
    lines = [header] + [",".join(str(v) for v in row) for row in rows]
    (run / "results.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")


def make_card_run(root: Path, *, size=(192, 128), seed: int = 2, noise_um: float = 30.0,
                  fail_card: str | None = None) -> Path:
    """A single-shot card run: six cards at 220-270 mm, 10 mm apart, before a wall at 320 mm.

    ``fail_card`` (a label such as ``"9"``) is placed 2 % too far, so its row fails.
    """
    rng = np.random.default_rng(seed)
    geometry = Geometry(*size)
    name = "card-depth"
    run_id = f"20261212T140000Z_{name}"
    recipe = _recipe_text(name, "card_depth",
                          "[cards]\nnominal_mm = [220, 230, 240, 250, 260, 270]\n"
                          "tolerance_pct = 1.0\n")
    recipe = recipe.replace('scene = "resolution-target"', 'scene = "cards"')
    run = _new_run(root, run_id, geometry, recipe)
    w, h = geometry.width, geometry.height
    truth = plane_depth(geometry, center_mm=320.0, tilt_x_deg=0.0, tilt_y_deg=0.0)
    cw, ch = w // 4, h // 3
    cards = []
    for i, nominal in enumerate((220.0, 230.0, 240.0, 250.0, 260.0, 270.0)):
        label = str(8 + i)
        col, row = i % 3, i // 3
        x, y = w // 16 + col * (w // 3), h // 10 + row * (h // 2)
        actual = nominal * (1.02 if label == fail_card else 1.0)
        plane = plane_depth(geometry, center_mm=actual, tilt_x_deg=2.0 * (i - 2.5),
                            tilt_y_deg=1.0)
        mask = np.zeros((h, w), bool)
        mask[y : y + ch, x : x + cw] = True
        truth[mask] = plane[mask]
        cards.append((label, nominal, (x, y, cw, ch), mask))
    depth = _noisy(truth, rng, noise_um=noise_um, nan_fraction=0.01)
    stereo = _noisy(truth, rng, noise_um=4 * noise_um, nan_fraction=0.4)
    entry = _write_step(run, 0, geometry, depth, stereo, truth, rng)
    rows, card_rows, planes = [], [], []
    for label, nominal, box, mask in cards:
        relative = f"regions/step0000_card-{label}.png"
        cv2.imwrite(str(run / relative), mask.astype(np.uint8) * 255)
        center, rms, ptv = _plane_stats(depth, mask, geometry.P1)
        error = center - nominal
        pct = 100.0 * error / nominal
        status = "PASS" if abs(pct) < 1.0 else "FAIL"
        card_rows.append({"label": label, "nominal_mm": nominal, "measured_mm": center,
                          "u_mm": 0.04, "error_mm": error, "error_pct": pct,
                          "tolerance_pct": 1.0, "flatness_um": ptv, "bbox_px": list(box),
                          "mask": relative, "status": status})
        planes.append({"step": 0, "region": f"card-{label}", "bbox_px": list(box),
                       "mask": relative, "depth_mm": center, "rms_um": rms, "ptv_um": ptv,
                       "tolerance_um": 150.0})
        rows.append([0, f"card-{label}", 0.0, 5.0, center, 0.0, 0.0, rms, ptv,
                     int(mask.sum()), nominal])
    worst = max(abs(c["error_pct"]) for c in card_rows)
    criteria = [
        {"name": f"card {c['label']} error", "description": f"depth error of card {c['label']}",
         "measured": c["error_pct"], "uncertainty": 100.0 * c["u_mm"] / c["nominal_mm"],
         "unit": "%", "limit": 1.0, "comparison": "<=", "margin": 1.0 - abs(c["error_pct"]),
         "status": c["status"]}
        for c in card_rows
    ]
    verdict = "PASS" if all(c["status"] == "PASS" for c in card_rows) else "FAIL"
    analysis = _analysis(
        run_id, "card_depth", verdict, criteria,
        f"Expanded uncertainties (k = 2) of the card depths; the worst error is {worst:.3f} %.",
        cards=card_rows, planes=planes,
    )
    manifest_steps = [{"index": 0, "commanded_mm": 5.0, "measured_mm": 5.0, **entry,
                       "completed_utc": "2026-12-12T14:00:05Z"}]
    _finish(run, analysis, rows, _manifest(run_id, name, "card_depth", run, manifest_steps,
                                           "cards"))
    return run


def copy_run(run: Path, destination: Path) -> Path:
    """Copy a run folder without its report outputs (report.pdf, figures/, clouds/)."""
    target = Path(destination) / run.name
    shutil.copytree(run, target, ignore=shutil.ignore_patterns("report.pdf", "figures",
                                                               "clouds"))
    return target
