"""The argument vocabulary: one check per kind of value, one error style.

Every check takes the value and the name the user wrote it under, returns the value in
canonical form (a Python ``int``/``float``, a :class:`torch.device`, a :class:`torch.dtype`)
and raises :class:`InvalidArgument` — both a ``ValueError`` and a ``TypeError``, as
scikit-learn's ``InvalidParameterError`` is, so callers that catch either keep working —
with the message ``"<name> must be <rule>, got <value>"``. Booleans are never numbers
here, and complex numbers never reals.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection
from typing import Any

import numpy as np
import torch

__all__ = [
    "FLOAT_DTYPES",
    "InvalidArgument",
    "available_devices",
    "boolean",
    "check_device",
    "dtype",
    "instance",
    "integer",
    "non_negative_int",
    "one_of",
    "positive_int",
    "probability",
    "progress",
    "real",
    "seed",
]


class _Names(dict):
    """A dict keyed by names whose ``in`` answers False for an unhashable value (a list
    given for a name) instead of raising "unhashable type"."""

    def __contains__(self, key: object) -> bool:
        try:
            return super().__contains__(key)
        except TypeError:
            return False


#: The floating dtypes the library computes in, by the names files and options use.
FLOAT_DTYPES: dict[str, torch.dtype] = _Names(float32=torch.float32, float64=torch.float64)

_INT64_MAX = 2**63 - 1


class InvalidArgument(ValueError, TypeError):
    """An argument of the wrong kind or out of range (the message names it and the rule).

    Attributes
    ----------
    name : str or None
        The name the argument was checked under (what the user wrote), for callers that
        report it in their own words (the CLI names its option).
    """

    def __init__(self, message: str, name: str | None = None) -> None:
        super().__init__(message)
        self.name = name


def _is_bool(value: Any) -> bool:
    return isinstance(value, bool | np.bool_)  # numpy 2 names its type "bool", not "bool_"


def instance(value: Any, name: str, types: type | tuple[type, ...]) -> Any:
    """``value`` unchanged if it is an instance of ``types``, else a ``TypeError``."""
    if not isinstance(value, types):
        want = " or ".join(t.__name__ for t in (types if isinstance(types, tuple) else (types,)))
        raise InvalidArgument(
            f"{name} must be a {want}, got {type(value).__name__} {value!r}", name
        )
    return value


def integer(value: Any, name: str, *, low: int | None = None, high: int | None = _INT64_MAX) -> int:
    """``value`` as an ``int`` in ``[low, high]`` (default ``high``: the int64 maximum).

    Integral values of any kind (Python, NumPy) pass; bools, floats and strings do not.
    """
    if _is_bool(value) or not isinstance(value, numbers.Integral):
        raise InvalidArgument(f"{name} must be {_int_rule(low, high)}, got {_shown(value)}", name)
    v = int(value)
    above = high is not None and v > high
    if above or (low is not None and v < low):
        rule = _int_rule(low, high, above)
        raise InvalidArgument(f"{name} must be {rule}, got {_shown(value)}", name)
    return v


def _int_rule(low: int | None, high: int | None, above: bool = False) -> str:
    # the int64 bound is only worth naming to a value beyond it
    shown = None if high is None or (high == _INT64_MAX and not above) else high
    top = "2**63 - 1" if shown == _INT64_MAX else shown
    if low is not None and shown is not None:
        return f"an integer in [{low}, {top}]"
    if low is not None:
        return f"an integer >= {low}"
    if shown is not None:
        return f"an integer <= {top}"
    return "an integer"


def positive_int(value: Any, name: str, *, high: int | None = _INT64_MAX) -> int:
    """``value`` as an ``int >= 1`` (see :func:`integer`)."""
    return integer(value, name, low=1, high=high)


def non_negative_int(value: Any, name: str, *, high: int | None = _INT64_MAX) -> int:
    """``value`` as an ``int >= 0`` (see :func:`integer`)."""
    return integer(value, name, low=0, high=high)


def real(
    value: Any,
    name: str,
    *,
    low: float | None = None,
    high: float | None = None,
    low_open: bool = False,
    high_open: bool = False,
) -> float:
    """``value`` as a finite ``float`` within the given bounds (open or closed).

    Real numbers of any kind (Python, NumPy) pass; bools, complex numbers and strings do
    not; NaN and infinities do not.
    """
    rule = _real_rule(low, high, low_open, high_open)
    if _is_bool(value) or not isinstance(value, numbers.Real):
        raise InvalidArgument(f"{name} must be {rule}, got {_shown(value)}", name)
    try:
        v = float(value)
    except OverflowError:  # an integer beyond float range (10**400)
        v = math.inf
    ok = math.isfinite(v)
    if ok and low is not None:
        ok = v > low if low_open else v >= low
    if ok and high is not None:
        ok = v < high if high_open else v <= high
    if not ok:
        raise InvalidArgument(f"{name} must be {rule}, got {_shown(value)}", name)
    return v


def _shown(value: Any) -> str:
    """``repr(value)``, but a huge integer by its size: Python refuses to print an int of
    over 4,300 digits, and one of hundreds would drown the message."""
    if isinstance(value, numbers.Integral) and not _is_bool(value):
        bits = int(value).bit_length()
        if bits > 128:
            return f"an integer of about {int(bits * math.log10(2)) + 1} digits"
    return repr(value)


def _real_rule(low, high, low_open, high_open) -> str:
    if low is not None and high is not None:
        left, right = "(" if low_open else "[", ")" if high_open else "]"
        return f"a finite number in {left}{low:g}, {high:g}{right}"
    if low is not None:
        return f"a finite number {'>' if low_open else '>='} {low:g}"
    if high is not None:
        return f"a finite number {'<' if high_open else '<='} {high:g}"
    return "a finite number"


def probability(value: Any, name: str, *, open_ends: bool = False) -> float:
    """``value`` as a ``float`` in ``[0, 1]`` (``(0, 1)`` with ``open_ends``)."""
    return real(value, name, low=0.0, high=1.0, low_open=open_ends, high_open=open_ends)


def one_of(value: Any, name: str, allowed: Collection[Any]) -> Any:
    """The element of ``allowed`` equal to ``value``, else a ``ValueError`` listing them.

    The allowed element is returned, not ``value``: a NumPy bool or string given for a
    Python one comes back as the Python one (what JSON and ``is True`` tests take). A bool
    matches only a bool, so ``1`` is not ``True`` here.
    """
    for a in allowed:
        # compared one by one, never hashed: an unhashable value (a list) is simply unknown
        if _is_bool(a) == _is_bool(value) and _equal(a, value):
            return a
    raise InvalidArgument(f"unknown {name} {value!r}: {name} must be one of {tuple(allowed)}", name)


def _equal(a: Any, value: Any) -> bool:
    try:
        return bool(a == value)
    except (TypeError, ValueError):  # an array's elementwise == has no single truth value
        return False


def seed(value: Any, name: str = "seed", *, high: int | None = None) -> int:
    """``value`` as an ``int >= 0`` (at most ``high``; default: any size, as
    :class:`numpy.random.SeedSequence` takes), a random seed."""
    out_of_range = high is not None and _is_integer(value) and value > high
    if not _is_integer(value) or value < 0 or out_of_range:
        rule = "a non-negative integer" + ("" if high is None else f" <= {high}")
        raise InvalidArgument(f"{name} must be {rule}, got {_shown(value)}", name)
    return int(value)


def _is_integer(value: Any) -> bool:
    return isinstance(value, numbers.Integral) and not _is_bool(value)


def progress(value: Any, name: str = "progress") -> Any:
    """``value`` unchanged if it is True, False, None, a verbosity level 0, 1 or 2 (an int;
    True is 1) or a callable (what receives progress records), else an
    :class:`InvalidArgument`."""
    if value is None or _is_bool(value) or callable(value):
        return bool(value) if _is_bool(value) else value
    if isinstance(value, int | np.integer):
        if not 0 <= int(value) <= 2:
            raise InvalidArgument(
                f"{name} must be True, False, None, a verbosity level 0, 1 or 2 (0 silent, "
                f"1 a line per iteration, 2 a line per attempt too), or a callable taking an "
                f"AttemptRecord, got {value!r}",
                name,
            )
        return int(value)
    raise InvalidArgument(
        f"{name} must be True, False, None, a verbosity level 0, 1 or 2, or a callable "
        f"taking an AttemptRecord, got {value!r}",
        name,
    )


def boolean(value: Any, name: str) -> bool:
    """``value`` as a ``bool``: ``True``/``False`` (Python or NumPy), nothing else."""
    if not _is_bool(value):
        raise InvalidArgument(f"{name} must be True or False, got {value!r}", name)
    return bool(value)


def dtype(value: Any, name: str = "dtype") -> torch.dtype:
    """``value`` as one of :data:`FLOAT_DTYPES`, given as a ``torch.dtype`` or its name."""
    if isinstance(value, str) and value in FLOAT_DTYPES:
        return FLOAT_DTYPES[value]
    if isinstance(value, torch.dtype) and value in FLOAT_DTYPES.values():
        return value
    raise InvalidArgument(
        f"{name} must be torch.float32 or torch.float64 (or their names), got {value!r}", name
    )


def available_devices() -> list[str]:
    """The device names this machine and torch build can use, e.g. ``['cpu', 'cuda:0']``.

    Returns
    -------
    list of str
    """
    names = ["cpu"]
    if torch.cuda.is_available():
        names += [f"cuda:{i}" for i in range(torch.cuda.device_count())]
    mps = getattr(torch.backends, "mps", None)
    if mps is not None and mps.is_available():
        names.append("mps")
    return names


def check_device(device: object, name: str = "device") -> torch.device:
    """``device`` as a usable :class:`torch.device`, or a ``ValueError`` naming the usable ones.

    Parameters
    ----------
    device : str, torch.device or None
        ``None`` means the CPU.
    name : str
        The argument's name, for the message.

    Returns
    -------
    torch.device

    Raises
    ------
    TypeError
        ``device`` is neither a string, a :class:`torch.device` nor None.
    ValueError
        The device does not exist on this machine (or this torch build).
    """
    if device is None:
        return torch.device("cpu")
    if not isinstance(device, str | torch.device):
        raise TypeError(
            f"{name} must be a string such as 'cpu' or 'cuda:0', a torch.device or None, "
            f"got {type(device).__name__}"
        )
    usable = available_devices()
    try:
        dev = torch.device(device)
    except (RuntimeError, ValueError):
        raise ValueError(f"unknown {name} {device!r}; available: {usable}") from None
    ok = dev.type == "cpu" and dev.index in (None, 0)
    if dev.type == "cuda" and torch.cuda.is_available():
        ok = dev.index is None or dev.index < torch.cuda.device_count()
    elif dev.type == "mps":
        ok = "mps" in usable
    if ok:
        # the device tensors made there report ("cpu:0" is "cpu", "cuda" is "cuda:0"), so
        # that comparisons with a tensor's device hold
        return torch.empty(0, device=dev).device
    raise ValueError(f"{name} {str(device)!r} is not available here; available: {usable}")
