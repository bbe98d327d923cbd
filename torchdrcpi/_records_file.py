"""The records file of a sweep: one JSON object per finished run, one run per line.

The driver of a sweep is the file's only writer: it appends each record with one
``O_APPEND`` write and an ``fsync`` (:func:`append_line`), holds an advisory lock on the
file while it runs (:func:`records_lock`), and cuts a line torn by a crash before resuming
(:func:`drop_torn_tail`). :func:`read_records` checks every line against the format.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from torchdrcpi import _validate as v
from torchdrcpi._io import check_format_version, check_input_file, parse_json
from torchdrcpi.config import ALGORITHMS, KERNELS

METRICS = (
    "simulation_steps",
    "rollouts",
    "attempts",
    "time_s",
    "return",
    "success",
    "iterations",
    "evaluation_steps",
)
# Metrics that records made before they existed lack (aggregated as missing there).
NEWER_METRICS = ("success_noise_free", "steps", "steps_noise_free")
RECORD_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Job:
    """One run of a sweep.

    Parameters
    ----------
    domain : str
        Registered domain name.
    kernel : {"rbf", "poly"}
        SVM kernel.
    algorithm : {"rcpi", "drcpi"}
        The algorithm.
    seed : int
        The run's seed.
    """

    domain: str
    kernel: str
    algorithm: str
    seed: int

    @property
    def key(self) -> tuple[str, str, str, int]:
        """``(domain, kernel, algorithm, seed)``: identifies the run in a records file."""
        return (self.domain, self.kernel, self.algorithm, self.seed)


def base_record(job: Job, params: dict[str, Any]) -> dict[str, Any]:
    """The fields every record of ``job`` starts with: its identity and parameters."""
    return {
        "version": RECORD_FORMAT_VERSION,
        "domain": job.domain,
        "kernel": job.kernel,
        "algorithm": job.algorithm,
        "seed": job.seed,
        "params": params,
    }


def failed_record(job: Job, params: dict[str, Any], error: str) -> dict[str, Any]:
    """The record of a run that did not finish: its ``error``, no metrics."""
    record = base_record(job, params)
    record.update(status="error", error=error)
    return record


# Fields every record has, with their types (seed: a non-negative int).
_RECORD_FIELDS = {"domain": str, "kernel": str, "algorithm": str, "seed": int, "status": str}
_OK_FIELDS = ("params", *METRICS)
_STATUSES = ("ok", "error")


def _check_record(record: Any, where: str) -> None:
    """Raise ``ValueError`` naming ``where`` unless ``record`` is a record of this format."""
    if not isinstance(record, dict):
        raise ValueError(f"{where} is not a record (a JSON object), got {type(record).__name__}")
    check_format_version(
        record.get("version"), RECORD_FORMAT_VERSION, where, "record", " (use another records file)"
    )
    _check_identity(record, where)
    if record["status"] == "ok":
        _check_finished(record, where)
    elif not isinstance(record.get("error", ""), str):
        raise ValueError(f"{where}: field 'error' must be a string")


def _check_identity(record: dict[str, Any], where: str) -> None:
    """The fields that name the run and its status: present, typed, known values."""
    for name, kind in _RECORD_FIELDS.items():
        value = record.get(name)
        if kind is int:
            v.integer(value, f"{where}: field {name!r}", high=None)
        elif not isinstance(value, kind):
            raise ValueError(f"{where}: field {name!r} must be a {kind.__name__}, got {value!r}")
    if record["seed"] < 0:
        raise ValueError(f"{where}: field 'seed' must be >= 0, got {record['seed']!r}")
    for name, allowed in (
        ("algorithm", ALGORITHMS),
        ("kernel", KERNELS),
        ("status", _STATUSES),
    ):
        if record[name] not in allowed:
            raise ValueError(
                f"{where}: field {name!r} must be one of {allowed}, got {record[name]!r}"
            )


def _check_finished(record: dict[str, Any], where: str) -> None:
    """The fields of a finished run: its parameters, settings and finite metrics."""
    missing = [k for k in _OK_FIELDS if k not in record]
    if missing:
        raise ValueError(f"{where}: a finished run lacks the field(s) {missing}")
    if not isinstance(record["params"], dict):
        raise ValueError(f"{where}: field 'params' must be an object")
    if not isinstance(record.get("config", {}), dict):
        raise ValueError(f"{where}: field 'config' must be an object")
    for m in METRICS + tuple(k for k in NEWER_METRICS if k in record):
        v.real(record[m], f"{where}: field {m!r}")


def read_records(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The records of a (possibly interrupted) sweep; a torn last line is ignored.

    A last line without its newline that still parses as a whole record is kept (the
    process died between the record and its newline, or the file was edited).

    Parameters
    ----------
    path : str or os.PathLike
        A JSON-lines records file (it need not exist).

    Returns
    -------
    list of dict
        One record per line, in file order.

    Raises
    ------
    ValueError
        A line (other than a torn last one: a last line without its newline) is not
        UTF-8 JSON, is not a record object, has
        another format version, or lacks or mistypes a field; the message names the file
        and the line. Also for a path that is a directory or not a regular file (a FIFO
        would block the read forever).
    """
    check_input_file(path, "records file")
    if not os.path.exists(path):
        return []
    records = []
    with open(path, "rb") as f:
        data = f.read()
    lines = data.splitlines()
    # only a last line without its newline can be one a process died writing (that run
    # reruns, and drop_torn_tail cuts it); any other bad line is an error
    torn = bool(data) and not data.endswith(b"\n")
    for i, raw in enumerate(lines):
        if not raw.strip():
            continue
        where = f"{os.fspath(path)!r} line {i + 1}"
        try:
            record = parse_json(raw)
        except ValueError:
            if torn and i == len(lines) - 1:
                continue
            raise ValueError(f"{where} is not a JSON record") from None
        _check_record(record, where)
        records.append(record)
    return records


def record_key(record: dict[str, Any]) -> tuple[str, str, str, int]:
    """The run a record is of: ``(domain, kernel, algorithm, seed)``, as :attr:`Job.key`."""
    return (record["domain"], record["kernel"], record["algorithm"], int(record["seed"]))


def record_kind(record: dict[str, Any]) -> tuple[str, str, str]:
    """The group a record belongs to (timed per group): its key without the seed."""
    return (record["domain"], record["kernel"], record["algorithm"])


def append_line(path: str | os.PathLike, line: str) -> None:
    """Append one whole line with ``O_APPEND`` writes: no buffering splits it."""
    data = line.encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        while data:  # one write() for any record of normal size; loop for partial writes
            data = data[os.write(fd, data) :]
        os.fsync(fd)  # a finished run survives a power cut, not just a killed process
    finally:
        os.close(fd)


def drop_torn_tail(path: str | os.PathLike) -> None:
    """Cut a last line the process died while writing, so the next record starts clean.

    A last line that is a whole record (only its newline is missing) gets its newline
    instead: :func:`read_records` counted it as done. Both use one test of a torn line
    (:func:`~torchdrcpi._io.parse_json` fails on it: not UTF-8, not JSON), so a line the
    reader skipped is never kept here.
    """
    if not os.path.exists(path):
        return
    with open(path, "rb+") as f:
        data = f.read()
        if not data or data.endswith(b"\n"):
            return
        start = data.rfind(b"\n") + 1
        try:
            parse_json(data[start:])
        except ValueError:
            f.truncate(start)
        else:
            f.write(b"\n")


@contextlib.contextmanager
def records_lock(path: str | os.PathLike | None) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the records file during a sweep.

    A second sweep on the same file, in this or another process, is refused at once
    instead of writing the same runs twice. Where ``fcntl`` is missing (Windows) the
    sweep runs unlocked.
    """
    if path is None:
        yield
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    # The lock lives on the records file itself (created empty if need be): no lock file
    # is left behind, and the lock goes when the process dies, however it dies.
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(
                f"records file {os.fspath(path)!r} is in use by another sweep (it holds the "
                "file's lock); wait for it to finish or use another records file"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock
