"""A custom domain's step outputs and a policy's later outputs are checked: a wrong
shape or dtype is refused with a message naming the domain and the output, instead of
being broadcast or failing inside torch."""

from __future__ import annotations

import pytest
import torch

import torchdrcpi
from tests.walk import Walk
from torchdrcpi.episodes import simulate, visited_states


def _broken(kind):
    class Broken(Walk):
        def _transition(self, states, controls):
            x, r, term = super()._transition(states, controls)
            if kind == "summed reward":
                r = r.sum()
            elif kind == "short terminated":
                term = term[:1]
            elif kind == "float terminated":
                term = term.to(self.dtype)
            elif kind == "wide states":
                x = torch.cat([x, x], dim=1)
            elif kind == "flat states":
                x = x[:, 0]
            elif kind == "float32 states":
                x = x.float()
            elif kind == "list reward":
                r = r.tolist()
            elif kind == "complex reward":
                r = r.to(torch.complex128)
            return x, r, term

    return Broken(step=0.01, dtype=torch.float64)


KINDS = {
    "summed reward": "reward",
    "short terminated": "terminated",
    "float terminated": "terminated",
    "wide states": "states",
    "flat states": "states",
    "float32 states": "states",
    "list reward": "reward",
    "complex reward": "reward",
}


def _left(states):
    return torch.zeros(states.shape[0], dtype=torch.long)


@pytest.mark.parametrize("kind", list(KINDS))
def test_evaluate_refuses_a_mis_shaped_step(kind):
    d = _broken(kind)
    with pytest.raises(ValueError, match=rf"domain 'walk'.*{KINDS[kind]}"):
        torchdrcpi.evaluate(d, _left, episodes=3, max_steps=20, seed=0)


@pytest.mark.parametrize("kind", ["summed reward", "short terminated", "wide states"])
def test_forced_first_actions_are_checked_too(kind):
    d = _broken(kind)
    s = torch.zeros(4, 1, dtype=d.dtype)
    first = torch.tensor([0, 1, 0, 1])
    with pytest.raises(ValueError, match=KINDS[kind]):
        simulate(d, _left, s, first_actions=first, max_steps=10)


@pytest.mark.parametrize("kind", ["short terminated", "wide states", "float terminated"])
def test_visited_states_refuses_a_mis_shaped_step(kind):
    d = _broken(kind)
    with pytest.raises(ValueError, match=KINDS[kind]):
        visited_states(d, _left, 5, episodes=3, max_steps=20, generator=torch.Generator())


class _TurnsBad:
    """Valid actions at its first call, then ``bad`` ones."""

    def __init__(self, bad):
        self.bad, self.calls = bad, 0

    def __call__(self, states):
        self.calls += 1
        n = states.shape[0]
        a = torch.zeros(n, dtype=torch.long)
        if self.calls == 1:
            return a
        return {
            "out of range": a + 7,
            "negative": a - 1,
            "float": a.double(),
            "short": a[:1],
            "2-D": a[:, None],
            "list": a.tolist(),
        }[self.bad]


@pytest.mark.parametrize("bad", ["out of range", "negative", "float", "short", "2-D", "list"])
def test_a_policy_that_turns_bad_later_is_refused(bad):
    d = Walk(step=0.01, dtype=torch.float64)
    with pytest.raises((ValueError, TypeError), match="the policy returned invalid actions"):
        torchdrcpi.evaluate(d, _TurnsBad(bad), episodes=3, max_steps=50, seed=0)


@pytest.mark.parametrize("bad", ["out of range", "short"])
def test_a_planner_base_that_turns_bad_later_is_refused(bad):
    d = Walk(step=0.01, dtype=torch.float64)
    s = torch.zeros(2, 1, dtype=d.dtype)
    first = torch.tensor([0, 1])
    with pytest.raises((ValueError, TypeError), match="invalid actions"):
        simulate(d, _TurnsBad(bad), s, first_actions=first, first_action_steps=2, max_steps=9)
