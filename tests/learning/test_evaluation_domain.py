"""``evaluate`` refuses a policy fitted on another domain than the one it is given."""

from __future__ import annotations

import pytest
import torch

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.evaluation import evaluate_many
from torchdrcpi.policies import LookaheadPolicy, RandomGridPolicy


def _grid(domain):
    return RandomGridPolicy(domain, seed=0, resolution=3)


def test_a_policy_of_another_domain_is_refused():
    pendulum_policy = _grid(domains.make("pendulum"))
    with pytest.raises(ValueError, match=r"policy.*'pendulum'.*'mountain_car'"):
        torchdrcpi.evaluate(domains.make("mountain_car"), pendulum_policy, episodes=2)


def test_a_planner_of_another_domain_is_refused():
    planner = LookaheadPolicy(_grid(domains.make("pendulum")), 5)
    with pytest.raises(ValueError, match="policies\\[1\\]"):
        evaluate_many(
            domains.make("mountain_car"),
            [_grid(domains.make("mountain_car")), planner],
            2,
            10,
            [None, None],
        )


def test_the_same_domain_with_other_parameters_is_accepted():
    # e.g. a robustness check: the policy's domain without its noise, or other physics
    policy = _grid(domains.make("mountain_car"))
    e = torchdrcpi.evaluate(
        domains.make("mountain_car", noise_std=0.0), policy, episodes=2, max_steps=5, seed=0
    )
    assert e.episodes == 2


def test_a_plain_callable_is_not_checked():
    d = domains.make("mountain_car")
    e = torchdrcpi.evaluate(d, lambda s: torch.zeros(len(s), dtype=torch.long), 2, 5, seed=0)
    assert e.episodes == 2
