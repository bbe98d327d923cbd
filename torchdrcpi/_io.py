"""Crash-safe output files: atomic replacement and up-front checks of output paths.

:func:`atomic_write` writes to a temporary file in the target's directory, flushes and
fsyncs it, then renames it over the target with :func:`os.replace`. A full disk, an error or
a kill at any moment leaves either the previous file or the new one, never a torn mix.
:func:`check_output_path` tells, before any work starts, whether a path can be written, and
:func:`check_input_file` whether an existing path can be read without blocking.

Three rules follow from that. A target that is a symbolic link is written *through*: the
file it points to is replaced and the link is kept. A target that exists but is not a
regular file (a FIFO, a device such as ``/dev/null``, a socket) is refused: replacing it
would destroy it, and opening it could block forever. A write killed before its rename
leaves a temporary file ``.NAME.PID.XXXXXXXX.tmp`` next to the target; the next write to
the same target removes those whose process ``PID`` no longer runs.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import tempfile
from collections.abc import Callable
from typing import IO, Any

import torch

__all__ = [
    "atomic_write",
    "check_format_version",
    "check_input_file",
    "check_output_path",
    "check_path_argument",
    "json_object",
    "load_payload",
    "parse_json",
    "tensor_problem",
]


def _fspath(path, what: str) -> str:
    if not isinstance(path, str | bytes | os.PathLike):  # (a bool is none of them)
        raise TypeError(f"{what} must be a path (str or os.PathLike), got {type(path).__name__}")
    path = os.fsdecode(os.fspath(path))
    if not path:
        raise ValueError(f"{what} must be a non-empty path")
    return path


def check_output_path(path: str | os.PathLike, what: str = "output file") -> str:
    """Raise unless ``path`` names a file that can be created or replaced.

    Parameters
    ----------
    path : str or os.PathLike
        The output file.
    what : str
        The name the messages give it (e.g. ``"--save"``).

    Returns
    -------
    str
        ``path`` as a string.

    Raises
    ------
    TypeError
        ``path`` is not a path.
    ValueError
        ``path`` is a directory, its folder does not exist or is not writable, or the file
        exists and is not a writable regular file (a FIFO, a device, a socket).
    """
    path = _fspath(path, what)
    if os.path.isdir(path):
        raise ValueError(f"{what} {path!r} is a directory; give a file name")
    _check_regular(path, what)
    folder = os.path.dirname(_resolve(path))
    if not os.path.isdir(folder):
        raise ValueError(f"{what} {path!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path!r}: folder {folder!r} is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ValueError(f"{what} {path!r} exists and is not writable")
    return path


def check_input_file(path: str | os.PathLike, what: str = "input file") -> str:
    """Raise unless ``path``, if it exists, is a regular file (not a FIFO, device, socket).

    Opening a FIFO for reading blocks until some process writes to it; this check turns
    that hang into an error. A path that does not exist passes (the caller decides).

    Parameters
    ----------
    path : str or os.PathLike
        The file to read.
    what : str
        Its name in the messages (e.g. ``"policy file"``).

    Returns
    -------
    str
        ``path`` as a string, to open.

    Raises
    ------
    TypeError
        ``path`` is not a path.
    ValueError
        ``path`` is empty, a directory, or exists and is not a regular file.
    """
    path = _fspath(path, what)
    if os.path.isdir(path):
        raise ValueError(f"{what} {path!r} is a directory, not a file")
    _check_regular(path, what)
    return path


def check_path_argument(path: object) -> None:
    """Raise ``TypeError`` unless ``path`` is a path (str, bytes or os.PathLike).

    Parameters
    ----------
    path : object
        The ``path`` argument of a loader.
    """
    if not isinstance(path, str | bytes | os.PathLike):  # (a bool is none of them)
        raise TypeError(f"path must be a str or os.PathLike, got {type(path).__name__}")


def load_payload(path: str | bytes | os.PathLike, what: str, noun: str) -> tuple[str, Any]:
    """The content of a policy or result file, read with ``torch.load(weights_only=True)``.

    No code in the file runs; the caller checks every field of what comes back.

    Parameters
    ----------
    path : str, bytes or os.PathLike
        The file (checked by :func:`check_path_argument`).
    what : str
        The kind of file in the messages, e.g. ``"policy file"``.
    noun : str
        What it holds, e.g. ``"policy"`` (``"... is not a readable torchdrcpi policy"``).

    Returns
    -------
    shown : str
        The path as the messages name it.
    payload : object
        What ``torch.load`` returned (unchecked).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        ``path`` is a directory or not a regular file, or ``torch.load`` cannot read it.
    """
    shown = os.fsdecode(os.fspath(path))
    if os.path.isdir(shown):
        raise ValueError(f"{shown!r} is a directory, not a {what}")
    check_input_file(shown, what)  # a FIFO would block torch.load forever
    try:
        payload = torch.load(shown, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # torch raises several types for truncated or foreign files
        raise ValueError(f"{shown!r} is not a readable torchdrcpi {noun}: {exc}") from exc
    return shown, payload


def tensor_problem(t: torch.Tensor) -> str | None:
    """Why a tensor read from a file cannot be one of its fields, or None if it can.

    Files hold dense tensors with data: a sparse one (any sparse layout) or one on the
    ``meta`` device (no data) would fail later with a raw torch error, in the checksum or
    in the first computation.

    Parameters
    ----------
    t : torch.Tensor
        A tensor ``torch.load`` returned.

    Returns
    -------
    str or None
        E.g. ``"is a sparse tensor (torch.sparse_coo); a dense tensor is required"``.
    """
    if t.layout != torch.strided:
        return f"is a sparse tensor ({t.layout}); a dense tensor is required"
    if t.is_meta:
        return "is a meta tensor (it holds no data); a tensor with data is required"
    return None


def check_format_version(
    version: object, expected: int, where: str, what: str, advice: str = ""
) -> None:
    """Raise unless a file's stored format ``version`` is the one this library reads.

    Parameters
    ----------
    version : object
        The version the file holds (any JSON value; a bool is never a version).
    expected : int
        The version this library writes and reads.
    where : str
        The file (or line) as the message names it.
    what : str
        The kind of file, e.g. ``"record"`` or ``"result"``.
    advice : str
        Appended to the message, e.g. ``" (use another records file)"``.

    Raises
    ------
    ValueError
        ``version`` is not ``expected``.
    """
    if isinstance(version, bool) or version != expected:
        raise ValueError(
            f"{where} has {what} format version {version!r}; this torchdrcpi reads version "
            f"{expected}{advice}"
        )


def parse_json(text: str | bytes) -> Any:
    """``text`` parsed as JSON, or a ``ValueError`` saying why not (never another error).

    Bytes must be UTF-8. JSON nested too deep for the parser (``RecursionError``) and
    integers too long to convert (Python's 4,300-digit limit) are refused as not JSON, as
    is a bad byte: a hostile file gets the same refusal as a damaged one.

    Parameters
    ----------
    text : str or bytes
        The JSON text.

    Returns
    -------
    object
        The parsed value.

    Raises
    ------
    ValueError
        ``text`` is not JSON that can be parsed; the message says what is wrong.
    """
    try:
        if isinstance(text, bytes):
            text = text.decode("utf-8")
        return json.loads(text)
    except UnicodeDecodeError as exc:
        raise ValueError(f"not UTF-8 ({exc.reason} at byte {exc.start})") from None
    except RecursionError:
        raise ValueError("nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError, or an integer beyond the digit limit
        raise ValueError(str(exc)) from None


def json_object(text: str, field: str, fail: Callable[[str, str], Exception]) -> dict:
    """``text`` parsed as a JSON object (a field of a file being loaded).

    Parameters
    ----------
    text : str
        The field's value.
    field : str
        Its name, for the message.
    fail : callable
        ``fail(field, problem)`` builds the exception to raise (it names the file).

    Returns
    -------
    dict
    """
    try:
        value = parse_json(text)
    except ValueError as exc:
        raise fail(field, f"is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise fail(field, f"must be a JSON object, got {type(value).__name__}")
    return value


def _check_regular(path: str, what: str) -> None:
    try:
        mode = os.stat(path).st_mode  # follows a symbolic link to what it names
    except OSError:
        return  # does not exist (or a dangling link): nothing to block on
    if not stat.S_ISREG(mode):
        kind = "not a regular file"
        if stat.S_ISFIFO(mode):
            kind = "a FIFO"
        elif stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
            kind = "a device"
        elif stat.S_ISSOCK(mode):
            kind = "a socket"
        raise ValueError(f"{what} {path!r} is {kind}; give a regular file")


def _resolve(path: str) -> str:
    """The file a write to ``path`` replaces: the target of a symbolic link, else ``path``."""
    return os.path.realpath(path) if os.path.islink(path) else os.path.abspath(path)


def _tmp_pattern(name: str) -> re.Pattern:
    # mkstemp's random part: 8 characters of [a-z0-9_]
    return re.compile(rf"\.{re.escape(name)}\.(\d+)\.[a-z0-9_]{{8}}\.tmp")


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError, OverflowError):
        return True  # exists (another user's), or cannot tell: keep its file
    return True


def _remove_stale_temporaries(folder: str, name: str) -> None:
    """Delete the temporaries of killed writes to ``folder/name`` (their process is gone)."""
    pattern = _tmp_pattern(name)
    with contextlib.suppress(OSError):
        for entry in os.scandir(folder):
            m = pattern.fullmatch(entry.name)
            if m and entry.is_file(follow_symlinks=False) and not _pid_alive(int(m.group(1))):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)


def atomic_write(
    path: str | os.PathLike,
    data: bytes | str | Callable[[IO[bytes]], None],
    what: str = "output file",
) -> None:
    """Replace ``path`` with ``data`` atomically (temporary file, fsync, ``os.replace``).

    Parameters
    ----------
    path : str or os.PathLike
        The target; its folder must exist. A symbolic link is written through (the file
        it names is replaced, the link kept).
    data : bytes, str or callable
        The content (``str`` is written as UTF-8), or a function that writes it to the
        binary file object it is given.
    what : str
        How error messages name the file.

    Raises
    ------
    TypeError, ValueError
        As :func:`check_output_path`.
    OSError
        Writing failed (e.g. the disk is full); ``path`` is then untouched and the
        temporary file removed.
    """
    path = _resolve(check_output_path(path, what))
    folder, name = os.path.split(path)
    _remove_stale_temporaries(folder, name)
    mode = None
    if os.path.exists(path):
        mode = os.stat(path).st_mode & 0o777
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.{os.getpid()}.", suffix=".tmp", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data.encode("utf-8") if isinstance(data, str) else data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, mode if mode is not None else 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_dir(folder)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_dir(folder: str) -> None:
    # Makes the rename itself durable; not supported everywhere (e.g. Windows).
    with contextlib.suppress(OSError):
        fd = os.open(folder, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
