"""How many CPU threads a fit uses, and why one is the default.

A fit's hot loops are small tensor operations: an evaluation step on a few hundred
states is bound by the per-operation overhead, and even the large rollout batches
(10⁴–10⁵ trajectories) gain little from a second thread on a 2-core machine. Extra threads
cost a synchronisation per operation, and when another process competes for the cores a
thread that waits for a core stalls every operation. Measured on a 2-core machine with the
revision before this policy (``benchmarks/fit_speed.py``, seeds 0–1): with torch's default
of 2 threads a mountain-car fit took 1.9 s quiet and 11.8 s next to one CPU-bound process
(6.1×), an acrobot fit 13.3 s and 82.6 s (6.2×); single-threaded, 2.2 s and 2.1 s, 14.2 s
and 13.1 s. So :func:`torchdrcpi.fit` runs single-threaded on a CPU device unless told
otherwise, and restores the caller's setting afterwards.

More threads than the logical CPUs the process may run on (:func:`max_threads`) are refused before
any work: they can only slow a fit down, and a huge count (``threads=10**6``) makes the
OpenMP runtime allocate a stack per thread until the process aborts or segfaults.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

import torch

from torchdrcpi import _validate as v

__all__ = ["check_threads", "max_threads", "thread_policy"]


def max_threads() -> int:
    """The most threads a fit may ask for: the logical CPUs this process may run on.

    Returns
    -------
    int
        The CPUs of the process's affinity mask where the OS has one (Linux: ``taskset``,
        cgroups' cpusets), else ``os.cpu_count()`` (1 where it is unknown).
    """
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0)) or 1
    return os.cpu_count() or 1


def check_threads(threads: object) -> None:
    """Raise ``ValueError`` unless ``threads`` is None or an integer in ``[1, max_threads()]``.

    Parameters
    ----------
    threads : object
        The ``threads`` argument of :func:`torchdrcpi.fit`.

    Raises
    ------
    ValueError
        Not an integer, below 1, or more than the logical CPUs this process may use.
    """
    if threads is None:
        return
    threads = v.positive_int(threads, "threads", high=None)
    if threads > max_threads():
        raise ValueError(
            f"threads={threads!r} is more than the {max_threads()} logical CPUs this "
            f"process may use; use 1..{max_threads()} (or leave it out for 1)"
        )


@contextlib.contextmanager
def thread_policy(device: torch.device | str, threads: int | None = None) -> Iterator[int]:
    """Run the enclosed block with ``threads`` torch intra-op threads on a CPU device.

    Parameters
    ----------
    device : torch.device or str
        The device the work runs on; on a non-CPU device the thread count is left alone
        (the host thread only launches kernels).
    threads : int, optional
        Threads to use, from 1 to :func:`max_threads`; default 1.

    Yields
    ------
    int
        The thread count in effect inside the block.
    """
    check_threads(threads)
    before = torch.get_num_threads()
    if torch.device(device).type != "cpu":
        yield before
        return
    wanted = 1 if threads is None else int(threads)
    torch.set_num_threads(wanted)
    try:
        yield wanted
    finally:
        torch.set_num_threads(before)
