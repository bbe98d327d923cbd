"""Mountain car (Moore 1990, Sutton & Barto), discrete-time.

State ``(x, ẋ)``. Controls -1, 0, +1 plus Gaussian noise. With the noise off the
update is exactly gymnasium's ``MountainCarEnv.step``::

    ẋ' = clip(ẋ + (force·u − gravity·cos 3x), −v_max, v_max)
    x'  = clip(x + ẋ', x_min, x_max);   ẋ' = 0 if x' = x_min and ẋ' < 0

Reaching ``x' >= goal`` ends the episode with reward 1; every other step gives 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains.base import Domain, check_common_params, check_positive

__all__ = ["MountainCar", "MountainCarParams"]


def check_track(params) -> None:
    """Check a mountain car's track: ``x_min < goal <= x_max`` and the start interval
    ``x_min <= initial_low <= initial_high <= goal``; raise ``ValueError`` otherwise."""
    p = params
    if not p.x_min < p.goal <= p.x_max:
        raise ValueError(
            f"need x_min < goal <= x_max, got x_min={p.x_min!r}, goal={p.goal!r}, x_max={p.x_max!r}"
        )
    if not p.x_min <= p.initial_low <= p.initial_high <= p.goal:
        raise ValueError(
            "need x_min <= initial_low <= initial_high <= goal, got "
            f"x_min={p.x_min!r}, initial_low={p.initial_low!r}, "
            f"initial_high={p.initial_high!r}, goal={p.goal!r}"
        )


def car_step(x: Tensor, v: Tensor, push: Tensor, params) -> tuple[Tensor, Tensor]:
    """One step of the car under the acceleration ``push`` (the control times its
    coefficient): the velocity and position updates with their clips and the inelastic
    left wall, shared by the discrete and the continuous mountain car.

    Parameters
    ----------
    x, v : Tensor
        Positions and velocities, shape ``(n,)``.
    push : Tensor
        Acceleration from the control, shape ``(n,)``.
    params : MountainCarParams or MountainCarContinuousParams
        Gives ``gravity``, ``v_max``, ``x_min`` and ``x_max``.

    Returns
    -------
    (Tensor, Tensor)
        The next positions and velocities.
    """
    p = params
    # same operation order as gymnasium, so noise-free steps agree to the last bits;
    # in-place ops on the fresh temporaries save allocations
    v = (v + (push - torch.cos(3.0 * x) * p.gravity)).clamp_(-p.v_max, p.v_max)
    x = (x + v).clamp_(p.x_min, p.x_max)
    v.masked_fill_((x == p.x_min) & (v < 0.0), 0.0)  # inelastic left wall
    return x, v


@dataclass(frozen=True)
class MountainCarParams:
    """Parameters of mountain car; defaults are the paper's (and gymnasium's).

    Attributes
    ----------
    force, gravity : float
        Coefficients of the control and of the slope term.
    x_min, x_max : float
        Position clip. ``x_max = 0.6`` as in gymnasium; since ``goal < x_max`` ends the
        episode first, it only affects the reported terminal position.
    v_max : float
        Velocity clip ``[-v_max, v_max]``.
    goal : float
        Reaching ``x >= goal`` is the goal; the probe box is ``[x_min, goal]``.
    noise_std : float
        Standard deviation of the Gaussian noise on the control (paper: √0.2).
    gamma : float
        Discount factor.
    initial_low, initial_high : float
        D: x ~ U[initial_low, initial_high], ẋ = 0 (as gymnasium's reset).
    """

    force: float = 0.001
    gravity: float = 0.0025
    x_min: float = -1.2
    x_max: float = 0.6
    v_max: float = 0.07
    goal: float = 0.5
    noise_std: float = math.sqrt(0.2)
    gamma: float = 0.99
    initial_low: float = -0.6
    initial_high: float = -0.4

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(self, "force", "v_max")
        check_track(self)


class MountainCar(Domain):
    """Batched mountain car; see :class:`MountainCarParams` and the module docstring."""

    name = "mountain_car"
    state_names = ("x", "x_dot")
    action_names = ("left", "none", "right")
    termination_is_success = True  # terminating = reaching the goal
    traceable = True  # _transition has no value-dependent branch
    reward_range = (0.0, 1.0)  # 1 on reaching the goal
    params_class = MountainCarParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        self.actions = self.tensor([-1.0, 0.0, 1.0])
        self.state_low = self.tensor([p.x_min, -p.v_max])
        self.state_high = self.tensor([p.goal, p.v_max])
        self.initial_low = self.tensor([p.initial_low, 0.0])
        self.initial_high = self.tensor([p.initial_high, 0.0])

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        p = self.params
        x, v = car_step(states[:, 0], states[:, 1], controls * p.force, p)
        at_goal = x >= p.goal
        return torch.stack((x, v), dim=1), at_goal.to(self.dtype), at_goal
