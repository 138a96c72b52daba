"""The run folder's names and records (ARCHITECTURE §6, ``docs/contracts.md`` §4).

The format strings, the file names, the statuses, verdicts and kinds, and typed records of the
manifest's header, its journal entries and ``analysis.json``'s top level. The files hold plain
JSON objects (extension keys are kept as they are); the records are typed views of the keys
every writer and reader shares, built with ``from_dict`` and written with ``to_dict``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from runformat.files import ErrorType, RunFolderError

MANIFEST_FORMAT = "ocfn-run/1"
ANALYSIS_FORMAT = "ocfn-analysis/1"
STATUSES = ("running", "completed", "interrupted", "failed")
VERDICTS = ("PASS", "FAIL", "INCOMPLETE", "NOT CONCLUSIVE")
KINDS = ("stage_sweep", "card_depth", "single_shot", "calibration_capture")
#: ``[acceptance] decision_rule`` -> the statement ``analysis.json`` records with it
DECISION_RULES = {
    "guarded": "ISO 14253-1 decision rule: PASS when the value is inside the limit by more than "
               "its expanded uncertainty U, FAIL when outside by more than U, otherwise "
               "NOT CONCLUSIVE",
    "simple": "simple acceptance: PASS when the measured value is within the limit, U not "
              "considered (a value just inside the limit may be outside it)",
}

MANIFEST = "manifest.json"
ANALYSIS = "analysis.json"
RECIPE = "recipe.toml"
CALIBRATION = "calibration.json"
CALIBRATED = "calibrated.json"
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
LOCK = "run.lock"
#: the folders ``ocfn run`` creates with the manifest (``truth/``, ``regions/`` come as needed)
FOLDERS = ("frames", "depth")
#: the run id's time stamp (``<stamp>_<recipe name>``) and the manifest's UTC times
STAMP_FORMAT = "%Y%m%dT%H%M%SZ"
UTC_FORMAT = "%Y-%m-%dT%H:%M:%SZ"


def frame_file(step: int, frame: int) -> str:
    """``frames/stepNNNN_fFF.png``: a raw frame, lossless."""
    return f"frames/step{step:04d}_f{frame:02d}.png"


def depth_file(step: int) -> str:
    """``depth/stepNNNN.tiff``: the fused depth, float32 mm."""
    return f"depth/step{step:04d}.tiff"


def stereo_file(step: int) -> str:
    """``depth/stepNNNN_stereo.tiff``: the cleaned stereo depth, float32 mm, NaN where none."""
    return f"depth/step{step:04d}_stereo.tiff"


def summary_file(step: int) -> str:
    """``depth/stepNNNN.json``: the pipeline summary (timings, fit, R1, P1)."""
    return f"depth/step{step:04d}.json"


def truth_file(step: int) -> str:
    """``truth/stepNNNN.tiff``: the virtual rig's ground-truth depth, float32 mm."""
    return f"truth/step{step:04d}.tiff"


def mask_file(step: int, region: str) -> str:
    """``regions/stepNNNN_<region>.png``: the uint8 mask of a region found automatically."""
    return f"regions/step{step:04d}_{region}.png"


def step_files(entry: dict[str, Any]) -> list[str]:
    """The run-folder files a journal entry names (frames, depth maps, summary, truth, masks)."""
    files = [f for f in entry.get("frames") or [] if isinstance(f, str)]
    for key in ("depth", "stereo_depth", "summary", "truth"):
        if isinstance(entry.get(key), str):
            files.append(entry[key])
    for region in entry.get("regions") or []:
        if isinstance(region, dict) and isinstance(region.get("mask"), str):
            files.append(region["mask"])
    return files


def _text(value: Any) -> str | None:
    return value if isinstance(value, str) else None


def _table(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


@dataclass(frozen=True)
class FileRef:
    """A file the manifest names with its sha256 (``recipe`` and ``calibration``)."""

    file: str
    sha256: str | None = None


@dataclass(frozen=True)
class RecipeRef(FileRef):
    """``manifest.recipe``: the recipe's name and kind, its file and hash."""

    name: str | None = None
    kind: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "file": self.file, "sha256": self.sha256}

    @classmethod
    def from_dict(cls, data: Any) -> RecipeRef:
        d = _table(data)
        return cls(file=_text(d.get("file")) or RECIPE, sha256=_text(d.get("sha256")),
                   name=_text(d.get("name")), kind=_text(d.get("kind")))


@dataclass(frozen=True)
class CalibrationRef(FileRef):
    """``manifest.calibration``: the calibration file, its hash and its creation time."""

    created_utc: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return {"file": self.file, "sha256": self.sha256, "created_utc": self.created_utc}

    @classmethod
    def from_dict(cls, data: Any) -> CalibrationRef:
        d = _table(data)
        return cls(file=_text(d.get("file")) or CALIBRATION, sha256=_text(d.get("sha256")),
                   created_utc=_text(d.get("created_utc")))


@dataclass(frozen=True)
class ManifestHeader:
    """``manifest.json`` without its journal: who ran what, on which rig, how it ended."""

    run_id: str
    recipe: RecipeRef
    calibration: CalibrationRef
    stage: dict[str, Any] | None
    camera: dict[str, Any]
    operator: str | None = None
    software_version: str | None = None
    started_utc: str | None = None
    ended_utc: str | None = None
    status: str = "running"
    error: str | None = None
    planned_steps: int | None = None

    def to_dict(self) -> dict[str, Any]:
        """A new run's manifest, in the order it is written, with an empty journal."""
        return {"format": MANIFEST_FORMAT, "run_id": self.run_id,
                "software_version": self.software_version, "recipe": self.recipe.to_dict(),
                "calibration": self.calibration.to_dict(), "stage": self.stage,
                "camera": self.camera, "operator": self.operator,
                "started_utc": self.started_utc, "ended_utc": self.ended_utc,
                "status": self.status, "error": self.error, "resumed_utc": [], "steps": []}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ManifestHeader:
        """A lenient view of a manifest: keys that are missing or of the wrong type are None."""
        planned = d.get("planned_steps")
        return cls(run_id=str(d.get("run_id")), recipe=RecipeRef.from_dict(d.get("recipe")),
                   calibration=CalibrationRef.from_dict(d.get("calibration")),
                   stage=d["stage"] if isinstance(d.get("stage"), dict) else None,
                   camera=_table(d.get("camera")), operator=_text(d.get("operator")),
                   software_version=_text(d.get("software_version")),
                   started_utc=_text(d.get("started_utc")), ended_utc=_text(d.get("ended_utc")),
                   status=str(d.get("status", "unknown")), error=_text(d.get("error")),
                   planned_steps=planned if isinstance(planned, int) else None)


@dataclass(frozen=True)
class StepEntry:
    """One journal entry (``manifest.steps[]``); paths are relative to the run folder."""

    index: int
    commanded_mm: float | None = None
    measured_mm: float | None = None
    frames: tuple[str, ...] = ()
    depth: str | None = None
    stereo_depth: str | None = None
    summary: str | None = None
    completed_utc: str | None = None
    truth: str | None = None
    regions: tuple[dict[str, Any], ...] = field(default=(), compare=False)
    measure_on: str | None = None


def parse_steps(manifest: dict[str, Any], path: Path, *, error: ErrorType = RunFolderError
                ) -> tuple[StepEntry, ...]:
    """The journal of a manifest read from ``path``; a broken entry raises ``error`` naming it."""
    steps = manifest.get("steps")
    if not isinstance(steps, list):
        raise error(f"{path}: 'steps' must be a list of step entries, got "
                    f"{type(steps).__name__}")
    out = []
    for k, entry in enumerate(steps):
        if not isinstance(entry, dict):
            raise error(f"{path}: steps[{k}] must be an object with an integer 'index', got "
                        f"{type(entry).__name__}")
        index = entry.get("index")
        if isinstance(index, bool) or not isinstance(index, int) or index < 0:
            raise error(f"{path}: steps[{k}] needs 'index', an integer >= 0, got {index!r} "
                        f"(steps[{k}] must be an object with an integer 'index')")
        frames = entry.get("frames", [])
        if not (isinstance(frames, list) and all(isinstance(f, str) for f in frames)):
            raise error(f"{path}: steps[{k}].frames must be a list of file names")
        regions = entry.get("regions", [])
        if not isinstance(regions, list):
            raise error(f"{path}: steps[{k}].regions must be a list")
        try:
            commanded, measured = (None if entry.get(key) is None else float(entry[key])
                                   for key in ("commanded_mm", "measured_mm"))
        except (TypeError, ValueError) as exc:
            raise error(f"{path}: steps[{k}] has a non-numeric position ({exc})") from exc
        out.append(StepEntry(index=index, commanded_mm=commanded, measured_mm=measured,
                             frames=tuple(frames), depth=_text(entry.get("depth")),
                             stereo_depth=_text(entry.get("stereo_depth")),
                             summary=_text(entry.get("summary")),
                             completed_utc=_text(entry.get("completed_utc")),
                             truth=_text(entry.get("truth")),
                             regions=tuple(r for r in regions if isinstance(r, dict)),
                             measure_on=_text(entry.get("measure_on"))))
    return tuple(out)


@dataclass(frozen=True)
class AnalysisHeader:
    """``analysis.json``'s top level: what was judged and how; sections stay plain JSON."""

    run_id: str | None
    kind: str
    verdict: str
    criteria: tuple[dict[str, Any], ...]
    planes: tuple[dict[str, Any], ...] = ()
    cards: tuple[dict[str, Any], ...] = ()
    step_response: dict[str, Any] | None = None
    truth_comparison: dict[str, Any] | None = None
    uncertainty_statement: str | None = None
    note: str | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any], path: Path, *, error: ErrorType = RunFolderError
                  ) -> AnalysisHeader:
        """Check the keys a report relies on; a broken one raises ``error`` naming it."""
        if d.get("format") != ANALYSIS_FORMAT:
            raise error(f"{path}: 'format' must be {ANALYSIS_FORMAT!r}, got {d.get('format')!r}")
        verdict = require(d, "verdict", str, path, error)
        if verdict not in VERDICTS:
            raise error(f"{path}: 'verdict' must be one of {VERDICTS}, got {verdict!r}")
        criteria = require(d, "criteria", list, path, error)
        for k, criterion in enumerate(criteria):
            if not isinstance(criterion, dict):
                raise error(f"{path}: criteria[{k}] must be an object")
            for key in ("name", "status"):
                if key not in criterion:
                    raise error(f"{path}: criteria[{k}] is missing {key!r}")
        for section in ("cards", "planes"):
            entries = d.get(section)
            if entries is not None and not isinstance(entries, list):
                raise error(f"{path}: {section!r} must be a list, got {type(entries).__name__}")
        for k, plane in enumerate(d.get("planes") or []):
            for key in ("step", "region"):
                if not isinstance(plane, dict) or key not in plane:
                    raise error(f"{path}: planes[{k}] is missing {key!r}")
            if plane.get("bbox_px") is None and plane.get("mask") is None:
                raise error(f"{path}: planes[{k}] has neither 'bbox_px' nor 'mask'")
        response = d.get("step_response")
        if response is not None and not (isinstance(response, dict)
                                         and isinstance(response.get("steps"), list)):
            raise error(f"{path}: 'step_response' must be an object with a 'steps' list")
        truth = d.get("truth_comparison")
        return cls(run_id=_text(d.get("run_id")), kind=str(d.get("kind") or ""),
                   verdict=verdict, criteria=tuple(criteria),
                   planes=tuple(d.get("planes") or ()), cards=tuple(d.get("cards") or ()),
                   step_response=response, truth_comparison=_table(truth) or None,
                   uncertainty_statement=_text(d.get("uncertainty_statement")),
                   note=_text(d.get("note")))


def new_analysis(run_id: str | None, kind: str, **sections: Any) -> dict[str, Any]:
    """A new ``analysis.json`` object, verdict INCOMPLETE and no criteria until judged;
    ``sections`` follow in the order given."""
    return {"format": ANALYSIS_FORMAT, "run_id": run_id, "kind": kind, "verdict": "INCOMPLETE",
            "criteria": [], **sections}


def require(data: dict[str, Any], key: str, types: type, path: Path,
            error: ErrorType = RunFolderError) -> Any:
    """``data[key]``, which must be a ``types``; else ``error`` naming the file and the key."""
    if key not in data:
        raise error(f"{path}: missing key {key!r}")
    if not isinstance(data[key], types):
        raise error(f"{path}: key {key!r} must be {types.__name__}, got {data[key]!r}")
    return data[key]


__all__ = ["ANALYSIS", "ANALYSIS_FORMAT", "CALIBRATED", "CALIBRATION", "DECISION_RULES", "FOLDERS",
           "KINDS",
           "LOCK", "MANIFEST", "MANIFEST_FORMAT", "RECIPE", "RESULTS_CSV", "RESULTS_PARQUET",
           "STAMP_FORMAT", "STATUSES", "UTC_FORMAT", "VERDICTS", "AnalysisHeader",
           "CalibrationRef", "FileRef", "ManifestHeader", "RecipeRef", "StepEntry", "depth_file",
           "frame_file", "mask_file", "new_analysis", "parse_steps", "step_files", "stereo_file",
           "require", "summary_file", "truth_file"]
