"""What the benchmarks share: seed ranges, a stopwatch, their records and where they ran.

- :func:`parse_seeds`: ``--seeds 0-29`` / ``3,5,9`` / ``0-9,100-104`` → a sorted list.
- :class:`Stopwatch`: wall seconds of a ``with`` block (``time.perf_counter``).
- :func:`read_rows` / :func:`append_row`: a JSONL record that a killed run resumes from:
  each row is one whole line, written and synced in one call
  (:func:`torchdrcpi._records_file.append_line`), and a torn last line is dropped on
  reading, so that row runs again.
- :func:`platform_stamp`: where a row was measured (commit, torch, threads, CPU, ...).
- :data:`RECORDS`: ``benchmarks/records/``, where the records go by default
  (``MANIFEST.md`` there says what each holds).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path
from types import TracebackType
from typing import Any

from torchdrcpi._platform import describe
from torchdrcpi._records_file import append_line, drop_torn_tail

ROOT = Path(__file__).resolve().parents[1]
RECORDS = ROOT / "benchmarks" / "records"

__all__ = [
    "RECORDS",
    "ROOT",
    "Stopwatch",
    "append_row",
    "commit",
    "parse_seeds",
    "platform_stamp",
    "read_rows",
]


def parse_seeds(text: str) -> list[int]:
    """``"0-29"``, ``"3,5,9"`` or ``"0-9,100-104"`` → a sorted list of seeds.

    Parameters
    ----------
    text : str
        Comma-separated seeds and inclusive ranges ``lo-hi``.

    Returns
    -------
    list of int
        The seeds, sorted, each once.
    """
    seeds: set[int] = set()
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        if not lo.isdigit() or (sep and not hi.isdigit()):
            raise ValueError(f"--seeds expects e.g. 0-29 or 3,5,9, got {text!r}")
        seeds.update(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    return sorted(seeds)


class Stopwatch:
    """Wall seconds of a ``with`` block: ``with Stopwatch() as t: ...; t.seconds``."""

    def __init__(self) -> None:
        self.start = 0.0
        self.seconds = 0.0

    def __enter__(self) -> Stopwatch:
        self.start = time.perf_counter()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.seconds = time.perf_counter() - self.start


def read_rows(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a JSONL record, oldest first; ``[]`` when it does not exist.

    Parameters
    ----------
    path : str or path-like
        The record.

    Returns
    -------
    list of dict
        One dict per whole line (a torn last line, left by a killed run, is removed from
        the file first).
    """
    if not os.path.exists(path):
        return []
    drop_torn_tail(os.fspath(path))
    with open(path, encoding="utf-8") as f:
        return [json.loads(line) for line in f if line.strip()]


def append_row(path: str | os.PathLike[str], row: dict[str, Any]) -> None:
    """Append ``row`` to the JSONL record at ``path`` as one whole, synced line.

    Parameters
    ----------
    path : str or path-like
        The record (created, with its folder, if missing).
    row : dict
        A JSON-serialisable row.
    """
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    append_line(os.fspath(path), json.dumps(row) + "\n")


def commit() -> str | None:
    """The checkout's commit (short hash, ``+dirty`` with uncommitted changes), or None
    outside a git checkout.

    Returns
    -------
    str or None
        E.g. ``"ad5b6f7"`` or ``"ad5b6f7+dirty"``.
    """
    try:
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        changes = subprocess.run(
            ["git", "-C", str(ROOT), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return head + ("+dirty" if changes else "")


def platform_stamp(device: str = "cpu") -> dict[str, Any]:
    """Where a row is measured: the library's platform description plus the commit.

    Parameters
    ----------
    device : str
        The device the measurement runs on.

    Returns
    -------
    dict
        :func:`torchdrcpi._platform.describe` (torchdrcpi and torch versions, CPU model,
        threads, device, ...) with ``commit`` (:func:`commit`).
    """
    return {"commit": commit(), **describe(device)}
