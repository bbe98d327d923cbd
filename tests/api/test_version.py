"""The version: pyproject.toml holds it; the package reports it from the metadata that
describes its own directory, else from its checkout's pyproject.toml, else 0+unknown."""

from __future__ import annotations

import json
from importlib import metadata
from pathlib import Path

import pytest

import torchdrcpi
from torchdrcpi import _version

ROOT = Path(__file__).resolve().parents[2]


def _pyproject_version(path: Path) -> str:
    tomllib = pytest.importorskip("tomllib")  # Python 3.11+
    return tomllib.loads(path.read_text())["project"]["version"]


def test_version_is_the_one_in_pyproject():
    # a fresh (editable) install reads it from the metadata, a checkout on PYTHONPATH beside
    # another install from its pyproject.toml: both give the checkout's version
    assert torchdrcpi.__version__ == _pyproject_version(ROOT / "pyproject.toml")
    assert torchdrcpi.__version__ != _version.UNKNOWN


def test_installed_metadata_of_this_checkout_matches_pyproject():
    try:
        dist = metadata.distribution("torchdrcpi")
    except metadata.PackageNotFoundError:
        pytest.skip("torchdrcpi is not installed")
    direct = json.loads(dist.read_text("direct_url.json") or "{}")
    if direct.get("url") != ROOT.as_uri():
        pytest.skip(f"the installed torchdrcpi is not this checkout ({direct.get('url')})")
    # stale metadata (pyproject bumped without reinstalling) would show here
    assert dist.version == _pyproject_version(ROOT / "pyproject.toml")


def _checkout(tmp_path: Path, pyproject: str | None) -> Path:
    package = tmp_path / "src" / "torchdrcpi"
    package.mkdir(parents=True)
    (package / "__init__.py").write_text("")
    if pyproject is not None:
        (tmp_path / "src" / "pyproject.toml").write_text(pyproject)
    return package


def _dist(tmp_path: Path, version: str, editable_source: Path | None) -> metadata.Distribution:
    info = tmp_path / f"torchdrcpi-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: torchdrcpi\nVersion: {version}\n")
    if editable_source is not None:
        url = {"url": editable_source.as_uri(), "dir_info": {"editable": True}}
        (info / "direct_url.json").write_text(json.dumps(url))
    return metadata.PathDistribution(info)


PYPROJECT = '[project]\nname = "torchdrcpi"\nversion = "3.4.5"\n\n[project.optional-dependencies]\n'


def test_metadata_counts_only_for_the_directory_it_describes(tmp_path, monkeypatch):
    package = _checkout(tmp_path, PYPROJECT)
    (tmp_path / "a").mkdir()
    ours = _dist(tmp_path / "a", "9.9.9", package.parent)  # an editable install of it
    monkeypatch.setattr(_version.metadata, "distribution", lambda name: ours)
    assert _version.resolve(package) == "9.9.9"
    other = tmp_path / "elsewhere"
    other.mkdir()
    (tmp_path / "b").mkdir()
    theirs = _dist(tmp_path / "b", "0.1.0", other)  # an editable install of another checkout
    monkeypatch.setattr(_version.metadata, "distribution", lambda name: theirs)
    assert _version.resolve(package) == "3.4.5"


def test_without_metadata_the_checkout_pyproject_or_unknown(tmp_path, monkeypatch):
    def missing(name):
        raise metadata.PackageNotFoundError(name)

    monkeypatch.setattr(_version.metadata, "distribution", missing)
    assert _version.resolve(_checkout(tmp_path / "1", PYPROJECT)) == "3.4.5"
    assert _version.resolve(_checkout(tmp_path / "2", None)) == "0+unknown"
    another_project = PYPROJECT.replace('"torchdrcpi"', '"something-else"')
    assert _version.resolve(_checkout(tmp_path / "3", another_project)) == "0+unknown"
