"""OCFN Inspect's application layer: recipes, cameras (real and the virtual rig), the runner,
the analysis and the command line."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("ocfn-inspect")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
