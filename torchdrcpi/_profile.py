"""Profiling labels: the library's hot functions show up by name in a torch profile.

:func:`labelled` wraps a function in ``torch.profiler.record_function("torchdrcpi.<name>")``
while a profiler runs, so that ``torch.profiler.profile`` attributes time to the library's
phases (``benchmarks/fit_speed.py`` reads its breakdown from them)::

    with torch.profiler.profile() as prof:
        torchdrcpi.fit("pendulum", progress=False)
    [e for e in prof.events() if e.name.startswith("torchdrcpi.")]

Without a profiler the label is skipped: entering ``record_function`` costs ~30 µs on a
busy CPU (measured: 32 µs a call, against 1.8 µs for the profiler check alone), and an
unprofiled fit should not pay for it.
"""

from __future__ import annotations

import contextlib
import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

import torch
from torch.profiler import record_function

__all__ = ["labelled"]

P = ParamSpec("P")
R = TypeVar("R")

# torch's own test of a running profiler (autograd or kineto); absent in some builds, where
# every call is labelled
_profiling: Callable[[], bool] = getattr(torch.autograd, "_profiler_enabled", lambda: True)


def labelled(name: str) -> Callable[[Callable[P, R]], Callable[P, R]]:
    """Decorate a function so that a torch profile shows its calls as ``torchdrcpi.<name>``.

    Parameters
    ----------
    name : str
        The label after ``torchdrcpi.`` (e.g. ``"rollouts"``).

    Returns
    -------
    callable
        The decorator.
    """
    label = f"torchdrcpi.{name}"

    def decorate(fn: Callable[P, R]) -> Callable[P, R]:
        @functools.wraps(fn)
        def run(*args: P.args, **kwargs: P.kwargs) -> R:
            scope = record_function(label) if _profiling() else contextlib.nullcontext()
            with scope:
                return fn(*args, **kwargs)

        return run

    return decorate
