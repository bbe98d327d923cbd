"""Shared test data: small classification problems and a guard that no work ran.

The problems are seeded and deterministic: a test that imports one gets the same points on
every run. ``pytest -m "not slow"`` is the fast suite for iterating (see the README).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch


def problem_np(n: int, d: int = 2, seed: int = 0, noise: float = 0.3):
    """``n`` points uniform in [−1, 1]^d (NumPy's generator), labels by a curved rule + noise."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    f = np.sin(3 * X[:, 0]) + X[:, 1] ** 2 - 0.3
    y = np.where(f + noise * rng.normal(size=n) > 0, 1.0, -1.0)
    return torch.as_tensor(X), torch.as_tensor(y)


def problem_torch(n: int, d: int = 2, seed: int = 0, rule: str = "curved"):
    """``n`` points uniform in [−1, 1]^d (a torch generator), labels by a rule + 0.3 noise.

    ``rule="curved"``: sin(3 x_0) + x_{d−1}² − 0.3 > 0; ``rule="linear"``: x_0 > 0.
    """
    g = torch.Generator().manual_seed(seed)
    X = torch.rand(n, d, generator=g, dtype=torch.float64) * 2 - 1
    f = torch.sin(3 * X[:, 0]) + X[:, -1] ** 2 - 0.3 if rule == "curved" else X[:, 0]
    noisy = f + 0.3 * torch.randn(n, generator=g, dtype=torch.float64)
    return X, torch.where(noisy > 0, 1.0, -1.0).double()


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
