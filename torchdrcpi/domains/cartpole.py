"""Cart-pole (Barto, Sutton & Anderson 1983), as gymnasium's ``CartPole-v1``.

State ``(x, ẋ, θ, θ̇)``: cart position, its velocity, pole angle from the upright and its
velocity. Two actions push the cart with ``-force`` or ``+force`` (plus Gaussian noise,
none by default). With the noise off a step is exactly gymnasium's ``CartPoleEnv.step``
(Florian 2007's corrected equations, explicit Euler over ``tau``)::

    temp = (F + m_p l θ̇² sin θ) / (m_c + m_p)
    θ̈   = (g sin θ − cos θ · temp) / (l (4/3 − m_p cos² θ / (m_c + m_p)))
    ẍ   = temp − m_p l θ̈ cos θ / (m_c + m_p)
    x' = x + τ ẋ,  ẋ' = ẋ + τ ẍ,  θ' = θ + τ θ̇,  θ̇' = θ̇ + τ θ̈          ("euler")

(``"semi-implicit"`` updates the velocities first and the positions with the new ones, as
gymnasium's other ``kinematics_integrator``.) Every step gives reward 1, the failing one
too, as in gymnasium; ``|x'| > x_max`` or ``|θ'| > theta_max`` ends the episode, a failure:
success is balancing for the whole horizon (``CartPole-v1``: 500 steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains.base import Domain, check_common_params, check_positive

__all__ = ["KINEMATICS", "CartPole", "CartPoleParams"]

#: gymnasium's two ``kinematics_integrator`` settings.
KINEMATICS = ("euler", "semi-implicit")


@dataclass(frozen=True)
class CartPoleParams:
    """Parameters of the cart-pole; defaults are gymnasium's ``CartPole-v1``.

    Attributes
    ----------
    gravity, masscart, masspole : float
        Gravity (m/s²), cart and pole masses (kg).
    length : float
        Half the pole's length (m), gymnasium's ``length``.
    force : float
        Magnitude of the push (N); actions are ``-force, +force``.
    tau : float
        Control step (s).
    kinematics : str
        ``"euler"`` (gymnasium's default) or ``"semi-implicit"``, see :data:`KINEMATICS`.
    x_max : float
        ``|x| > x_max`` ends the episode (2.4 m); also the probe box in ``x``.
    theta_max : float
        ``|θ| > theta_max`` ends the episode (12° in radians); also the probe box in θ.
    x_dot_max, theta_dot_max : float
        Probe box in the velocities, which the dynamics do not bound **[choice]**:
        ``[-x_dot_max, x_dot_max] × [-theta_dot_max, theta_dot_max]``. Measured (noise
        off; a grid of 8,925 states, ``x`` and θ inside the failure box, ``|ẋ| <= 4``,
        ``|θ̇| <= 5`` in steps of 0.5; a state counts as recoverable if one of 150 linear
        state-feedback bang-bang controllers balances it for 500 steps): no state with
        ``|θ̇| > 3`` rad/s was recovered, so ``theta_dot_max = 3`` holds them all; in ``ẋ``
        recoverable states reach the grid's edge (4 m/s, moving towards the track's
        centre), and ``x_dot_max = 2.5`` is narrower than that, trading those rare states
        for denser probes where balancing happens.
    noise_std : float
        Standard deviation of the Gaussian noise on the push (N); 0 as in gymnasium.
    gamma : float
        Discount factor.
    initial_range : float
        D: all four ~ U[-initial_range, initial_range] (gymnasium's reset: 0.05).
    """

    gravity: float = 9.8
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 0.5
    force: float = 10.0
    tau: float = 0.02
    kinematics: str = "euler"
    x_max: float = 2.4
    theta_max: float = 12 * 2 * math.pi / 360
    x_dot_max: float = 2.5
    theta_dot_max: float = 3.0
    noise_std: float = 0.0
    gamma: float = 0.99
    initial_range: float = 0.05

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(
            self,
            "masscart",
            "masspole",
            "length",
            "force",
            "tau",
            "x_max",
            "theta_max",
            "x_dot_max",
            "theta_dot_max",
        )
        if self.kinematics not in KINEMATICS:
            raise ValueError(f"kinematics must be one of {KINEMATICS}, got {self.kinematics!r}")
        limit = min(self.x_max, self.theta_max)
        if not 0.0 <= self.initial_range < limit:
            raise ValueError(
                f"initial_range must be in [0, min(x_max, theta_max) = {limit!r}) so that "
                f"episodes start balanced, got {self.initial_range!r}"
            )


class CartPole(Domain):
    """Batched cart-pole; see :class:`CartPoleParams` and the module docstring."""

    name = "cartpole"
    state_names = ("x", "x_dot", "theta", "theta_dot")
    termination_is_success = False  # terminating = the pole fell or the cart left
    traceable = True  # _transition has no value-dependent branch
    reward_range = (1.0, 1.0)  # 1 on every step, the failing one too (as gymnasium)
    params_class = CartPoleParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        self.actions = self.tensor([-p.force, p.force])
        self.action_names = (f"-{p.force:g} N", f"+{p.force:g} N")
        self.state_low = self.tensor([-p.x_max, -p.x_dot_max, -p.theta_max, -p.theta_dot_max])
        self.state_high = self.tensor([p.x_max, p.x_dot_max, p.theta_max, p.theta_dot_max])
        r = p.initial_range
        self.initial_low = self.tensor([-r, -r, -r, -r])
        self.initial_high = self.tensor([r, r, r, r])

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        p = self.params
        x, x_dot, theta, theta_dot = states.unbind(1)
        total_mass = p.masspole + p.masscart
        polemass_length = p.masspole * p.length
        cos, sin = torch.cos(theta), torch.sin(theta)
        # gymnasium's operation order, so that noise-free steps agree to the last bits
        temp = (controls + polemass_length * theta_dot.square() * sin) / total_mass
        theta_acc = (p.gravity * sin - cos * temp) / (
            p.length * (4.0 / 3.0 - p.masspole * cos.square() / total_mass)
        )
        x_acc = temp - polemass_length * theta_acc * cos / total_mass
        if p.kinematics == "euler":
            x = x + p.tau * x_dot
            x_dot = x_dot + p.tau * x_acc
            theta = theta + p.tau * theta_dot
            theta_dot = theta_dot + p.tau * theta_acc
        else:  # semi-implicit Euler: new velocities move the positions
            x_dot = x_dot + p.tau * x_acc
            x = x + p.tau * x_dot
            theta_dot = theta_dot + p.tau * theta_acc
            theta = theta + p.tau * theta_dot
        failed = (x < -p.x_max) | (x > p.x_max) | (theta < -p.theta_max) | (theta > p.theta_max)
        rewards = torch.ones_like(x)
        return torch.stack((x, x_dot, theta, theta_dot), dim=1), rewards, failed
