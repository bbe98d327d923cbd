"""Figure functions check their arguments before any work, naming the parameter; a 1-D
domain gets its policy map without a ``dims`` argument."""

from __future__ import annotations

import time

import pytest
import torch

pytest.importorskip("matplotlib")

import torchdrcpi
from tests.walk import Walk
from torchdrcpi import domains
from torchdrcpi.plotting import (
    plot_iterations,
    plot_trajectory,
    policy_map,
    simulate_trajectories,
)


def _left(states):
    return torch.zeros(states.shape[0], dtype=torch.long)


BAD = [
    ({"episodes": 0}, "episodes"),
    ({"episodes": -2}, "episodes"),
    ({"episodes": 1.5}, "episodes"),
    ({"max_steps": -1}, "max_steps"),
    ({"max_steps": 2.5}, "max_steps"),
    ({"seed": -1}, "seed"),
    ({"seed": "0"}, "seed"),
    ({"noise": "False"}, "noise"),
    ({"noise": 0.5}, "noise"),
]


@pytest.mark.parametrize(("kwargs", "name"), BAD)
def test_plot_trajectory_refuses_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        plot_trajectory(_left, domains.make("mountain_car"), **kwargs)


@pytest.mark.parametrize(("kwargs", "name"), BAD)
def test_simulate_trajectories_refuses_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        simulate_trajectories(_left, domains.make("mountain_car"), **kwargs)


@pytest.mark.xdist_group("timing")  # times itself: kept apart from the other timed tests
def test_absurd_resolutions_are_refused_up_front():
    d = domains.make("mountain_car")
    start = time.perf_counter()
    with pytest.raises(ValueError, match="resolution"):
        policy_map(_left, d, resolution=10**6)
    with pytest.raises(ValueError, match="resolution"):
        plot_iterations([], _left, d, resolution=10**6)
    assert time.perf_counter() - start < 2.0


def test_a_1d_domain_gets_its_policy_map_by_default():
    d = Walk()
    fig = plot_iterations([], _left, d)
    assert fig.axes
    ax = policy_map(_left, d)
    assert ax.get_xlabel() == "x"
    with pytest.raises(ValueError, match="dims"):
        policy_map(_left, d, dims=(0, 1))  # given by the user: still refused


@pytest.mark.slow
def test_fit_result_plot_on_the_docs_walk_domain():
    result = torchdrcpi.fit(
        Walk(step=0.2), algorithm="rcpi", K=5, U=30, H=20, evaluation_steps=50, progress=False
    )
    fig = result.plot()
    assert fig.axes
