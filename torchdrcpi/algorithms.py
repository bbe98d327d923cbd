"""RCPI and DRCPI: one policy-iteration loop, two ways of choosing probe states.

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
evaluated on the *same* episodes (common random numbers: the same initial states and noise),
so an attempt is accepted for being better, not luckier.

The attempts of one iteration depend only on π_k, so by default they run as one batch
(:attr:`Config.batch_attempts`): probes, rollouts and candidates of all L attempts, then
one evaluation loop for all candidates, then the first improving attempt in attempt order
is accepted, exactly as the sequential loop would. Each attempt draws from its own random
streams (derived from the seed, the iteration and the attempt), so the outcome does not
depend on the batching.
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

from torchdrcpi._progress import format_performance
from torchdrcpi.boundary import (
    OUT_OF_BOX_RULES,
    BoundaryProjections,
    project_support_vectors,
    sample_directed,
)
from torchdrcpi.domains import Domain
from torchdrcpi.dominance import (
    DOMINANCE_RULES,
    sets_from_masks,
    training_sets,
    training_summary,
)
from torchdrcpi.evaluation import Evaluation, _evaluate_blocks
from torchdrcpi.policies import Policy, RandomGridPolicy, SVMPolicy
from torchdrcpi.rollouts import QEstimate, estimate_q_adaptive_many, estimate_q_many
from torchdrcpi.svm import OneVsRestSVC

ALGORITHMS = ("rcpi", "drcpi")
KERNELS = ("rbf", "poly")
ACCEPTANCE_RULES = ("return", "success")
ROLLOUT_RULES = ("fixed", "adaptive")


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
        the goal, then the return.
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

    def __post_init__(self) -> None:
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
        if not isinstance(self.crn, bool):
            raise ValueError(f"crn must be True or False, got {self.crn!r}")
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
        if self.dominance == "statistical" and self.n_rollouts < 2:
            raise ValueError("dominance='statistical' needs n_rollouts >= 2")


@dataclass
class AttemptRecord:
    """What one improvement attempt did.

    ``probe_kind`` is ``"uniform"``, ``"directed"``, ``"uniform-fallback"`` (DRCPI found no
    valid projection and probed uniformly) or ``"uniform-recovery"`` (a DRCPI recovery
    attempt, :attr:`Config.recovery_attempts`). ``training_sizes`` holds (positives, negatives)
    per action; ``support_vectors`` the support-vector count per action of the candidate;
    ``evaluation`` is None when the probes gave no training data at all. ``iteration``
    counts from 1, as ``attempt`` does. ``seconds`` is the attempt's wall time; in a batch of
    attempts, the batch's time shared equally by the attempts recorded from it.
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

    def __repr__(self) -> str:
        # shapes, not tensors: a history of 30 attempts stays readable
        e = self.evaluation
        perf = (
            "None"
            if e is None
            else f"<success {100 * e.success_rate:.3g}%, steps {e.mean_steps:.0f}>"
        )
        return (
            f"AttemptRecord(iteration={self.iteration}, attempt={self.attempt}, "
            f"probe_kind={self.probe_kind!r}, probe_states=<{list(self.probe_states.shape)}>, "
            f"training_sizes={self.training_sizes}, support_vectors={self.support_vectors}, "
            f"evaluation={perf}, accepted={self.accepted}, rollouts={self.rollouts}, "
            f"seconds={self.seconds:.2f})"
        )


@dataclass
class SpeculativeWork:
    """Work a batched iteration did beyond the sequential definition's cost.

    Attributes
    ----------
    attempts : int
        Attempts run after an iteration's accepted one.
    rollouts, simulation_steps : int
        Their rollouts and rollout transitions.
    evaluation_steps : int
        Their candidates' evaluation transitions, plus the final-policy evaluations run
        alongside iterations that then did improve.
    """

    attempts: int = 0
    rollouts: int = 0
    simulation_steps: int = 0
    evaluation_steps: int = 0

    def add(self, other: SpeculativeWork) -> None:
        """Add ``other``'s counts to these.

        Parameters
        ----------
        other : SpeculativeWork
        """
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))


@dataclass
class RunOutcome:
    """The loop's result; :class:`torchdrcpi.FitResult` wraps it for users.

    Attributes
    ----------
    policy : Policy
        The final policy π_k.
    initial_evaluation : Evaluation
        π0 on the acceptance episodes.
    final_evaluation : Evaluation
        The final policy on fresh episodes (their own random stream).
    final_evaluation_noise_free : Evaluation
        The final policy on the same initial states, the domain without control noise.
    history : list of AttemptRecord
        The attempts of the sequential definition, in order.
    iterations : int
        Accepted improvements.
    stopped_by : str
        ``"no improvement"`` or ``"max_iterations"``.
    speculative : SpeculativeWork
        Extra work of batched iterations (zero when no iteration was batched).
    """

    policy: Policy
    initial_evaluation: Evaluation
    final_evaluation: Evaluation
    final_evaluation_noise_free: Evaluation
    history: list[AttemptRecord]
    iterations: int
    stopped_by: str
    speculative: SpeculativeWork


def score(evaluation: Evaluation, acceptance: str, termination_is_success: bool) -> tuple:
    """perf(π) as a tuple compared lexicographically (larger is better).

    Parameters
    ----------
    evaluation : Evaluation
    acceptance : {"return", "success"}
        See :class:`Config`.
    termination_is_success : bool
        The domain's flag: goal domains rank fewer steps higher among equal success.

    Returns
    -------
    tuple of float
    """
    if acceptance == "return":
        return (evaluation.mean_return,)
    if termination_is_success:
        return (evaluation.success_rate, -evaluation.mean_steps, evaluation.mean_return)
    return (evaluation.success_rate, evaluation.mean_return)


class _Streams:
    """Independent random streams derived from the run's seed by ``numpy.SeedSequence``.

    A stream is named by its purpose and, for per-attempt streams, by the iteration and
    the attempt, so changing one (e.g. K, or batching) leaves every other stream alone.
    """

    PURPOSES = ("initial_policy", "simulation", "directed", "evaluation", "final", "probes")

    def __init__(self, seed: int, device: torch.device) -> None:
        self.seed, self.device = int(seed), device

    def seed_of(self, purpose: str, *key: int) -> int:
        ss = np.random.SeedSequence(self.seed, spawn_key=(self.PURPOSES.index(purpose), *key))
        # 63 bits: manual_seed takes any uint64, other consumers want a non-negative int64
        return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))

    def generator(self, purpose: str, *key: int, cpu: bool = False) -> torch.Generator:
        device = torch.device("cpu") if cpu else self.device
        return torch.Generator(device=device).manual_seed(self.seed_of(purpose, *key))


def format_record(r: AttemptRecord, goal: bool = True) -> str:
    """One progress line for an attempt: success, steps, then the return.

    Parameters
    ----------
    r : AttemptRecord
    goal : bool
        The domain's ``termination_is_success``: steps to the goal (True) or balanced
        steps (False, the pendulum).

    Returns
    -------
    str
    """
    pos = sum(p for p, _ in r.training_sizes)
    neg = sum(n for _, n in r.training_sizes)
    head = f"iteration {r.iteration} attempt {r.attempt}"
    where = f"{len(r.probe_states)} {r.probe_kind} probes, data +{pos}/-{neg}"
    if r.evaluation is None:
        return f"{head}: no training data ({where}, {r.seconds:.1f} s)"
    e = r.evaluation
    perf = format_performance(e.success_rate, e.mean_steps, e.mean_return, goal)
    return (
        f"{head}: {perf}{' ACCEPTED' if r.accepted else ''} "
        f"({where}, SVs {r.support_vectors}, {r.seconds:.1f} s)"
    )


def _reporter(progress, goal: bool = True) -> Callable[[AttemptRecord], None]:
    if progress is True:
        return lambda r: print(format_record(r, goal), file=sys.stderr, flush=True)
    if progress is False or progress is None:
        return lambda r: None
    if callable(progress):
        return progress
    raise TypeError(f"progress must be True, False or a callable, got {progress!r}")


@dataclass
class _Attempt:
    """One attempt's probes and, once run, what it produced (before acceptance)."""

    number: int
    kind: str
    states: Tensor
    estimate: QEstimate | None = None
    sizes: list[tuple[int, int]] = field(default_factory=list)
    candidate: SVMPolicy | None = None


class _Run:
    """One run's fixed context: the domain, the parameters and the random streams."""

    def __init__(self, domain: Domain, config: Config, seed: int) -> None:
        self.domain, self.config = domain, config
        self.streams = _Streams(seed, domain.device)

    # -- perf(π): every candidate on the same episodes; the final policy on fresh ones
    def acceptance_generator(self) -> torch.Generator:
        return self.streams.generator("evaluation")

    def final_generator(self) -> torch.Generator:
        return self.streams.generator("final")

    def evaluate(self, policies, generators) -> list[Evaluation]:
        return self.evaluate_blocks(policies, generators, None)[0]

    def evaluate_noise_free(self, policy: Policy, generator: torch.Generator) -> Evaluation:
        """perf(π) on the same initial states as with ``generator``, without control noise."""
        c = self.config
        quiet = self.domain.without_noise()
        args = (c.evaluation_episodes, c.evaluation_steps, [generator])
        return _evaluate_blocks(quiet, [policy], *args)[0][0]

    def evaluate_blocks(self, policies, generators, stop_when, domain=None):
        c = self.config
        return _evaluate_blocks(
            self.domain if domain is None else domain,
            policies,
            c.evaluation_episodes,
            c.evaluation_steps,
            generators,
            stop_when,
        )

    def score(self, evaluation: Evaluation) -> tuple:
        return score(evaluation, self.config.acceptance, self.domain.termination_is_success)

    # -- the steps of an attempt
    def probes(
        self, policy: Policy, iteration: int, attempt: int, boundary: BoundaryProjections | None
    ) -> _Attempt:
        """S: uniform (RCPI; DRCPI's first iteration) or directed around π_k's boundaries."""
        c, dom = self.config, self.domain
        if boundary is not None and attempt > c.attempts - c.recovery_attempts:
            # recovery: a directed iteration's last attempts probe uniformly (only reached
            # when the directed attempts before them failed)
            gen = self.streams.generator("probes", iteration, attempt)
            return _Attempt(attempt, "uniform-recovery", dom.sample_uniform(c.n_uniform, gen))
        if boundary is not None and len(boundary) > 0:
            gen = self.streams.generator("directed", iteration, attempt, cpu=True)
            z = sample_directed(boundary, c.n_directed, gen, out_of_box=c.out_of_box)
            states = dom.unscale(z.to(device=dom.device, dtype=dom.dtype))
            return _Attempt(attempt, "directed", states)
        kind = "uniform" if boundary is None else "uniform-fallback"
        gen = self.streams.generator("probes", iteration, attempt)
        return _Attempt(attempt, kind, dom.sample_uniform(c.n_uniform, gen))

    def rollouts(self, policy: Policy, attempts: list[_Attempt], iteration: int) -> None:
        """Q̂ for the probes of ``attempts``, in one batch, each on its own noise stream."""
        c = self.config
        states = [a.states for a in attempts]
        if c.rollouts == "adaptive":
            # one stream per attempt and round, keyed apart from fixed-K streams by the round
            def gens(j: int, r: int) -> torch.Generator:
                return self.streams.generator("simulation", iteration, attempts[j].number, r + 1)

            estimates = estimate_q_adaptive_many(
                self.domain,
                policy,
                states,
                c.n_rollouts,
                c.horizon,
                gens,
                round_size=c.round_size,
                crn=c.crn,
                rule=c.dominance,
                epsilon=c.epsilon,
                delta=c.confidence_delta,
                resolution=c.tie_resolution,
                z=c.dominance_z,
            )
        else:
            gens = [self.streams.generator("simulation", iteration, a.number) for a in attempts]
            estimates = estimate_q_many(
                self.domain, policy, states, c.n_rollouts, c.horizon, gens, crn=c.crn
            )
        for a, est in zip(attempts, estimates, strict=True):
            a.estimate = est

    def improve(self, attempt: _Attempt) -> None:
        """Training sets by dominance, then the one-vs-rest SVM candidate π'."""
        c, dom, est = self.config, self.domain, attempt.estimate
        if est.decision is not None:  # adaptive allocation decided the labels
            d = est.decision
            sets = sets_from_masks(attempt.states, d.positive, d.negative)
        else:
            sets = training_sets(
                attempt.states,
                est.q,
                rule=c.dominance,
                epsilon=c.epsilon,
                q_std=est.std,
                n_rollouts=c.n_rollouts,
                z=c.dominance_z,
            )
        attempt.sizes = training_summary(sets)
        if any(len(s) for s in sets):
            clf = OneVsRestSVC(
                kernel=c.kernel,
                C=c.C,
                gamma=c.kernel_gamma,
                degree=c.degree,
                coef0=c.coef0,
                tol=c.svm_tol,
                device=dom.device,
                dtype=dom.dtype,
            )
            clf.fit([(dom.scale(s.states), s.labels) for s in sets])
            attempt.candidate = SVMPolicy(dom, clf)

    def record(
        self,
        attempt: _Attempt,
        iteration: int,
        evaluation: Evaluation | None,
        accepted: bool,
        seconds: float,
        boundary: BoundaryProjections | None,
    ) -> AttemptRecord:
        cand = attempt.candidate
        return AttemptRecord(
            iteration=iteration,
            attempt=attempt.number,
            probe_kind=attempt.kind,
            probe_states=attempt.states,
            training_sizes=attempt.sizes,
            support_vectors=cand.n_support_vectors if cand else [],
            evaluation=evaluation,
            accepted=accepted,
            rollouts=attempt.estimate.rollouts,
            simulation_steps=attempt.estimate.simulation_steps,
            evaluation_steps=evaluation.steps if evaluation else 0,
            seconds=seconds,
            boundary=boundary if attempt.kind == "directed" else None,
            candidate=cand,
        )


def _boundary(run: _Run, policy: Policy) -> BoundaryProjections | None:
    """DRCPI after π0: projections of π_k's support vectors (once per iteration)."""
    if run.config.algorithm == "drcpi" and isinstance(policy, SVMPolicy):
        return project_support_vectors(policy.classifier)
    return None


def _groups(config: Config, boundary: BoundaryProjections | None) -> list[tuple[list[int], bool]]:
    """The attempts of an iteration as ``(attempt numbers, batched)`` groups, in order.

    See ``Config.batch_attempts``: ``True`` batches all L attempts, ``False`` none. ``"auto"``
    batches the directed attempts of an iteration when their probe sets together are no
    larger than one uniform set (L·M ≤ U) — speculating on the later attempts is then cheap
    and saves an evaluation loop per attempt — and runs uniform and recovery attempts (U
    states each) one by one.
    """
    numbers = list(range(1, config.attempts + 1))
    if config.batch_attempts is True:
        return [(numbers, True)]
    singles = [([n], False) for n in numbers]
    directed = boundary is not None and len(boundary) > 0
    n_directed = config.attempts - config.recovery_attempts
    if config.batch_attempts is False or not directed or n_directed < 2:
        return singles
    if n_directed * config.n_directed > config.n_uniform:
        return singles
    return [(numbers[:n_directed], True)] + singles[n_directed:]


def _iteration(run, policy, best, iteration, boundary, report):
    """One iteration: its attempts in groups, stopping at the first improving attempt.

    Returns ``(records, perf(π_k), perf(π_{k+1}), final evaluation or None, extra work)``.
    """
    groups = _groups(run.config, boundary)
    records: list[AttemptRecord] = []
    extra = SpeculativeWork()
    final = None
    for g, (numbers, batched) in enumerate(groups):
        if batched:
            with_final = g == len(groups) - 1
            out = _iteration_batched(
                run, policy, best, iteration, boundary, report, numbers, with_final
            )
        else:
            out = _iteration_sequential(run, policy, best, iteration, boundary, report, numbers)
        recs, best, after, final, more = out
        records += recs
        extra.add(more)
        if recs and recs[-1].accepted:
            return records, best, after, None, extra
    return records, best, best, final, extra


def _iteration_sequential(run, policy, best, iteration, boundary, report, numbers):
    """Attempts ``numbers`` one by one, stopping at the first improving one.

    Returns ``(records, perf(π_k), perf(π_{k+1}), final evaluation or None, extra work)``.
    """
    if best is None:  # π0's perf, before the first attempt
        best = run.evaluate([policy], [run.acceptance_generator()])[0]
    records: list[AttemptRecord] = []
    for number in numbers:
        t0 = time.perf_counter()
        attempt = run.probes(policy, iteration, number, boundary)
        run.rollouts(policy, [attempt], iteration)
        run.improve(attempt)
        evaluation, accepted = None, False
        if attempt.candidate is not None:
            evaluation = run.evaluate([attempt.candidate], [run.acceptance_generator()])[0]
            accepted = run.score(evaluation) > run.score(best)
        rec = run.record(
            attempt, iteration, evaluation, accepted, time.perf_counter() - t0, boundary
        )
        records.append(rec)
        report(rec)
        if accepted:
            return records, best, evaluation, None, SpeculativeWork()
    return records, best, best, None, SpeculativeWork()


def _iteration_batched(run, policy, best, iteration, boundary, report, numbers, with_final):
    """Attempts ``numbers`` as one batch; the first improving one in attempt order is accepted.

    π0's perf (first iteration) and, with ``with_final``, π_k's final evaluation (in case no
    attempt improves) ride in the same evaluation loop as the candidates.
    """
    t0 = time.perf_counter()
    attempts = [run.probes(policy, iteration, number, boundary) for number in numbers]
    run.rollouts(policy, attempts, iteration)
    for a in attempts:
        run.improve(a)
    shared = run.acceptance_generator()  # one generator object = the same episodes for all
    first = 1 if best is None else 0  # π0's perf rides along in the first iteration
    candidates = [a.candidate for a in attempts if a.candidate]
    members = ([policy] if best is None else []) + candidates
    gens = [shared] * len(members)
    if with_final:
        members, gens = members + [policy], gens + [run.final_generator()]
    if members:
        evaluations, transitions = run.evaluate_blocks(
            members, gens, _stop_rule(run, best, first, len(candidates), with_final)
        )
    else:  # no attempt gave training data, and π_k's perf is known: nothing to evaluate
        evaluations, transitions = [], 0
    final = evaluations.pop() if with_final else None
    if best is None:
        best = evaluations.pop(0)
    by_attempt = iter(evaluations)
    results = [(a, next(by_attempt) if a.candidate else None) for a in attempts]
    accepted_at = None
    for i, (a, e) in enumerate(results):
        if a.candidate is not None and e is None:  # stopped: a candidate before it is better
            raise RuntimeError("internal error: an attempt needed for acceptance was stopped")
        if e is not None and run.score(e) > run.score(best):
            accepted_at = i
            break
    ran = len(results) if accepted_at is None else accepted_at + 1
    seconds = (time.perf_counter() - t0) / ran  # the batch's time, over the attempts it counts
    records = []
    for i, (a, e) in enumerate(results[:ran]):
        rec = run.record(a, iteration, e, i == accepted_at, seconds, boundary)
        records.append(rec)
        report(rec)
    extra = SpeculativeWork()
    for a, _ in results[ran:]:
        extra.attempts += 1
        extra.rollouts += a.estimate.rollouts
        extra.simulation_steps += a.estimate.simulation_steps
    # every evaluation transition that the sequential definition would not have spent
    needed = sum(r.evaluation_steps for r in records) + (0 if first == 0 else best.steps)
    needed += final.steps if accepted_at is None and final is not None else 0
    extra.evaluation_steps = transitions - needed
    if accepted_at is not None:
        return records, best, results[accepted_at][1], None, extra
    return records, best, best, final, extra


def _stop_rule(
    run: _Run, best: Evaluation | None, first: int, n_candidates: int, with_final: bool = True
):
    """When to stop evaluating candidates of a batched iteration early.

    Once some candidate is sure to beat perf(π_k), the first accepted attempt is at or
    before it: the candidates after it and π_k's final evaluation cannot matter any more.
    Sure means: with return acceptance, its lowest reachable mean return is above π_k's
    highest; with success acceptance on a goal domain, its lowest reachable success rate is
    above π_k's highest. Members are ``[π0 (first iteration only)] + candidates +
    [π_k final (when with_final)]``.
    """
    acceptance = run.config.acceptance
    if acceptance == "return" and run.domain.reward_range is None:
        return None
    if acceptance == "success" and not run.domain.termination_is_success:
        return None  # survival: success is only known at the last step
    final = first + n_candidates
    # the bounds are sums in the domain's dtype: stay far above their rounding
    tolerance = max(1e-9, 1e3 * torch.finfo(run.domain.dtype).eps)

    def rule(bounds) -> list[int]:
        if acceptance == "return":
            best_high = bounds[0].return_high if best is None else best.mean_return
            lows = [b.return_low for b in bounds]
        else:
            best_high = bounds[0].success_high if best is None else best.success_rate
            lows = [b.success_low for b in bounds]
        margin = tolerance * (1.0 + abs(best_high))  # far above the rounding of a mean
        for m in range(first, final):
            if lows[m] > best_high + margin:
                return [*range(m + 1, final)] + ([final] if with_final else [])
        return []

    return rule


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
        Seeds π0, the simulator noise, the probes and the evaluations (one independent
        stream each, per iteration and attempt where it applies).
    progress : bool or callable
        True prints one line per attempt to stderr; a callable receives each record.

    Returns
    -------
    RunOutcome
    """
    report = _reporter(progress, domain.termination_is_success)
    run = _Run(domain, config, seed)
    policy: Policy = RandomGridPolicy(
        domain, run.streams.seed_of("initial_policy"), config.initial_resolution
    )
    history: list[AttemptRecord] = []
    speculative = SpeculativeWork()
    best: Evaluation | None = None  # perf(π_k)
    initial: Evaluation | None = None
    final: Evaluation | None = None
    iteration, stopped_by = 0, "no improvement"
    while True:
        if iteration >= config.max_iterations:
            stopped_by = "max_iterations"
            warnings.warn(
                f"stopped after max_iterations={config.max_iterations} improvements",
                stacklevel=2,
            )
            break
        boundary = _boundary(run, policy)
        records, before, best, final, extra = _iteration(
            run, policy, best, iteration + 1, boundary, report
        )
        initial = before if initial is None else initial  # π0's perf, from the first one
        history += records
        speculative.add(extra)
        if not records or not records[-1].accepted:
            break
        policy = records[-1].candidate
        iteration += 1
    if final is None:
        final = run.evaluate([policy], [run.final_generator()])[0]
    quiet = final
    if domain.noise_std > 0:
        quiet = run.evaluate_noise_free(policy, run.final_generator())
    return RunOutcome(policy, initial, final, quiet, history, iteration, stopped_by, speculative)


def config_fields() -> tuple[str, ...]:
    """Names of the :class:`Config` fields.

    Returns
    -------
    tuple of str
    """
    return tuple(f.name for f in dataclasses.fields(Config))
