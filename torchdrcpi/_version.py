"""The library's version, from the installed distribution's metadata (``pyproject.toml``
holds it, in one place)."""

from __future__ import annotations

from importlib import metadata

try:
    __version__ = metadata.version("torchdrcpi")
except metadata.PackageNotFoundError:  # a checkout on sys.path that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
