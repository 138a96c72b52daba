"""OCFN Inspect's application layer: recipes, cameras (real and the virtual rig), the runner,
the analysis and the command line.

``__version__`` (the installed distribution's version) is read on first use (PEP 562):
``importlib.metadata`` costs more than the rest of ``ocfn --help`` together.
"""

from __future__ import annotations

__all__ = ["__version__"]

__version__: str  # declared for type checkers; the value comes from ``__getattr__``


def _installed_version() -> str:
    """The ``ocfn-inspect`` distribution's version, or ``0.0.0+unknown`` when not installed."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("ocfn-inspect")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0.0.0+unknown"


def __getattr__(name: str) -> str:
    """Read ``__version__`` on first access."""
    if name != "__version__":
        raise AttributeError(f"module 'inspection' has no attribute {name!r}")
    value = _installed_version()
    globals()["__version__"] = value
    return value
