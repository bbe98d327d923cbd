"""Crash-safe output files: atomic replacement and up-front checks of output paths.

:func:`atomic_write` writes to a temporary file in the target's directory, flushes and
fsyncs it, then renames it over the target with :func:`os.replace`. A full disk, an error or
a kill at any moment leaves either the previous file or the new one, never a torn mix.
:func:`check_output_path` tells, before any work starts, whether a path can be written.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable
from typing import IO

__all__ = ["atomic_write", "check_output_path"]


def _fspath(path, what: str) -> str:
    if isinstance(path, bool) or not isinstance(path, str | bytes | os.PathLike):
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
        How the message names it (e.g. ``"--save"``).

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
        exists and is not writable.
    """
    path = _fspath(path, what)
    if os.path.isdir(path):
        raise ValueError(f"{what} {path!r} is a directory; give a file name")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise ValueError(f"{what} {path!r}: folder {folder!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ValueError(f"{what} {path!r}: folder {folder!r} is not writable")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        raise ValueError(f"{what} {path!r} exists and is not writable")
    return path


def atomic_write(
    path: str | os.PathLike,
    data: bytes | str | Callable[[IO[bytes]], None],
    what: str = "output file",
) -> None:
    """Replace ``path`` with ``data`` atomically (temporary file, fsync, ``os.replace``).

    Parameters
    ----------
    path : str or os.PathLike
        The target; its folder must exist.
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
    path = check_output_path(path, what)
    folder = os.path.dirname(os.path.abspath(path))
    mode = None
    if os.path.exists(path):
        mode = os.stat(path).st_mode & 0o777
    fd, tmp = tempfile.mkstemp(prefix=f".{os.path.basename(path)}.", suffix=".tmp", dir=folder)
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
