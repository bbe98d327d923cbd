"""Mountain car with a continuous force, as gymnasium's ``MountainCarContinuous-v0``.

State ``(x, ẋ)``. The controls are a few forces spread evenly over ``[-action_max,
action_max]`` inside gymnasium's range ``[-1, 1]`` (``levels`` of them; by default 2:
``-0.5, +0.5``), plus Gaussian noise (none by default). With the noise off a step is
gymnasium's ``Continuous_MountainCarEnv.step``::

    f  = clip(u, −1, 1)
    ẋ' = clip(ẋ + f·power − 0.0025 cos 3x, −v_max, v_max)
    x' = clip(x + ẋ', x_min, x_max);   ẋ' = 0 if x' = x_min and ẋ' < 0
    r  = 100·[x' >= goal and ẋ' >= goal_velocity] − 0.1 u²

and reaching the goal ends the episode (gymnasium truncates it at 999 steps).
gymnasium computes in float32 from its second step on (it stores its state as float32),
this domain in its own dtype: steps agree to float32's round-off.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains.base import Domain, check_common_params, check_positive
from torchdrcpi.domains.mountain_car import car_step, check_track
from torchdrcpi.domains.pendulum_swingup import check_levels, even_levels

__all__ = ["MountainCarContinuous", "MountainCarContinuousParams"]


@dataclass(frozen=True)
class MountainCarContinuousParams:
    """Parameters of the continuous mountain car; defaults are gymnasium's.

    Attributes
    ----------
    power, gravity : float
        Coefficients of the force and of the slope term (0.0015, 0.0025).
    x_min, x_max : float
        Position clip (-1.2, 0.6).
    v_max : float
        Velocity clip ``[-v_max, v_max]`` (0.07): the probe box in ẋ.
    goal, goal_velocity : float
        Reaching ``x >= goal`` (0.45) with ``ẋ >= goal_velocity`` (0) is the goal; the
        probe box in x is ``[x_min, goal]``.
    max_action : float
        Forces are clipped to ``[-max_action, max_action]`` (1); the penalty is on the
        force asked for, as gymnasium's.
    levels : int
        Number of discrete forces, spread evenly over ``[-action_max, action_max]``
        (see :func:`~torchdrcpi.domains.pendulum_swingup.even_levels`) **[choice]**.
    action_max : float
        The largest force of the discrete set (at most ``max_action``) **[choice]**: the
        penalty ``0.1 u²`` per step makes a weak force that needs more steps pay less
        than a full one (measured in docs/gymnasium.md).
    noise_std : float
        Standard deviation of the Gaussian noise on the force; 0 as in gymnasium.
    gamma : float
        Discount factor.
    initial_low, initial_high : float
        D: x ~ U[initial_low, initial_high], ẋ = 0 (as gymnasium's reset).
    """

    power: float = 0.0015
    gravity: float = 0.0025
    x_min: float = -1.2
    x_max: float = 0.6
    v_max: float = 0.07
    goal: float = 0.45
    goal_velocity: float = 0.0
    max_action: float = 1.0
    levels: int = 2
    action_max: float = 0.5
    noise_std: float = 0.0
    gamma: float = 0.99
    initial_low: float = -0.6
    initial_high: float = -0.4

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(self, "power", "v_max", "max_action", "action_max")
        check_levels(self, self.levels)
        if not self.action_max <= self.max_action:
            raise ValueError(
                f"action_max must be in (0, max_action = {self.max_action!r}] (larger forces "
                f"are clipped), got {self.action_max!r}"
            )
        check_track(self)


class MountainCarContinuous(Domain):
    """Batched continuous mountain car; see :class:`MountainCarContinuousParams` and the
    module docstring."""

    name = "mountain_car_continuous"
    state_names = ("x", "x_dot")
    termination_is_success = True  # terminating = reaching the goal
    traceable = True  # _transition has no value-dependent branch
    params_class = MountainCarContinuousParams
    # reward_range stays None: the penalty on a noisy force has no bound

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        forces = even_levels(p.action_max, p.levels)
        self.actions = self.tensor(forces)
        self.action_names = tuple(f"{f:+g}" if f else "0" for f in forces)
        self.state_low = self.tensor([p.x_min, -p.v_max])
        self.state_high = self.tensor([p.goal, p.v_max])
        self.initial_low = self.tensor([p.initial_low, 0.0])
        self.initial_high = self.tensor([p.initial_high, 0.0])

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        p = self.params
        force = controls.clamp(-p.max_action, p.max_action)
        x, v = car_step(states[:, 0], states[:, 1], force * p.power, p)
        at_goal = (x >= p.goal) & (v >= p.goal_velocity)
        rewards = 100.0 * at_goal.to(self.dtype) - 0.1 * controls.square()
        return torch.stack((x, v), dim=1), rewards, at_goal
