"""Shared test data: small classification problems and a guard that no work ran.

The problems are seeded and deterministic: a test that imports one gets the same points on
every run. ``pytest -m "not slow"`` is the fast suite for iterating (see the README).
"""

from __future__ import annotations

import pytest


class WorkRan(BaseException):
    """Raised by :func:`no_work` guards: not an Exception, so no handler swallows it."""


@pytest.fixture
def no_work(monkeypatch):
    """Make simulating episodes or iterating an SVM solver fail the test.

    For "refused before any work" assertions: the library must check its arguments before
    it simulates a step or runs a solver iteration.
    """
    from torchdrcpi import evaluation, rollouts
    from torchdrcpi.svm import _torch, solver

    def guard(what):
        def refuse(*args, **kwargs):
            raise WorkRan(f"{what} ran before the arguments were refused")

        return refuse

    monkeypatch.setattr(evaluation, "simulate", guard("an episode simulation"))
    monkeypatch.setattr(rollouts, "simulate", guard("a rollout simulation"))
    monkeypatch.setattr(solver, "_solve_numpy", guard("the NumPy SVM solver"))
    monkeypatch.setattr(_torch, "solve", guard("the torch SVM solver"))
