"""Pendulum swing-up, as gymnasium's ``Pendulum-v1`` (``PendulumEnv``).

State ``(θ, θ̇)``: angle from the upright, normalised to ``[-π, π)``, and its velocity.
The controls are a few torques spread evenly over gymnasium's range ``[-max_torque,
max_torque]`` (``levels`` of them; 3 by default: ``-2, 0, +2``), plus Gaussian noise
(none by default). With the noise off a step is exactly gymnasium's ``PendulumEnv.step``::

    u     = clip(u, −max_torque, max_torque)
    r     = −(θ² + 0.1 θ̇² + 0.001 u²)                      (θ normalised to [−π, π))
    θ̇'    = clip(θ̇ + (3g/(2l) sin θ + 3/(m l²) u) dt, −max_speed, max_speed)
    θ'    = θ + θ̇' dt                                       (then normalised to [−π, π))

gymnasium keeps θ unnormalised in its state; its observation ``(cos θ, sin θ, θ̇)`` and
its cost only see θ modulo 2π, as the normalised angle here. The episode never
terminates (gymnasium truncates it at 200 steps): every episode is a "success" and
policies are told apart by their return.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi import _validate
from torchdrcpi.domains.base import Domain, check_common_params, check_positive

__all__ = ["PendulumSwingUp", "PendulumSwingUpParams", "even_levels"]


def even_levels(magnitude: float, levels: int) -> list[float]:
    """``levels`` values spread evenly over ``[-magnitude, magnitude]``, both ends included.

    Parameters
    ----------
    magnitude : float
        The largest magnitude.
    levels : int
        How many (at least 2); an odd number includes 0.

    Returns
    -------
    list of float
        Increasing; exactly ``-magnitude``, ``0`` (odd ``levels``) and ``magnitude``.
    """
    half = (levels - 1) / 2
    return [magnitude * (k - half) / half for k in range(levels)]


def check_levels(params: object, levels: int) -> None:
    """Raise ``ValueError`` unless ``levels`` is an integer in ``[2, 21]``."""
    _validate.integer(levels, f"{type(params).__name__}.levels", low=2, high=21)


@dataclass(frozen=True)
class PendulumSwingUpParams:
    """Parameters of the pendulum swing-up; defaults are gymnasium's ``Pendulum-v1``.

    Attributes
    ----------
    g, m, l : float
        Gravity (gymnasium's default 10), mass (kg) and length (m) of the rod.
    dt : float
        Control step (s).
    max_speed : float
        θ̇ is clipped to ``[-max_speed, max_speed]`` (8 rad/s): also the probe box in θ̇,
        which therefore holds every state the dynamics can reach. The probe box in θ is
        the whole circle ``[-π, π]``.
    max_torque : float
        Torques are clipped to ``[-max_torque, max_torque]`` (2).
    levels : int
        Number of discrete torques, spread evenly over ``[-action_max, action_max]``
        (see :func:`even_levels`): 3 gives ``-2, 0, +2`` **[choice]**.
    action_max : float
        The largest torque of the discrete set (at most ``max_torque``; default 2).
    noise_std : float
        Standard deviation of the Gaussian noise on the torque; 0 as in gymnasium.
    gamma : float
        Discount factor.
    initial_theta, initial_theta_dot : float
        D: θ ~ U[-initial_theta, initial_theta], θ̇ ~ U[-initial_theta_dot,
        initial_theta_dot] (gymnasium's reset: π and 1).
    """

    g: float = 10.0
    m: float = 1.0
    l: float = 1.0
    dt: float = 0.05
    max_speed: float = 8.0
    max_torque: float = 2.0
    levels: int = 3
    action_max: float = 2.0
    noise_std: float = 0.0
    gamma: float = 0.99
    initial_theta: float = math.pi
    initial_theta_dot: float = 1.0

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(self, "m", "l", "max_speed", "max_torque", "action_max")
        check_levels(self, self.levels)
        if not self.action_max <= self.max_torque:
            raise ValueError(
                f"action_max must be in (0, max_torque = {self.max_torque!r}] (larger torques "
                f"are clipped), got {self.action_max!r}"
            )
        if not 0.0 <= self.initial_theta <= math.pi:
            raise ValueError(f"initial_theta must be in [0, π], got {self.initial_theta!r}")
        if not 0.0 <= self.initial_theta_dot <= self.max_speed:
            raise ValueError(
                f"initial_theta_dot must be in [0, max_speed = {self.max_speed!r}], got "
                f"{self.initial_theta_dot!r}"
            )


def angle_normalize(theta: Tensor) -> Tensor:
    """θ modulo 2π in ``[-π, π)``, as gymnasium's ``angle_normalize``."""
    return torch.remainder(theta + math.pi, 2 * math.pi) - math.pi


class PendulumSwingUp(Domain):
    """Batched pendulum swing-up; see :class:`PendulumSwingUpParams` and the module docstring."""

    name = "pendulum_swingup"
    state_names = ("theta", "theta_dot")
    termination_is_success = False  # it never terminates: every episode lasts the limit
    traceable = True  # _transition has no value-dependent branch
    params_class = PendulumSwingUpParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        torques = even_levels(p.action_max, p.levels)
        self.actions = self.tensor(torques)
        self.action_names = tuple(f"{t:+g} N·m" if t else "0 N·m" for t in torques)
        self.state_low = self.tensor([-math.pi, -p.max_speed])
        self.state_high = self.tensor([math.pi, p.max_speed])
        self.initial_low = self.tensor([-p.initial_theta, -p.initial_theta_dot])
        self.initial_high = self.tensor([p.initial_theta, p.initial_theta_dot])

    @property
    def reward_range(self) -> tuple[float, float]:  # type: ignore[override]
        """``(r_min, 0)``: the cost is at most ``π² + 0.1 max_speed² + 0.001 max_torque²``
        from any state of the box."""
        p = self.params
        return (-(math.pi**2 + 0.1 * p.max_speed**2 + 0.001 * p.max_torque**2), 0.0)

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        p = self.params
        th, thdot = states[:, 0], states[:, 1]
        u = controls.clamp(-p.max_torque, p.max_torque)
        # gymnasium's operation order, so that noise-free steps agree to round-off
        costs = angle_normalize(th).square() + 0.1 * thdot.square() + 0.001 * u.square()
        acc = 3 * p.g / (2 * p.l) * torch.sin(th) + 3.0 / (p.m * p.l**2) * u
        thdot = (thdot + acc * p.dt).clamp_(-p.max_speed, p.max_speed)
        th = angle_normalize(th + thdot * p.dt)
        never = torch.zeros_like(th, dtype=torch.bool)
        return torch.stack((th, thdot), dim=1), -costs, never
