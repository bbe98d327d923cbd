"""Domains refuse a zero-width state box and parameters outside their meaning."""

from __future__ import annotations

import pytest

from tests.walk import Walk
from torchdrcpi import domains


def test_a_zero_width_state_box_is_refused_when_the_domain_is_built():
    class Flat(Walk):
        name = "flat"

        def __init__(self, **kw):
            super().__init__(**kw)
            self.state_high = self.tensor([-1.0])

    with pytest.raises(ValueError, match=r"'flat'.*state_high > state_low.*x has low -1.0"):
        Flat()

    class FlatChild(Flat):  # a subclass without its own __init__ is checked too
        pass

    with pytest.raises(ValueError, match="state_high > state_low"):
        FlatChild()
    Walk()  # a proper box (and a zero-width initial box) is fine


@pytest.mark.parametrize(
    "name, params, message",
    [
        ("acrobot", {"torque": 0.0}, r"torque must be > 0, got 0.0"),
        ("acrobot", {"torque": -1.0}, r"torque must be > 0, got -1.0"),
        ("acrobot", {"initial_range": 10.0}, r"initial_range must be in \[0, min\(π"),
        ("pendulum", {"theta_max": 4.0}, r"theta_max must be in \(0, π\)"),
        ("pendulum", {"theta_dot_max": 0.1}, r"min\(theta_max, theta_dot_max\) = 0.1\)"),
        ("mountain_car", {"goal": 0.7}, r"goal=0.7, x_max=0.6"),
    ],
)
def test_domain_parameters_outside_their_meaning_are_refused(name, params, message):
    with pytest.raises(ValueError, match=message):
        domains.make(name, **params)
