"""Errors raised by the application layer. Messages name the file, the key and the rule."""

from __future__ import annotations


class InspectionError(Exception):
    """Base class of every error the ``inspection`` package raises on purpose."""


class RecipeError(InspectionError, ValueError):
    """A recipe file is malformed or asks for something impossible.

    ``problems`` holds every problem found (validation reports them all at once).
    """

    def __init__(self, message: str, problems: list[str] | None = None) -> None:
        super().__init__(message)
        self.problems: list[str] = list(problems or [])


class CameraError(InspectionError):
    """A camera is missing, misconfigured or failed to deliver a frame."""


class RunError(InspectionError):
    """A run folder cannot be created, resumed or completed."""


__all__ = ["CameraError", "InspectionError", "RecipeError", "RunError"]
