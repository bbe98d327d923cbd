"""Inverted pendulum on a cart (Wang, Tanaka & Griffin 1996, as in LSPI).

State ``(θ, θ̇)``: angle from the upright and its velocity. The cart is not part of
the state. Controls -50, 0, +50 N plus Gaussian noise. Reward 1 while
``|θ| <= π/2``; falling past ``π/2`` gives 0 and ends the episode (a failure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

from torchdrcpi.domains.base import check_common_params, check_positive
from torchdrcpi.domains.continuous import ContinuousDomain

__all__ = ["Pendulum", "PendulumParams"]


@dataclass(frozen=True)
class PendulumParams:
    """Parameters of the inverted pendulum; defaults are the paper's.

    Attributes
    ----------
    g, m, M, l : float
        Gravity (m/s²), pendulum mass, cart mass (kg), pendulum half-length (m).
    force : float
        Magnitude of the non-zero controls (N); actions are ``-force, 0, +force``.
    dt : float
        Control step (s).
    substeps : int
        RK4 sub-steps per control step (at most :data:`~torchdrcpi.domains.base.MAX_SUBSTEPS`,
        1000).
    noise_std : float
        Standard deviation of the Gaussian noise on the control (paper: √10 N).
    gamma : float
        Discount factor.
    theta_max : float
        Falling past ``|θ| > theta_max`` ends the episode; also the probe box in θ.
    theta_dot_max : float
        Probe box in θ̇ is ``[-theta_dot_max, theta_dot_max]`` **[choice]**: wide enough
        to hold every recoverable state. Measured (noise off, bang-bang controllers from a
        grid of states): states up to ``|θ̇|`` ≈ 6.7–6.9 rad/s can still be brought upright,
        so the default 8 leaves a margin (6 would cut some of them off).
    initial_range : float
        D: θ, θ̇ ~ U[-initial_range, initial_range] **[choice]**.
    """

    g: float = 9.8
    m: float = 2.0
    M: float = 8.0
    l: float = 0.5
    force: float = 50.0
    dt: float = 0.1
    substeps: int = 1
    noise_std: float = math.sqrt(10.0)
    gamma: float = 0.95
    theta_max: float = math.pi / 2
    theta_dot_max: float = 8.0
    initial_range: float = 0.2

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(self, "m", "M", "l", "force", "theta_max", "theta_dot_max")
        if not self.theta_max < math.pi:
            raise ValueError(
                f"theta_max must be in (0, π) (past π the pendulum hangs down), got "
                f"{self.theta_max!r}"
            )
        limit = min(self.theta_max, self.theta_dot_max)
        if not 0.0 <= self.initial_range < limit:
            raise ValueError(
                f"initial_range must be in [0, min(theta_max, theta_dot_max) = {limit!r}) so "
                f"that episodes start upright and inside the probe box, got "
                f"{self.initial_range!r}"
            )


class Pendulum(ContinuousDomain):
    """Batched inverted pendulum; see :class:`PendulumParams` and the module docstring."""

    name = "pendulum"
    state_names = ("theta", "theta_dot")
    termination_is_success = False  # terminating = falling over
    traceable = True  # _transition has no value-dependent branch
    reward_range = (0.0, 1.0)  # 1 while upright, 0 on the falling step
    params_class = PendulumParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        self.actions = self.tensor([-p.force, 0.0, p.force])
        self.action_names = (f"-{p.force:g} N", "0 N", f"+{p.force:g} N")
        self.state_low = self.tensor([-p.theta_max, -p.theta_dot_max])
        self.state_high = self.tensor([p.theta_max, p.theta_dot_max])
        self.initial_low = self.tensor([-p.initial_range, -p.initial_range])
        self.initial_high = self.tensor([p.initial_range, p.initial_range])

    def _derivs(self, cols: tuple[Tensor, ...], u: Tensor) -> tuple[Tensor, Tensor]:
        p = self.params
        theta, theta_dot = cols
        alpha = 1.0 / (p.m + p.M)
        sin, cos = torch.sin(theta), torch.cos(theta)
        # θ̈ = (g sin θ − α m l θ̇² sin(2θ)/2 − α cos θ · u) / (4l/3 − α m l cos² θ),
        # with sin(2θ)/2 = sin θ cos θ, evaluated as
        # (sin θ · (g − α m l θ̇² cos θ) − α u cos θ) / (4l/3 − α m l cos² θ):
        # ten tensor operations instead of fifteen (the step's cost is per operation)
        aml = alpha * p.m * p.l
        num = (theta_dot * theta_dot).mul_(cos).mul_(-aml).add_(p.g).mul_(sin)
        num.addcmul_(u, cos, value=-alpha)
        den = (cos * cos).mul_(-aml).add_(4.0 * p.l / 3.0)
        return theta_dot, num.div_(den)

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        theta, theta_dot = self.integrate(states, controls)
        fell = theta.abs() > self.params.theta_max
        rewards = (~fell).to(self.dtype)  # 1 while upright, 0 on the falling step
        return torch.stack((theta, theta_dot), dim=1), rewards, fell
