"""Shared fixtures: a guard that no work ran, the pendulum and its policies, a tiny fit.

The session fixtures are built once and must not be changed by a test (domains and policies
are not mutated by the library). ``pytest -m "not slow"`` is the fast suite for iterating
(see the README).
"""

from __future__ import annotations

import signal
import sys

import pytest

# A suite started in the background of a non-interactive shell (`pytest &`) inherits SIGINT
# ignored, and Python then keeps it ignored; the Ctrl-C tests need Python's own handler,
# here and in the processes they start (a handled signal is reset to the default on exec).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# helper modules whose asserts should explain a failure as a test's do
pytest.register_assert_rewrite("tests.learning.batched_runs", "tests.learning.fit_checks")

from tests.sizes import TINY  # noqa: E402


class WorkRan(BaseException):
    """Raised by :func:`no_work` guards: not an Exception, so no handler swallows it."""


@pytest.fixture(autouse=True)
def no_open_figures():
    """Each test starts and ends with no pyplot figure open, so a test that checks the
    library closed its figures sees only its own."""
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")
    yield
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")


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


@pytest.fixture(scope="session")
def pend():
    """The pendulum with its default parameters."""
    from torchdrcpi import domains

    return domains.make("pendulum")


@pytest.fixture(scope="session")
def grid_policy(pend):
    """The pendulum's π0 of seed 0."""
    from torchdrcpi.policies import RandomGridPolicy

    return RandomGridPolicy(pend, 0)


@pytest.fixture(scope="session")
def pend_policy(pend):
    """An SVM policy of the pendulum (:func:`tests.policies.fitted.band_policy`)."""
    from tests.policies.fitted import band_policy

    return band_policy(pend)


@pytest.fixture
def saved_grid(grid_policy, tmp_path):
    """:func:`grid_policy` saved to ``tmp_path / "grid.pt"``."""
    path = tmp_path / "grid.pt"
    grid_policy.save(path)
    return path


@pytest.fixture(scope="session")
def tiny_result():
    """A :data:`tests.sizes.TINY` fit of the pendulum, seed 0."""
    import torchdrcpi

    return torchdrcpi.fit("pendulum", seed=0, **TINY)


@pytest.fixture
def tiny_params():
    """A fresh copy of :data:`tests.sizes.TINY` (a test may change its copy)."""
    return dict(TINY)
