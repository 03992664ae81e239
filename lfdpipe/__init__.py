"""lfdpipe: logged robot demonstrations to learned, simulation-validated skills."""

import os
import platform
import sys
from importlib.metadata import PackageNotFoundError, version

if "numpy" not in sys.modules and platform.machine() in ("x86_64", "AMD64"):
    # Same inputs, same bytes on every x86-64 machine: numpy's AVX-512 loops (exp, log,
    # arctan2) round differently in the last bit from its AVX2 ones, so they are left
    # off unless the caller chose (an empty variable keeps them all).
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", "X86_V4 AVX512_ICL AVX512_SPR")

try:
    __version__ = version("lfdpipe")
except PackageNotFoundError:  # pragma: no cover - running from a source tree
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
