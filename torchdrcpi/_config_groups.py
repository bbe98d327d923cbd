"""The groups of :class:`~torchdrcpi.config.Config`'s fields, each a small frozen dataclass
(``config.loop``, ``config.svm``, ``config.rollout``, ``config.labels``, ``config.probes``,
``config.evaluation``, ``config.critic_settings``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

__all__ = [
    "CriticSettings",
    "EvaluationSettings",
    "LabelSettings",
    "LoopSettings",
    "ProbeSettings",
    "RolloutSettings",
    "SVMSettings",
]


@dataclass(frozen=True)
class LoopSettings:
    """``config.loop``: the algorithm, its attempts and its stop (fields of :class:`Config`)."""

    algorithm: str
    attempts: int
    max_iterations: int
    initial_resolution: int
    batch_attempts: bool | str
    recovery_attempts: int
    restarts: int
    restart_below: float
    keep_improving: bool
    best_of: int


@dataclass(frozen=True)
class SVMSettings:
    """``config.svm``: the one-vs-rest SVM of every candidate (fields of :class:`Config`)."""

    kernel: str
    C: float
    kernel_gamma: float
    degree: int
    coef0: float
    svm_tol: float

    @property
    def params(self) -> dict[str, Any]:
        """dict: the keywords of :class:`~torchdrcpi.svm.OneVsRestSVC` for these settings
        (``OneVsRestSVC(**config.svm.params, device=..., dtype=...)``)."""
        return {
            "kernel": self.kernel,
            "C": self.C,
            "gamma": self.kernel_gamma,
            "degree": self.degree,
            "coef0": self.coef0,
            "tol": self.svm_tol,
        }


@dataclass(frozen=True)
class RolloutSettings:
    """``config.rollout``: how the rollouts estimate Q̂ (fields of :class:`Config`)."""

    rollouts: str
    n_rollouts: int
    horizon: int
    crn: bool
    round_size: int
    confidence_delta: float
    tie_resolution: float
    noise_free_fraction: float
    first_action_steps: int

    @property
    def noise_free_trials(self) -> int:
        """int: ⌊``noise_free_fraction`` · K⌋ (K: ``round_size`` when adaptive, else
        ``n_rollouts``), the rollouts of every (state, action) or round without noise."""
        per = self.round_size if self.rollouts == "adaptive" else self.n_rollouts
        return math.floor(self.noise_free_fraction * per + 1e-9)


@dataclass(frozen=True)
class LabelSettings:
    """``config.labels``: the dominance rule, Q̂ to labels (fields of :class:`Config`)."""

    dominance: str
    epsilon: float
    dominance_z: float
    preserve_policy: bool

    @property
    def rule(self) -> dict[str, Any]:
        """dict: the rule as the keywords ``rule``, ``epsilon``, ``z`` of
        :func:`~torchdrcpi.dominance.dominance_masks` and
        :func:`~torchdrcpi.rollouts.estimate_q_adaptive_many`."""
        return {"rule": self.dominance, "epsilon": self.epsilon, "z": self.dominance_z}


@dataclass(frozen=True)
class ProbeSettings:
    """``config.probes``: the probe states (fields of :class:`Config`)."""

    n_uniform: int
    n_directed: int
    out_of_box: str
    visited_fraction: float


@dataclass(frozen=True)
class EvaluationSettings:
    """``config.evaluation``: perf(π) and its episodes (fields of :class:`Config`)."""

    acceptance: str
    evaluation_episodes: int
    evaluation_steps: int
    success_steps: int | None


@dataclass(frozen=True)
class CriticSettings:
    """``config.critic_settings``: the critic of the rollouts (fields of :class:`Config`)."""

    critic: bool
    critic_steps: int
    critic_targets: str
    critic_starts: int
    critic_horizon: int | None
    critic_landmarks: int
    critic_gamma: float
    critic_ridge: float
