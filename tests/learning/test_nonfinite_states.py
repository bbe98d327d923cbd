"""A state that turns NaN or infinite during an episode is an error, not a success."""

from __future__ import annotations

import math

import pytest
import torch

import torchdrcpi
from tests.sizes import TINY
from tests.walk import Walk
from torchdrcpi.episodes import simulate


def test_an_overflowing_time_step_is_an_error_not_a_success():
    # refused before any work now (every float parameter is bounded); a state that turns
    # NaN or infinite during a run is still an error (the NaN walk below)
    with pytest.raises(ValueError, match=r"dt must be a finite number in \[-1e\+06, 1e\+06\]"):
        torchdrcpi.fit("pendulum", domain_params={"dt": 1e300}, **TINY)


class _NaNWalk(Walk):
    """The walk, except that its transition returns NaN once x passes 0.4."""

    name = "nan_walk"

    def _transition(self, states, controls):
        x, r, term = super()._transition(states, controls)
        return torch.where(x > 0.4, math.nan, x), r, term


def _right(states):
    return torch.ones(states.shape[0], dtype=torch.long)


@pytest.mark.parametrize("max_steps", [3, 10, 200])
def test_a_custom_domain_returning_nan_is_reported(max_steps):
    dom = _NaNWalk()
    states = torch.zeros(4, 1, dtype=torch.float64)
    # Step 2 reaches x = 0.5 -> NaN; the check runs every few steps and at the end.
    with pytest.raises(ValueError, match=r"'nan_walk'.*\(state: x\)"):
        simulate(dom, _right, states, max_steps=max_steps)


def test_finite_episodes_are_untouched_by_the_check():
    dom = Walk()
    ep = simulate(dom, _right, torch.zeros(3, 1, dtype=torch.float64), max_steps=200)
    # x: 0 -> 0.25 -> 0.5 -> 0.75 -> 1.0 terminates at the 4th step with reward 1
    assert ep.lengths.tolist() == [4, 4, 4] and bool(ep.terminated.all())
    assert torch.allclose(ep.returns, torch.full((3,), 0.9**3, dtype=torch.float64))
