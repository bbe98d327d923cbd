"""Thread counts are bounded by the CPUs this process may run on, and refused before training."""

from __future__ import annotations

import os

import pytest
import torch

import torchdrcpi
from tests.sizes import TINY
from torchdrcpi.threads import max_threads, thread_policy


def test_more_threads_than_cpus_are_refused_before_training(no_work):
    for threads in (10**6, max_threads() + 1):
        with pytest.raises(ValueError, match=rf"threads={threads}.*logical CPUs"):
            torchdrcpi.fit("pendulum", threads=threads, **TINY)
    with pytest.raises(ValueError, match="logical CPUs"), thread_policy("cpu", 10**6):
        pass


def test_thread_counts_up_to_the_cpus_still_run():
    with thread_policy("cpu", max_threads()) as n:
        assert n == max_threads() == torch.get_num_threads()


def test_threads_are_bounded_by_the_cpus_this_process_may_run_on(monkeypatch):
    from torchdrcpi import threads

    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no affinity masks here")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert threads.max_threads() == 1
    with pytest.raises(ValueError, match="threads=2 is more than the 1 logical CPUs this process"):
        threads.check_threads(2)
    threads.check_threads(1)
