"""Acrobot (Sutton 1996, Sutton & Barto), integrated with RK4.

State ``(θ, θ̇, ψ, ψ̇)``: shoulder angle (θ = 0 hangs down), its velocity, elbow angle
relative to link 1, its velocity. Torques -1, 0, +1 on the elbow plus Gaussian noise.
After each step θ, ψ are wrapped to [-π, π] and θ̇, ψ̇ clipped. The goal is the tip
one link length above the pivot; reward -1 per step, 0 on reaching the goal (which
ends the episode).

With the noise off this matches gymnasium's ``AcrobotEnv`` (``dt = 0.05``,
``book_or_nips = "nips"`` for ``variant="paper"``, ``"book"`` for ``variant="book"``);
gymnasium orders the state ``(θ1, θ2, θ̇1, θ̇2)``.

Kinematics come from pytorch-kinematics on the shipped ``acrobot.urdf``
(:meth:`Acrobot.kinematics`). The step's goal test uses the closed form of the same tip
height, :meth:`Acrobot.tip_height`, which is ~100× cheaper per state; the tests check
that the two agree.
"""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from importlib import resources

import torch
from torch import Tensor

from torchdrcpi.domains.base import check_common_params, check_positive
from torchdrcpi.domains.continuous import ContinuousDomain

__all__ = ["VARIANTS", "Acrobot", "AcrobotParams"]

#: ``"paper"``: the ψ̈ the paper (and Sutton 1996) prints; ``"book"``: Sutton & Barto's,
#: with the extra term ``−m2 l1 lc2 θ̇² sin ψ`` in its numerator.
VARIANTS = ("paper", "book")


@dataclass(frozen=True)
class AcrobotParams:
    """Parameters of the acrobot; defaults are the paper's.

    Attributes
    ----------
    m1, m2, l1, l2, lc1, lc2, I1, I2 : float
        Link masses, lengths, centre-of-mass distances and moments of inertia.
    g : float
        Gravity.
    torque : float
        Magnitude of the non-zero torques; actions are ``-torque, 0, +torque``.
    dt : float
        Control step (s).
    substeps : int
        RK4 sub-steps per control step (at most :data:`~torchdrcpi.domains.base.MAX_SUBSTEPS`,
        1000).
    max_vel1, max_vel2 : float
        Clip of θ̇ and ψ̇ (4π, 9π); also the probe box in the velocities.
    noise_std : float
        Standard deviation of the Gaussian noise on the torque (paper: √0.2).
    gamma : float
        Discount factor.
    variant : str
        ``"paper"`` or ``"book"``, see :data:`VARIANTS`.
    initial_range : float
        D: all four ~ U[-initial_range, initial_range] (as gymnasium's reset).
    """

    m1: float = 1.0
    m2: float = 1.0
    l1: float = 1.0
    l2: float = 1.0
    lc1: float = 0.5
    lc2: float = 0.5
    I1: float = 1.0
    I2: float = 1.0
    g: float = 9.8
    torque: float = 1.0
    dt: float = 0.05
    substeps: int = 1
    max_vel1: float = 4 * math.pi
    max_vel2: float = 9 * math.pi
    noise_std: float = math.sqrt(0.2)
    gamma: float = 0.98
    variant: str = "paper"
    initial_range: float = 0.1

    def __post_init__(self) -> None:
        check_common_params(self)
        check_positive(
            self,
            "m1",
            "m2",
            "l1",
            "l2",
            "lc1",
            "lc2",
            "I1",
            "I2",
            "max_vel1",
            "max_vel2",
            "torque",
        )
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        limit = min(math.pi, self.max_vel1, self.max_vel2)
        if not 0.0 <= self.initial_range < limit:
            raise ValueError(
                f"initial_range must be in [0, min(π, max_vel1, max_vel2) = {limit!r}) (D "
                f"draws all four state variables from ±initial_range), got "
                f"{self.initial_range!r}"
            )


def _urdf_text(p: AcrobotParams) -> str:
    """The shipped URDF with its joint origins set to the lengths of ``p``."""
    text = resources.files("torchdrcpi.domains").joinpath("acrobot.urdf").read_text()
    if (p.l1, p.l2, p.lc1, p.lc2) == (1.0, 1.0, 0.5, 0.5):
        return text
    root = ET.fromstring(text)
    offsets = {
        "link1_com_joint": p.lc1,
        "elbow": p.l1,
        "link2_com_joint": p.lc2,
        "tip_joint": p.l2,
    }
    for joint in root.iter("joint"):
        name = joint.get("name")
        if name in offsets:
            origin = joint.find("origin")
            assert origin is not None  # every joint of the shipped URDF has one
            origin.set("xyz", f"0 {-offsets[name]!r} 0")
    return ET.tostring(root, encoding="unicode")


class Acrobot(ContinuousDomain):
    """Batched acrobot; see :class:`AcrobotParams` and the module docstring."""

    name = "acrobot"
    state_names = ("theta", "theta_dot", "psi", "psi_dot")
    termination_is_success = True  # terminating = reaching the goal
    traceable = True  # _transition has no value-dependent branch
    reward_range = (-1.0, 0.0)  # -1 per step, 0 on reaching the goal
    params_class = AcrobotParams

    def __init__(self, params=None, *, device=None, dtype=None, **overrides) -> None:
        super().__init__(params, device=device, dtype=dtype, **overrides)
        p = self.params
        self.actions = self.tensor([-p.torque, 0.0, p.torque])
        self.action_names = (f"-{p.torque:g} N·m", "0 N·m", f"+{p.torque:g} N·m")
        self.state_low = self.tensor([-math.pi, -p.max_vel1, -math.pi, -p.max_vel2])
        self.state_high = self.tensor([math.pi, p.max_vel1, math.pi, p.max_vel2])
        r = p.initial_range
        self.initial_low = self.tensor([-r, -r, -r, -r])
        self.initial_high = self.tensor([r, r, r, r])

    # ------------------------------------------------------------- dynamics
    def _derivs(self, cols: tuple[Tensor, ...], tau: Tensor) -> tuple[Tensor, ...]:
        p = self.params
        # (l2 does not enter the dynamics: only the centre of mass lc2 does)
        m1, m2, l1, lc1, lc2, I1, I2, g = p.m1, p.m2, p.l1, p.lc1, p.lc2, p.I1, p.I2, p.g
        theta, theta_dot, psi, psi_dot = cols
        cos_psi, sin_psi = torch.cos(psi), torch.sin(psi)
        # The equations of Sutton & Barto (gymnasium's AcrobotEnv), with cos(x − π/2)
        # written sin x and the constant factors folded, so that a step is about 25
        # tensor operations instead of 37 (a small batch's cost is per operation):
        #   d1 = m1 lc1² + m2 (l1² + lc2² + 2 l1 lc2 cos ψ) + I1 + I2
        #   d2 = m2 (lc2² + l1 lc2 cos ψ) + I2
        #   φ2 = m2 lc2 g cos(θ + ψ − π/2)
        #   φ1 = −m2 l1 lc2 ψ̇² sin ψ − 2 m2 l1 lc2 ψ̇ θ̇ sin ψ + (m1 lc1 + m2 l1) g cos(θ − π/2) + φ2
        #   ψ̈ = (τ + d2/d1 φ1 − φ2) / (m2 lc2² + I2 − d2²/d1)      [book: − m2 l1 lc2 θ̇² sin ψ
        #                                                           in the numerator]
        #   θ̈ = −(d2 ψ̈ + φ1) / d1
        k = m2 * l1 * lc2
        d1 = (cos_psi * (2 * k)).add_(m1 * lc1**2 + m2 * (l1**2 + lc2**2) + I1 + I2)
        d2 = (cos_psi * k).add_(m2 * lc2**2 + I2)
        phi2 = torch.sin(theta + psi).mul_(m2 * lc2 * g)
        phi1 = torch.sin(theta).mul_((m1 * lc1 + m2 * l1) * g).add_(phi2)
        # −k sin ψ (ψ̇² + 2 ψ̇ θ̇) = −k sin ψ · ψ̇ (ψ̇ + 2 θ̇)
        phi1.addcmul_(torch.add(psi_dot, theta_dot, alpha=2.0).mul_(psi_dot), sin_psi, value=-k)
        ratio = d2 / d1
        num = torch.addcmul(tau, ratio, phi1).sub_(phi2)
        if p.variant == "book":
            num.addcmul_(theta_dot * theta_dot, sin_psi, value=-k)
        psi_ddot = num.div_(torch.rsub(ratio * d2, m2 * lc2**2 + I2))
        theta_ddot = torch.addcmul(phi1, d2, psi_ddot).div_(d1).neg_()
        return theta_dot, theta_ddot, psi_dot, psi_ddot

    def _transition(self, states: Tensor, controls: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        p = self.params
        theta, theta_dot, psi, psi_dot = self.integrate(states, controls)
        # wrap angles to [-π, π), clip velocities, as gymnasium does after its RK4 step
        theta = torch.remainder(theta + math.pi, 2 * math.pi) - math.pi
        psi = torch.remainder(psi + math.pi, 2 * math.pi) - math.pi
        theta_dot = theta_dot.clamp(-p.max_vel1, p.max_vel1)
        psi_dot = psi_dot.clamp(-p.max_vel2, p.max_vel2)
        at_goal = self._tip_height(theta, psi) > p.l1
        rewards = at_goal.to(self.dtype) - 1.0  # -1 per step, 0 on reaching the goal
        return torch.stack((theta, theta_dot, psi, psi_dot), dim=1), rewards, at_goal

    # ----------------------------------------------------------- kinematics
    def _tip_height(self, theta: Tensor, psi: Tensor) -> Tensor:
        p = self.params
        return -p.l1 * torch.cos(theta) - p.l2 * torch.cos(theta + psi)

    def tip_height(self, states: Tensor) -> Tensor:
        """Closed-form height of the tip above the pivot, ``−l1 cos θ − l2 cos(θ + ψ)``.

        Parameters
        ----------
        states : Tensor
            ``[N, 4]`` states ``(θ, θ̇, ψ, ψ̇)``.

        Returns
        -------
        Tensor
            ``[N]``; the goal is ``tip_height > l1``.
        """
        return self._tip_height(states[:, 0], states[:, 2])

    def is_goal(self, states: Tensor) -> Tensor:
        """Whether the tip is higher than the pivot by one link length (the goal).

        Parameters
        ----------
        states : Tensor
            ``[N, 4]`` states, as for :meth:`tip_height`.

        Returns
        -------
        Tensor
            ``[N]`` bool, ``tip_height(states) > l1``.
        """
        return self.tip_height(states) > self.params.l1

    @functools.cached_property
    def chain(self):
        """The pytorch-kinematics chain of the URDF, in the domain's dtype and device.

        Built on first use (a few ms). pk parses URDF offsets in float32, so lengths
        that are not exact in float32 carry ~1e-8 relative error.
        """
        import pytorch_kinematics as pk

        chain = pk.build_chain_from_urdf(_urdf_text(self.params))
        return chain.to(dtype=self.dtype, device=self.device)

    def kinematics(self, states: Tensor) -> tuple[Tensor, Tensor]:
        """Forward kinematics of the arm by pytorch-kinematics.

        Parameters
        ----------
        states : Tensor
            ``[N, 4]`` states; only the angles θ and ψ move the arm.

        Returns
        -------
        elbow_xy, tip_xy : Tensor
            ``[N, 2]`` positions of the elbow and the tip in the arm's plane, pivot at
            the origin, ``y`` up (so the goal is ``tip_xy[:, 1] > l1``).
        """
        self.check_states(states)
        joints = states[:, [0, 2]]  # chain joint order: shoulder (θ), elbow (ψ)
        frames = self.chain.forward_kinematics(joints)
        elbow = frames["link2"].get_matrix()[:, :2, 3]
        tip = frames["tip"].get_matrix()[:, :2, 3]
        return elbow, tip
