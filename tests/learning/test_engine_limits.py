"""The episode engine's cost does not grow with ``max_steps`` itself, and absurd sizes
are refused up front, naming the parameter."""

from __future__ import annotations

import time
import tracemalloc

import pytest
import torch

import torchdrcpi
from tests.walk import Walk
from torchdrcpi.episodes import simulate
from torchdrcpi.evaluation import evaluate_many
from torchdrcpi.policies import LookaheadPolicy, Policy


class _Right(Policy):
    """Always "right": on a walk of step 2 every episode ends at its first step."""

    def __init__(self, domain):
        self.domain = domain

    def __call__(self, states):
        return torch.ones(states.shape[0], dtype=torch.long, device=states.device)

    def save(self, path):  # not needed here
        raise NotImplementedError


def _ends_at_once():
    return Walk(step=2.0)


@pytest.mark.xdist_group("timing")  # times itself: kept apart from the other timed tests
def test_huge_max_steps_costs_nothing_when_episodes_end_at_once():
    d = _ends_at_once()
    start = time.perf_counter()
    e = torchdrcpi.evaluate(d, _Right(d), episodes=4, max_steps=10**12, seed=0)
    assert time.perf_counter() - start < 5.0
    assert e.mean_steps == 1.0 and e.success_rate == 1.0


def test_engine_memory_does_not_grow_with_max_steps():
    d = _ends_at_once()
    s = d.sample_initial(3, torch.Generator().manual_seed(0))
    tracemalloc.start()
    try:
        simulate(d, _Right(d), s, max_steps=10**6)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 * 2**20  # a table of 10**6 discounts alone was ~32 MB of Python floats


def test_lookahead_with_a_huge_horizon():
    d = _ends_at_once()
    planner = LookaheadPolicy(_Right(d), 10**12)
    out = planner(torch.zeros(2, 1, dtype=d.dtype))
    assert out.tolist() == [1, 1]


def test_stop_rule_with_a_huge_max_steps():
    d = _ends_at_once()
    g = torch.Generator().manual_seed(0)
    out = evaluate_many(d, [_Right(d)], 4, 10**12, [g], stop_when=lambda bounds: [])
    assert out[0] is not None and out[0].mean_steps == 1.0


def test_discounts_across_chunks_are_the_repeated_products():
    # a long episode: its return is Σ γ^t r_t with γ^t by repeated products, as before
    d = Walk(step=1e-9, gamma=0.999)

    class Left(_Right):
        def __call__(self, states):
            return torch.zeros(states.shape[0], dtype=torch.long, device=states.device)

    class Reward(Walk):
        def _transition(self, states, controls):
            x, _, term = super()._transition(states, controls)
            return x, torch.ones_like(x[:, 0]), term

    d = Reward(step=1e-9, gamma=0.999)
    n = 10_000
    e = simulate(d, Left(d), torch.zeros(1, 1, dtype=d.dtype), max_steps=n)
    want, g = torch.zeros((), dtype=d.dtype), 1.0
    powers = []
    for _ in range(n):
        powers.append(g)
        g *= 0.999
    table = torch.tensor(powers, dtype=d.dtype)
    for t in range(n):
        want = want + torch.ones((), dtype=d.dtype) * table[t]
    assert float(e.returns[0]) == float(want)


@pytest.mark.xdist_group("timing")  # times itself: kept apart from the other timed tests
@pytest.mark.parametrize("call", ["evaluate", "evaluate_many"])
def test_absurd_episode_counts_are_refused_up_front(call):
    d = _ends_at_once()
    start = time.perf_counter()
    with pytest.raises(ValueError, match="episodes"):
        if call == "evaluate":
            torchdrcpi.evaluate(d, _Right(d), episodes=10**12, max_steps=10)
        else:
            evaluate_many(d, [_Right(d)] * 2, 10**12, 10, [None, None])
    assert time.perf_counter() - start < 2.0


def test_planner_batches_that_cannot_fit_are_refused():
    from unittest import mock

    d = _ends_at_once()
    planner = LookaheadPolicy(_Right(d), 10)
    # 2**22 states of 2 actions each, as if only 1 MiB were free
    with mock.patch("torchdrcpi._limits.available_memory", return_value=2**20):
        with pytest.raises(ValueError, match=r"planner.s rollouts.*states"):
            planner.action_values(torch.zeros(2**22, 1, dtype=d.dtype))
