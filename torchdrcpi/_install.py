"""How to install an optional extra, in a command that works where this copy is installed.

From a checkout of the repository (an editable install: ``pyproject.toml`` and
``.ci/constraints.txt`` beside the package) the command installs the extra from that
checkout with the project's pinned constraints; from an installed release, from the
package index.
"""

from __future__ import annotations

from pathlib import Path

__all__ = ["install_hint"]


def _checkout() -> Path | None:
    """The repository this package is imported from, or None for an installed release."""
    root = Path(__file__).resolve().parent.parent
    if (root / "pyproject.toml").is_file() and (root / ".ci" / "constraints.txt").is_file():
        return root
    return None


def install_hint(extra: str) -> str:
    """The command that installs the optional ``extra`` (``"gym"``, ``"ray"``, ...).

    Parameters
    ----------
    extra : str
        A name of ``pyproject.toml``'s ``[project.optional-dependencies]``.

    Returns
    -------
    str
        ``python -m pip install -c <checkout>/.ci/constraints.txt -e "<checkout>[gym]"``
        from a checkout, else ``python -m pip install "torchdrcpi[gym]"``.
    """
    root = _checkout()
    if root is None:
        return f'python -m pip install "torchdrcpi[{extra}]"'
    return (
        f'python -m pip install -c "{root / ".ci" / "constraints.txt"}" -e "{root}[{extra}]" '
        f'(this checkout; from a release: python -m pip install "torchdrcpi[{extra}]")'
    )
