"""lfdpipe: logged robot demonstrations to learned, simulation-validated skills."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("lfdpipe")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
