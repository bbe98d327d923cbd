"""RCPI and DRCPI: one policy-iteration loop, two ways of choosing probe states (SPEC §5).

::

    k = 0, π_0 = random deterministic policy
    repeat
        for attempt l = 1..L:
            S = probe states: U uniform (RCPI; DRCPI at k = 0) or M directed (DRCPI, k > 0)
            Q̂ from K rollouts of length H per (s, a) under π_k
            training sets by dominance, one-vs-rest SVM → π'
            if perf(π') > perf(π_k): π_{k+1} = π', break
        if no attempt improved: return π_k
        k = k + 1

perf is measured by :func:`torchdrcpi.evaluation.evaluate` from D. Every candidate is
evaluated with the *same* seed (common random numbers: the same initial states and noise),
so an attempt is accepted for being better, not luckier **[choice]**.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from torchdrcpi.boundary import (
    OUT_OF_BOX_RULES,
    BoundaryProjections,
    project_support_vectors,
    sample_directed,
)
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import DOMINANCE_RULES, training_sets, training_summary
from torchdrcpi.evaluation import Evaluation, evaluate
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy
from torchdrcpi.rollouts import estimate_q
from torchdrcpi.svm import OneVsRestSVC

ALGORITHMS = ("rcpi", "drcpi")
KERNELS = ("rbf", "poly")
ACCEPTANCE_RULES = ("return", "success")


@dataclass(frozen=True)
class Config:
    """Parameters of one RCPI/DRCPI run; defaults are the paper's (SPEC §5).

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
        the goal, then the return.
    C, kernel_gamma, degree, coef0 : float, float, int, float
        SVM cost, kernel γ (the paper's β for RBF; 1 for POLY), POLY degree d and r.
    n_uniform : int
        U, uniform probe states.
    n_directed : int
        M, directed probe states (DRCPI after iteration 0).
    max_iterations : int
        Guard on the number of policy improvements.
    evaluation_episodes, evaluation_steps : int
        Episodes from D and their length for perf(π) and success (3000 steps, SPEC §6).
    svm_tol : float
        Stopping tolerance of the dual solver.
    initial_resolution : int
        Grid cells per dimension of the random initial policy π0.
    out_of_box : {"clip", "redraw"}
        What happens to directed samples outside the state box.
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

    def __post_init__(self) -> None:
        choices = {
            "algorithm": ALGORITHMS,
            "kernel": KERNELS,
            "dominance": DOMINANCE_RULES,
            "acceptance": ACCEPTANCE_RULES,
            "out_of_box": OUT_OF_BOX_RULES,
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
        )
        for name in positive_ints:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        bounds = {
            "C": "> 0",
            "kernel_gamma": "> 0",
            "svm_tol": "> 0",
            "epsilon": ">= 0",
            "dominance_z": ">= 0",
            "coef0": "finite",
        }
        for name, rule in bounds.items():
            value = getattr(self, name)
            ok = isinstance(value, int | float | np.number) and not isinstance(value, bool)
            ok = ok and math.isfinite(value)
            ok = ok and (value > 0 if rule == "> 0" else value >= 0 if rule == ">= 0" else True)
            if not ok:
                raise ValueError(f"{name} must be a finite number {rule}, got {value!r}")
        if self.dominance == "statistical" and self.n_rollouts < 2:
            raise ValueError("dominance='statistical' needs n_rollouts >= 2")


@dataclass
class AttemptRecord:
    """What one improvement attempt did.

    ``probe_kind`` is ``"uniform"``, ``"directed"`` or ``"uniform-fallback"`` (DRCPI found no
    valid projection and probed uniformly). ``training_sizes`` holds (positives, negatives)
    per action; ``support_vectors`` the support-vector count per action of the candidate;
    ``evaluation`` is None when the probes gave no training data at all.
    """

    iteration: int
    attempt: int
    probe_kind: str
    probe_states: Tensor
    training_sizes: list[tuple[int, int]]
    support_vectors: list[int]
    evaluation: Evaluation | None
    accepted: bool
    rollouts: int
    simulation_steps: int
    evaluation_steps: int
    seconds: float
    boundary: BoundaryProjections | None = None
    candidate: SVMPolicy | None = field(default=None, repr=False)


@dataclass
class RunOutcome:
    """The loop's result; :class:`torchdrcpi.FitResult` wraps it for users."""

    policy: Callable[[Tensor], Tensor]
    initial_evaluation: Evaluation
    history: list[AttemptRecord]
    iterations: int
    stopped_by: str


def score(evaluation: Evaluation, acceptance: str, termination_is_success: bool) -> tuple:
    """perf(π) as a tuple compared lexicographically (larger is better)."""
    if acceptance == "return":
        return (evaluation.mean_return,)
    if termination_is_success:
        return (evaluation.success_rate, -evaluation.mean_steps, evaluation.mean_return)
    return (evaluation.success_rate, evaluation.mean_return)


def _seeds(seed: int) -> dict[str, int]:
    # Independent streams per purpose, so e.g. changing K leaves π0 and the evaluation alone.
    names = ("initial_policy", "simulation", "directed", "evaluation")
    children = np.random.SeedSequence(int(seed)).spawn(len(names))
    return {
        n: int(c.generate_state(1, dtype=np.uint64)[0])
        for n, c in zip(names, children, strict=True)
    }


def _generator(device: torch.device, seed: int) -> torch.Generator:
    return torch.Generator(device=device).manual_seed(seed)


def format_record(r: AttemptRecord) -> str:
    """One progress line for an attempt."""
    pos = sum(p for p, _ in r.training_sizes)
    neg = sum(n for _, n in r.training_sizes)
    head = (
        f"iter {r.iteration} attempt {r.attempt}: {len(r.probe_states)} {r.probe_kind} probes, "
        f"data +{pos}/-{neg}"
    )
    if r.evaluation is None:
        return f"{head}, no training data ({r.seconds:.1f} s)"
    e = r.evaluation
    return (
        f"{head}, SVs {r.support_vectors}, return {e.mean_return:.4f}, "
        f"success {100 * e.success_rate:.0f}%, steps {e.mean_steps:.0f}"
        f"{' ACCEPTED' if r.accepted else ''} ({r.seconds:.1f} s)"
    )


def policy_iteration(
    domain: Domain,
    config: Config,
    *,
    seed: int = 0,
    progress: bool | Callable[[AttemptRecord], None] = False,
) -> RunOutcome:
    """Run RCPI or DRCPI (``config.algorithm``) on ``domain`` from a seeded π0.

    Parameters
    ----------
    domain : Domain
    config : Config
    seed : int
        Seeds π0, the simulator noise, the directed samples and the evaluation.
    progress : bool or callable
        True prints one line per attempt to stderr; a callable receives each record.
    """
    if progress is True:

        def report(r: AttemptRecord) -> None:
            print(format_record(r), file=sys.stderr, flush=True)
    elif callable(progress):
        report = progress
    else:

        def report(r: AttemptRecord) -> None:
            pass

    seeds = _seeds(seed)
    sim_gen = _generator(domain.device, seeds["simulation"])
    directed_gen = torch.Generator().manual_seed(seeds["directed"])

    def perf(policy) -> Evaluation:
        gen = _generator(domain.device, seeds["evaluation"])  # common random numbers
        return evaluate(domain, policy, config.evaluation_episodes, config.evaluation_steps, gen)

    def fit_classifier(sets) -> OneVsRestSVC:
        clf = OneVsRestSVC(
            kernel=config.kernel,
            C=config.C,
            gamma=config.kernel_gamma,
            degree=config.degree,
            coef0=config.coef0,
            tol=config.svm_tol,
            device=domain.device,
            dtype=domain.dtype,
        )
        return clf.fit([(domain.scale(s.states), s.labels) for s in sets])

    policy: Callable[[Tensor], Tensor] = RandomGridPolicy(
        domain, seeds["initial_policy"], config.initial_resolution
    )
    best = perf(policy)
    initial = best
    best_score = score(best, config.acceptance, domain.termination_is_success)
    history: list[AttemptRecord] = []
    iteration = 0
    stopped_by = "no improvement"
    while True:
        if iteration >= config.max_iterations:
            stopped_by = "max_iterations"
            warnings.warn(
                f"stopped after max_iterations={config.max_iterations} improvements",
                stacklevel=2,
            )
            break
        projections: BoundaryProjections | None = None
        improved = False
        for attempt in range(1, config.attempts + 1):
            t0 = time.perf_counter()
            kind = "uniform"
            if config.algorithm == "drcpi" and isinstance(policy, SVMPolicy):
                if projections is None:  # once per iteration: the policy is the same
                    projections = project_support_vectors(policy.classifier)
                kind = "directed" if len(projections) > 0 else "uniform-fallback"
            if kind == "directed":
                z = sample_directed(
                    projections, config.n_directed, directed_gen, out_of_box=config.out_of_box
                )
                states = domain.unscale(z.to(device=domain.device, dtype=domain.dtype))
            else:
                states = domain.sample_uniform(config.n_uniform, sim_gen)
            est = estimate_q(domain, policy, states, config.n_rollouts, config.horizon, sim_gen)
            sets = training_sets(
                states,
                est.q,
                rule=config.dominance,
                epsilon=config.epsilon,
                q_std=est.std,
                n_rollouts=config.n_rollouts,
                z=config.dominance_z,
            )
            sizes = training_summary(sets)
            evaluation, candidate, accepted = None, None, False
            if any(len(s) for s in sets):
                candidate = SVMPolicy(domain, fit_classifier(sets))
                evaluation = perf(candidate)
                cand_score = score(evaluation, config.acceptance, domain.termination_is_success)
                accepted = cand_score > best_score
            record = AttemptRecord(
                iteration=iteration,
                attempt=attempt,
                probe_kind=kind,
                probe_states=states,
                training_sizes=sizes,
                support_vectors=candidate.n_support_vectors if candidate else [],
                evaluation=evaluation,
                accepted=accepted,
                rollouts=est.rollouts,
                simulation_steps=est.simulation_steps,
                evaluation_steps=evaluation.steps if evaluation else 0,
                seconds=time.perf_counter() - t0,
                boundary=projections if kind == "directed" else None,
                candidate=candidate,
            )
            history.append(record)
            report(record)
            if accepted:
                policy, best, best_score = candidate, evaluation, cand_score
                improved = True
                break
        if not improved:
            break
        iteration += 1
    return RunOutcome(policy, initial, history, iteration, stopped_by)


def rcpi(domain: Domain, *, seed: int = 0, progress=False, **params) -> RunOutcome:
    """RCPI: uniform probe states every iteration. ``params`` are :class:`Config` fields."""
    return policy_iteration(
        domain, Config(algorithm="rcpi", **params), seed=seed, progress=progress
    )


def drcpi(domain: Domain, *, seed: int = 0, progress=False, **params) -> RunOutcome:
    """DRCPI: directed probe states after the first iteration. See :func:`rcpi`."""
    return policy_iteration(
        domain, Config(algorithm="drcpi", **params), seed=seed, progress=progress
    )


def config_fields() -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(Config))
