"""Profiling labels: the library's hot functions show up by name in a torch profile.

:func:`labelled` wraps a function in ``torch.profiler.record_function("torchdrcpi.<name>")``,
so that ``torch.profiler.profile`` attributes time to the library's
phases (``benchmarks/fit_speed.py`` reads its breakdown from them)::

    with torch.profiler.profile() as prof:
        torchdrcpi.fit("pendulum", progress=False)
    [e for e in prof.events() if e.name.startswith("torchdrcpi.")]

The labels sit on calls that each do much work (a batch of rollouts, an evaluation, an SVM
fit): a default mountain-car fit enters 44 of them. Without a profiler a label costs ~30 µs
on a busy CPU (measured: 32 µs a call), ~1.4 ms a fit, next to its 4.5-5.5 s; the same fit
with and without the labels measured within run-to-run noise.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import ParamSpec, TypeVar

from torch.profiler import record_function

__all__ = ["labelled"]

P = ParamSpec("P")
R = TypeVar("R")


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
            with record_function(label):
                return fn(*args, **kwargs)

        return run

    return decorate
