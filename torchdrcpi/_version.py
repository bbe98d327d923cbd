"""The library's version: ``pyproject.toml`` holds it, in one place.

An installed copy reads it from its distribution's metadata
(``importlib.metadata.version("torchdrcpi")``). A source checkout put first on
``sys.path`` beside another installed copy (``PYTHONPATH=checkout``) would get that other
copy's metadata, so the metadata counts only when it describes this very directory;
otherwise the checkout's own ``pyproject.toml`` gives the version, and ``0+unknown`` says
that neither is there to read.
"""

from __future__ import annotations

import json
import re
from importlib import metadata
from pathlib import Path
from urllib.parse import unquote, urlparse

UNKNOWN = "0+unknown"

__all__ = ["UNKNOWN", "__version__", "resolve"]


def _describes(dist: metadata.Distribution, package_dir: Path) -> bool:
    """Whether ``dist`` is the installation of the package in ``package_dir``."""
    direct = dist.read_text("direct_url.json")  # PEP 610: how pip installed it
    if direct:
        info = json.loads(direct)
        if info.get("dir_info", {}).get("editable") and info.get("url", "").startswith("file:"):
            source = Path(unquote(urlparse(info["url"]).path)).resolve()
            return source == package_dir.parent
    located = Path(str(dist.locate_file("torchdrcpi/__init__.py"))).resolve()
    return located.parent == package_dir


def _pyproject_version(pyproject: Path) -> str | None:
    """``[project] version`` of the torchdrcpi project in ``pyproject``, or None."""
    try:
        text = pyproject.read_text(encoding="utf-8")
    except OSError:
        return None
    project = re.search(r"^\[project\]\s*$(.*?)(?=^\[|\Z)", text, re.M | re.S)
    if project is None or not re.search(r'^name\s*=\s*"torchdrcpi"', project.group(1), re.M):
        return None
    version = re.search(r'^version\s*=\s*"([^"]+)"', project.group(1), re.M)
    return version.group(1) if version else None


def resolve(package_dir: Path) -> str:
    """The version of the torchdrcpi package whose files are in ``package_dir``.

    Parameters
    ----------
    package_dir : Path
        The directory that holds the package's ``__init__.py``.

    Returns
    -------
    str
        The installed distribution's version where its metadata describes
        ``package_dir``; else the version in ``package_dir/../pyproject.toml`` (a source
        checkout); else ``"0+unknown"``.
    """
    package_dir = package_dir.resolve()
    try:
        dist = metadata.distribution("torchdrcpi")
    except metadata.PackageNotFoundError:
        dist = None
    if dist is not None and _describes(dist, package_dir):
        return dist.version
    return _pyproject_version(package_dir.parent / "pyproject.toml") or UNKNOWN


__version__ = resolve(Path(__file__).parent)
