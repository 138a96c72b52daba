"""Reading a run folder (ARCHITECTURE section 6, ``docs/contracts.md`` section 4) with validation.

A report is built from the folder alone. :func:`load_run` reads and checks the two files a report
cannot do without (``manifest.json`` and ``analysis.json``) and collects everything else lazily:
depth maps, frames and masks are read only when a page needs them. Problems that do not stop a
report (a missing recipe, a calibration whose hash differs from the manifest's) are collected in
``RunFolder.warnings`` and printed on the first page.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import runformat
from ocfn.io import sha256_file
from reports.errors import ReportError
from runformat import MANIFEST_FORMAT, AnalysisHeader, ManifestHeader
from runformat import StepEntry as Step


@dataclass(frozen=True)
class RunFolder:
    """A validated run folder. Large arrays are read on demand with the ``read_*`` methods."""

    path: Path
    manifest: dict[str, Any]
    analysis: dict[str, Any]
    recipe_text: str | None
    recipe: dict[str, Any]
    calibration: dict[str, Any] | None
    steps: tuple[Step, ...]
    #: typed views of the manifest's header and of ``analysis.json``'s top level
    info: ManifestHeader
    judged: AnalysisHeader
    warnings: list[str] = field(default_factory=list)

    @property
    def run_id(self) -> str:
        return str(self.manifest["run_id"])

    @property
    def kind(self) -> str:
        return self.judged.kind or self.info.recipe.kind or ""

    @property
    def verdict(self) -> str:
        return self.judged.verdict

    def file(self, relative: str) -> Path:
        """The path of ``relative`` inside the run folder; refuses paths that leave it."""
        candidate = (self.path / relative).resolve()
        if self.path.resolve() not in candidate.parents and candidate != self.path.resolve():
            raise ReportError(f"{self.path}: path {relative!r} points outside the run folder")
        return candidate

    def step(self, index: int) -> Step:
        """The journal entry with ``index``."""
        for entry in self.steps:
            if entry.index == index:
                return entry
        raise ReportError(
            f"{self.path / 'manifest.json'}: no step with index {index} "
            f"(steps present: {[s.index for s in self.steps]})"
        )

    def read_depth(self, index: int, *, which: str = "depth") -> np.ndarray:
        """Depth map of step ``index``: ``which`` is ``"depth"`` (fused) or ``"stereo_depth"``.

        Returns
        -------
        depth : ndarray, shape (H, W), float32, mm, NaN where unmeasured
        """
        if which not in ("depth", "stereo_depth"):
            raise ValueError(f"which must be 'depth' or 'stereo_depth', got {which!r}")
        entry = self.step(index)
        relative = getattr(entry, which)
        if relative is None:
            raise ReportError(f"{self.path / 'manifest.json'}: step {index} has no {which!r} entry")
        return runformat.read_float_tiff(self.file(relative), error=ReportError)

    def read_truth(self, index: int) -> np.ndarray | None:
        """Ground-truth depth of step ``index`` (virtual rig only), or None when absent."""
        path = self.path / runformat.truth_file(index)
        return runformat.read_float_tiff(path, error=ReportError) if path.is_file() else None

    def read_frame(self, index: int) -> np.ndarray | None:
        """The first raw frame of step ``index`` (uint8 or uint16), or None when absent."""
        entry = self.step(index)
        if not entry.frames:
            return None
        path = self.file(entry.frames[0])
        if not path.is_file():
            self.warnings.append(f"frame {entry.frames[0]} is missing")
            return None
        return runformat.read_frame(path, grey=True, error=ReportError)

    def read_summary(self, index: int) -> dict[str, Any]:
        """The pipeline summary of step ``index`` (``depth/stepNNNN.json``)."""
        entry = self.step(index)
        relative = entry.summary or runformat.summary_file(index)
        return runformat.read_json(self.file(relative), error=ReportError)

    def projection(self, index: int) -> np.ndarray:
        """The rectified left camera's ``P1`` (3, 4) of step ``index``, from its summary."""
        summary = self.read_summary(index)
        path = self.file(self.step(index).summary or runformat.summary_file(index))
        if "P1" not in summary:
            raise ReportError(f"{path}: missing key 'P1' (the rectified left projection, 3x4)")
        P1 = np.asarray(summary["P1"], dtype=np.float64)
        if P1.shape != (3, 4) or not np.all(np.isfinite(P1)) or P1[0, 0] <= 0 or P1[1, 1] <= 0:
            raise ReportError(f"{path}: 'P1' must be a finite 3x4 matrix with fx, fy > 0, got {P1}")
        return P1

    def read_mask(self, relative: str, shape: tuple[int, int]) -> np.ndarray:
        """A region mask (``regions/*.png``) as a bool array of ``shape``."""
        return runformat.read_mask(self.file(relative), shape, error=ReportError)


def read_json(path: Path) -> dict[str, Any]:
    """Read a JSON object, raising :class:`ReportError` naming the file on any problem."""
    return runformat.read_json(path, error=ReportError)


def incomplete_analysis(manifest: dict[str, Any]) -> dict[str, Any]:
    """The analysis of an interrupted run that stopped before writing one: verdict INCOMPLETE.

    Nothing is judged (no criteria); the first step's fitted regions are listed as planes so
    that the report still shows what was measured.
    """
    steps = [s for s in manifest.get("steps") or [] if isinstance(s, dict)]
    planes = []
    if steps:
        for region in steps[0].get("regions") or []:
            if isinstance(region, dict) and region.get("depth_mm") is not None:
                planes.append({"step": steps[0].get("index"), "region": region.get("region"),
                               "bbox_px": region.get("bbox_px"), "mask": region.get("mask"),
                               "depth_mm": region["depth_mm"], "rms_um": region.get("rms_um"),
                               "ptv_um": region.get("ptv_um"), "tolerance_um": None})
    recipe = manifest.get("recipe") if isinstance(manifest.get("recipe"), dict) else {}
    return runformat.new_analysis(
        manifest.get("run_id"), recipe.get("kind", "unknown"), steps_completed=len(steps),
        steps_planned=manifest.get("planned_steps"), planes=planes,
        note=f"the run stopped ({manifest.get('status')}) before its analysis was written: "
             f"nothing was judged")


def load_run(run_dir: str | Path) -> RunFolder:
    """Read and validate a run folder.

    Parameters
    ----------
    run_dir : path
        A folder written by ``ocfn run`` (finished or interrupted).

    Returns
    -------
    RunFolder

    Raises
    ------
    ReportError
        The folder, ``manifest.json`` or ``analysis.json`` is missing, not valid JSON, has the
        wrong ``format`` string or lacks a required key.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise ReportError(f"{path}: run folder does not exist or is not a folder")
    manifest_path = path / runformat.MANIFEST
    analysis_path = path / runformat.ANALYSIS
    manifest = read_json(manifest_path)
    fmt = manifest.get("format")
    if fmt != MANIFEST_FORMAT:
        raise ReportError(f"{manifest_path}: 'format' must be {MANIFEST_FORMAT!r}, got {fmt!r}")
    run_id = runformat.require(manifest, "run_id", str, manifest_path, ReportError)
    steps = runformat.parse_steps(manifest, manifest_path, error=ReportError)
    header = ManifestHeader.from_dict(manifest)
    if analysis_path.is_file():
        analysis = read_json(analysis_path)
    elif header.status in ("interrupted", "running", "failed"):
        analysis = incomplete_analysis(manifest)  # what was measured, judged INCOMPLETE
    else:
        raise ReportError(
            f"{analysis_path}: file is missing (run status {header.status!r}); "
            "a report needs the analysis of the run"
        )
    result = AnalysisHeader.from_dict(analysis, analysis_path, error=ReportError)
    warnings: list[str] = []
    if result.run_id not in (None, run_id):
        warnings.append(
            f"analysis.json run_id {result.run_id!r} differs from the manifest's {run_id!r}"
        )

    recipe_path = path / header.recipe.file
    recipe_text, recipe = None, {}
    if recipe_path.is_file():
        recipe_text = recipe_path.read_text(encoding="utf-8")
        try:
            recipe = tomllib.loads(recipe_text)
        except tomllib.TOMLDecodeError as exc:
            warnings.append(f"{recipe_path.name} is not valid TOML ({exc})")
        if header.recipe.sha256 and header.recipe.sha256 != sha256_file(recipe_path):
            warnings.append(f"{recipe_path.name} does not match the manifest's sha256")
    else:
        warnings.append(f"{recipe_path.name} is missing")

    calibration_path = path / header.calibration.file
    calibration = None
    if calibration_path.is_file():
        calibration = read_json(calibration_path)
        expected = header.calibration.sha256
        if expected and expected != sha256_file(calibration_path):
            warnings.append(f"{calibration_path.name} does not match the manifest's sha256")
    else:
        warnings.append(f"{calibration_path.name} is missing")
    if manifest.get("status") not in (None, "completed"):
        warnings.append(f"run status is {manifest.get('status')!r}, not 'completed'")
    return RunFolder(path=path, manifest=manifest, analysis=analysis, recipe_text=recipe_text,
                     recipe=recipe, calibration=calibration, steps=steps, info=header,
                     judged=result, warnings=warnings)


__all__ = ["RunFolder", "Step", "incomplete_analysis", "load_run", "read_json"]
