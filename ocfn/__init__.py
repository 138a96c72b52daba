"""The Optical Clue Fusion Network depth pipeline and plane/region measurements.

Pure functions on arrays and a calibration; imports nothing from the rest of the product.
"""

from ocfn.errors import CalibrationError, FrameError, ModelError, NoStereoMatchesError, OcfnError

__all__ = ["CalibrationError", "FrameError", "ModelError", "NoStereoMatchesError", "OcfnError"]
