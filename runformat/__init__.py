"""The run folder's schema, once: names, typed records, readers and writers.

``inspection`` writes run folders through it and ``reports`` reads them through it, so neither
needs the other. It imports nothing from the project but ``exitcodes`` and ``ocfn``'s file and
image helpers (``docs/contracts.md`` §4).
"""

from runformat.files import (
    RunFolderError,
    encode_image,
    finite_or_none,
    json_bytes,
    jsonable,
    read_float_tiff,
    read_frame,
    read_json,
    read_mask,
)
from runformat.schema import (
    ANALYSIS,
    ANALYSIS_FORMAT,
    CALIBRATED,
    CALIBRATION,
    DECISION_RULES,
    FOLDERS,
    KINDS,
    LOCK,
    MANIFEST,
    MANIFEST_FORMAT,
    RECIPE,
    RESULTS_CSV,
    RESULTS_PARQUET,
    STAMP_FORMAT,
    STATUSES,
    UTC_FORMAT,
    VERDICTS,
    AnalysisHeader,
    CalibrationRef,
    FileRef,
    ManifestHeader,
    RecipeRef,
    StepEntry,
    depth_file,
    frame_file,
    mask_file,
    new_analysis,
    parse_steps,
    require,
    step_files,
    stereo_file,
    summary_file,
    truth_file,
)

__all__ = ["ANALYSIS", "ANALYSIS_FORMAT", "CALIBRATED", "CALIBRATION", "DECISION_RULES", "FOLDERS",
           "KINDS",
           "LOCK", "MANIFEST", "MANIFEST_FORMAT", "RECIPE", "RESULTS_CSV", "RESULTS_PARQUET",
           "STAMP_FORMAT", "STATUSES", "UTC_FORMAT", "VERDICTS", "AnalysisHeader",
           "CalibrationRef", "FileRef", "ManifestHeader", "RecipeRef", "RunFolderError",
           "StepEntry", "depth_file", "encode_image", "finite_or_none", "frame_file",
           "json_bytes", "jsonable", "mask_file", "new_analysis", "parse_steps",
           "read_float_tiff", "read_frame", "read_json", "read_mask", "require", "step_files",
           "stereo_file", "summary_file", "truth_file"]
