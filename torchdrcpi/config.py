"""What one RCPI/DRCPI run is told: :class:`Config`, its checks, and the acceptance rule.

``Config``'s defaults are the paper's; the library's own defaults per domain come from
:func:`torchdrcpi.api.domain_defaults`.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from torchdrcpi.boundary import OUT_OF_BOX_RULES
from torchdrcpi.dominance import DOMINANCE_RULES
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.svm.kernels import KERNELS

ALGORITHMS = ("rcpi", "drcpi")
ACCEPTANCE_RULES = ("return", "success", "robust")
ROLLOUT_RULES = ("fixed", "adaptive")
_MAX_INT = 2**63 - 1


@dataclass(frozen=True)
class Config:
    """Parameters of one RCPI/DRCPI run; defaults are the paper's.

    Attributes
    ----------
    algorithm : {"rcpi", "drcpi"}
    kernel : {"rbf", "poly"}
    attempts : int
        L, improvement attempts per iteration.
    n_rollouts : int
        K, rollouts per (state, action).
    horizon : int
        H, transitions per rollout.
    epsilon : float
        ε of the relative dominance rule.
    dominance : {"relative", "statistical"}
        See :mod:`torchdrcpi.dominance`; ``"relative"`` is the paper's.
    dominance_z : float
        Standard errors of the statistical rule.
    acceptance : {"return", "success"}
        perf(π): ``"return"`` compares the mean discounted return from D (the paper);
        ``"success"`` compares the success rate first, then (goal domains) fewer steps to
        the goal, then the return. ``"robust"`` runs every acceptance episode twice, with
        the domain's noise and without it (the same initial states), and compares the worse
        of the two success rates first, then the mean return over both: a candidate is
        accepted only if it does not lose success where nothing shakes the system.
    C : float
        SVM cost.
    kernel_gamma : float
        Kernel γ: the paper's β for RBF; 1 for POLY.
    degree : int
        d, the POLY kernel's degree.
    coef0 : float
        r, the POLY kernel's constant term.
    n_uniform : int
        U, uniform probe states.
    n_directed : int
        M, directed probe states (DRCPI after the first iteration).
    max_iterations : int
        Guard on the number of policy improvements.
    evaluation_episodes : int
        Episodes from D for perf(π) and success.
    evaluation_steps : int
        Their length (3000 steps): the success criterion.
    svm_tol : float
        Stopping tolerance of the dual solver.
    initial_resolution : int
        Grid cells per dimension of the random initial policy π0.
    out_of_box : {"clip", "redraw"}
        What happens to directed samples outside the state box.
    batch_attempts : bool or "auto"
        ``True`` runs the L attempts of an iteration as one batch (their rollouts, then all
        their candidates evaluated together) and accepts the first improving one in
        attempt order; ``False`` runs them one by one and stops at the accepted one. Both
        give the same policies, histories and counts; the batch spends extra work on the
        attempts after the accepted one (reported as speculative work) to save sequential
        evaluation loops. ``"auto"`` (default) batches the directed attempts of an
        iteration when their probe sets together are no larger than one uniform set
        (L·M ≤ U), and runs uniform and recovery attempts one by one.
    rollouts : {"fixed", "adaptive"}
        ``"fixed"`` (the paper's): K rollouts per (state, action). ``"adaptive"``: rollouts in
        rounds of ``round_size``; a state leaves the pool once its labels are decided at
        confidence 1 − ``confidence_delta`` (one action better than the others by the
        dominance margin, or all within it) or its K (``n_rollouts``) are spent; undecided
        states give no data (see :func:`torchdrcpi.dominance.sequential_decision`).
    crn : bool
        Common random numbers across actions: rollout k of every action from a state shares
        its noise sequence (and adaptive allocation then uses paired bounds).
    round_size : int
        Rollouts per (state, action) in one adaptive round.
    confidence_delta : float
        δ of adaptive allocation, per state, union bound over rounds and actions.
    tie_resolution : float
        Adaptive allocation counts gaps below ``tie_resolution·|Q*|`` as ties.
    recovery_attempts : int
        DRCPI after π0: the last ``recovery_attempts`` of the L attempts of an iteration probe
        U uniform states instead of M directed ones. They only run once the directed attempts
        before them failed, so they cost nothing while directed probes keep improving the
        policy; 0 is the paper's DRCPI.
    restarts : int
        A budget of extra attempts for the whole run: when all attempts of an iteration
        failed while π_k is still poor (its success, the worse of noisy and noise-free under
        ``acceptance="robust"``, below ``restart_below``), further attempts with U uniform
        probes run one by one, until one improves or the budget is spent, instead of
        stopping there. 0 is the paper's stopping rule.
    restart_below : float
        The success rate under which a failed iteration may spend the restart budget.
    noise_free_fraction : float
        In [0, 1): of the K rollouts of every (state, action) (of every round of
        ``round_size``, with adaptive allocation), the first ⌊fraction · K⌋ run without
        control noise, so the estimates also see the noise-free dynamics; 0 is the paper's.
    preserve_policy : bool
        After π0, probe states where no action dominates become examples of π_k's own
        action (see :func:`torchdrcpi.dominance.preserve_policy`): a candidate departs
        from π_k only where the rollouts showed a better action. False is the paper's.
    """

    algorithm: str = "drcpi"
    kernel: str = "rbf"
    attempts: int = 4
    n_rollouts: int = 50
    horizon: int = 100
    epsilon: float = 0.2
    dominance: str = "relative"
    dominance_z: float = 2.0
    acceptance: str = "return"
    C: float = 10.0
    kernel_gamma: float = 1.0
    degree: int = 4
    coef0: float = 1.0
    n_uniform: int = 200
    n_directed: int = 50
    max_iterations: int = 50
    evaluation_episodes: int = 100
    evaluation_steps: int = 3000
    svm_tol: float = 1e-3
    initial_resolution: int = 10
    out_of_box: str = "clip"
    batch_attempts: bool | str = "auto"
    rollouts: str = "fixed"
    crn: bool = False
    round_size: int = 10
    confidence_delta: float = 0.05
    tie_resolution: float = 0.01
    recovery_attempts: int = 0
    restarts: int = 0
    restart_below: float = 0.9
    noise_free_fraction: float = 0.0
    preserve_policy: bool = False

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # numpy integers become int: one type downstream
            if isinstance(getattr(self, f.name), np.integer):
                object.__setattr__(self, f.name, int(getattr(self, f.name)))
        choices = {
            "algorithm": ALGORITHMS,
            "kernel": KERNELS,
            "dominance": DOMINANCE_RULES,
            "acceptance": ACCEPTANCE_RULES,
            "out_of_box": OUT_OF_BOX_RULES,
            "rollouts": ROLLOUT_RULES,
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"unknown {name} {getattr(self, name)!r}; allowed: {allowed}")
        positive_ints = (
            "attempts",
            "n_rollouts",
            "horizon",
            "degree",
            "n_uniform",
            "n_directed",
            "max_iterations",
            "evaluation_episodes",
            "evaluation_steps",
            "initial_resolution",
            "round_size",
        )
        for name in positive_ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
            if value > _MAX_INT:  # a count the tensors (int64) can hold
                raise ValueError(f"{name} must be at most 2**63 - 1, got {value!r}")
        bounds = {
            "C": "> 0",
            "kernel_gamma": "> 0",
            "svm_tol": "> 0",
            "epsilon": ">= 0",
            "dominance_z": ">= 0",
            "coef0": "finite",
            "tie_resolution": ">= 0",
        }
        for name, rule in bounds.items():
            value = getattr(self, name)
            ok = isinstance(value, int | float | np.number) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
            ok = ok and (value > 0 if rule == "> 0" else value >= 0 if rule == ">= 0" else True)
            if not ok:
                raise ValueError(f"{name} must be a finite number {rule}, got {value!r}")
        if not (isinstance(self.batch_attempts, bool) or self.batch_attempts == "auto"):
            raise ValueError(
                f"batch_attempts must be True, False or 'auto', got {self.batch_attempts!r}"
            )
        for name in ("crn", "preserve_policy"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        d = self.confidence_delta
        if isinstance(d, bool) or not isinstance(d, int | float | np.number) or not 0 < d < 1:
            raise ValueError(f"confidence_delta must be in (0, 1), got {d!r}")
        r = self.recovery_attempts
        if (
            isinstance(r, bool)
            or not isinstance(r, int | np.integer)
            or not 0 <= r <= self.attempts
        ):
            raise ValueError(f"recovery_attempts must be an integer in [0, attempts], got {r!r}")
        r = self.restarts
        if isinstance(r, bool) or not isinstance(r, int | np.integer) or r < 0:
            raise ValueError(f"restarts must be an integer >= 0, got {r!r}")
        b = self.restart_below
        if isinstance(b, bool) or not isinstance(b, int | float | np.number) or not 0 <= b <= 1:
            raise ValueError(f"restart_below must be in [0, 1], got {b!r}")
        f = self.noise_free_fraction
        if isinstance(f, bool) or not isinstance(f, int | float | np.number) or not 0 <= f < 1:
            raise ValueError(f"noise_free_fraction must be a number in [0, 1), got {f!r}")
        if self.dominance == "statistical" and self.n_rollouts < 2:
            raise ValueError("dominance='statistical' needs n_rollouts >= 2")


def noise_free_trials(config: Config) -> int:
    """The rollouts of every (state, action) — or adaptive round — that run noise-free.

    Parameters
    ----------
    config : Config

    Returns
    -------
    int
        ⌊``noise_free_fraction`` · K⌋ (K: ``round_size`` with adaptive allocation, else
        ``n_rollouts``).
    """
    per = config.round_size if config.rollouts == "adaptive" else config.n_rollouts
    return math.floor(config.noise_free_fraction * per + 1e-9)


def score(evaluation: Evaluation, acceptance: str, termination_is_success: bool) -> tuple:
    """perf(π) as a tuple compared lexicographically (larger is better).

    Parameters
    ----------
    evaluation : Evaluation
    acceptance : {"return", "success", "robust"}
        See :class:`Config`; ``"robust"`` reads the evaluation's ``noise_free`` part.
    termination_is_success : bool
        The domain's flag: goal domains rank fewer steps higher among equal success.

    Returns
    -------
    tuple of float
    """
    if acceptance == "return":
        return (evaluation.mean_return,)
    if acceptance == "robust":  # the worse success of the two dynamics, then both returns
        quiet = evaluation.noise_free or evaluation
        worse = min(evaluation.success_rate, quiet.success_rate)
        return (worse, 0.5 * (evaluation.mean_return + quiet.mean_return))
    if termination_is_success:
        return (evaluation.success_rate, -evaluation.mean_steps, evaluation.mean_return)
    return (evaluation.success_rate, evaluation.mean_return)


def config_fields() -> tuple[str, ...]:
    """Names of the :class:`Config` fields.

    Returns
    -------
    tuple of str
    """
    return tuple(f.name for f in dataclasses.fields(Config))
