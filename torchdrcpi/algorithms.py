"""RCPI and DRCPI: one policy-iteration loop, two ways of choosing probe states.

::

    π_0 = random deterministic policy;  perf(π_0) on the acceptance episodes
    for k = 0, 1, ... (at most max_iterations):
        DRCPI, k > 0: project π_k's support vectors on its boundaries
        for attempt l = 1..L:
            S = probe states: U uniform (RCPI; DRCPI at k = 0) or M directed (DRCPI, k > 0)
            Q̂ from K rollouts of length H per (s, a) under π_k
            training sets by dominance, one-vs-rest SVM → π'
            if perf(π') > perf(π_k): π_{k+1} = π', next k
        (library) no attempt improved and π_k still poor: restart attempts with U uniform
            probes, one by one, from the run's budget, until one improves
        no attempt improved: stop
    return π_k, with perf(π_k) on fresh episodes (with and without the noise)

perf is measured by :class:`torchdrcpi.acceptance.Judge` from D. Every candidate is
evaluated on the *same* episodes (common random numbers: the same initial states and
noise), so an attempt is accepted for being better, not luckier; an evaluation stops as
soon as it cannot change the decision (:class:`~torchdrcpi.acceptance.StopRule`).

The loop below is the sequential definition. The attempts of one iteration depend only on
π_k, so by default some of them run as one batch (:attr:`Config.batch_attempts`,
:mod:`torchdrcpi._batching`): the same records and policies, with the batch's extra work
counted apart. Each attempt draws from its own random streams (derived from the seed, the
iteration and the attempt; :class:`torchdrcpi._streams.Streams`), so the outcome does not
depend on the batching.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

from torchdrcpi import _attempt as step
from torchdrcpi._attempt import Report, RunContext
from torchdrcpi._batching import GroupOutcome, run_batched, schedule
from torchdrcpi._progress import reporter
from torchdrcpi._streams import Streams
from torchdrcpi.acceptance import StopRule, keep_best
from torchdrcpi.boundary import BoundaryProjections
from torchdrcpi.config import Config
from torchdrcpi.critic import Truncation
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation, Stopped
from torchdrcpi.policies import Policy, RandomGridPolicy
from torchdrcpi.records import AttemptRecord, RunOutcome, WorkCount

__all__ = ["IterationOutcome", "attempts_one_by_one", "iteration", "policy_iteration", "run"]


def policy_iteration(
    domain: Domain,
    config: Config,
    *,
    seed: int = 0,
    progress: bool | Callable[[AttemptRecord], None] | None = False,
) -> RunOutcome:
    """Run RCPI or DRCPI (``config.algorithm``) on ``domain`` from a seeded π0.

    With ``config.best_of > 1``, that many independent runs, and the one whose final policy
    scores best on shared episodes (see :class:`~torchdrcpi.config.Config`).

    Parameters
    ----------
    domain : Domain
    config : Config
    seed : int
        Seeds π0, the simulator noise, the probes and the evaluations (one independent
        stream each, per iteration and attempt where it applies).
    progress : bool, None or callable
        True prints one line per attempt to stderr; a callable receives each record.

    Returns
    -------
    RunOutcome
    """
    goal = domain.termination_is_success
    if config.best_of == 1:
        return run(RunContext.of(domain, config, seed), reporter(progress, goal))
    streams = Streams(seed, domain.device)
    outcomes = []
    for r in range(config.best_of):
        report = reporter(progress, goal, f"run {r + 1}/{config.best_of} ")
        run_seed = seed if r == 0 else streams.seed_of("runs", r)
        outcomes.append(run(RunContext.of(domain, config, run_seed), report))
    return keep_best(RunContext.of(domain, config, seed).judge, outcomes)


def run(ctx: RunContext, report: Report) -> RunOutcome:
    """One run of the loop from the π0 of its seed.

    Parameters
    ----------
    ctx : RunContext
    report : callable
        Receives every attempt's record.

    Returns
    -------
    RunOutcome
    """
    config, judge = ctx.config, ctx.judge
    policy: Policy = RandomGridPolicy(
        ctx.domain, ctx.streams.seed_of("initial_policy"), config.initial_resolution
    )
    initial = current = judge.current(policy)  # perf(π0)
    history: list[AttemptRecord] = []
    speculative = WorkCount()
    restarts_left = config.restarts
    final: Evaluation | None = None  # π_k on fresh episodes, if an iteration measured it
    k, stopped_by = 0, "no improvement"
    while True:
        if k >= config.max_iterations:
            stopped_by = "max_iterations"
            warnings.warn(
                f"stopped after max_iterations={config.max_iterations} improvements",
                stacklevel=3,  # the caller of policy_iteration
            )
            break
        out = iteration(ctx, policy, current, k + 1, restarts_left, report)
        history += out.records
        speculative.add(out.extra)
        restarts_left -= out.restarts_used
        if out.accepted is None:  # no attempt improved: π_k is the result
            final = out.final
            break
        assert out.accepted.candidate is not None and out.accepted.evaluation is not None
        policy, current = out.accepted.candidate, out.accepted.evaluation
        k += 1
    evaluation, noise_free = judge.final(policy, final)
    return RunOutcome(policy, initial, evaluation, noise_free, history, k, stopped_by, speculative)


@dataclass(frozen=True)
class IterationOutcome:
    """What one iteration did.

    Attributes
    ----------
    records : list of AttemptRecord
        Its attempts, as the sequential definition runs them (up to the accepted one).
    accepted : AttemptRecord or None
        The first improving attempt; None when none improved (the run stops at π_k).
    final : Evaluation or None
        π_k on fresh episodes, when no attempt improved and it was evaluated alongside the
        candidates (None: the run evaluates it).
    extra : WorkCount
        Work of batched groups beyond the sequential definition's.
    restarts_used : int
        Restart attempts spent from the run's budget.
    """

    records: list[AttemptRecord]
    accepted: AttemptRecord | None
    final: Evaluation | None = None
    extra: WorkCount = field(default_factory=WorkCount)
    restarts_used: int = 0


def iteration(
    ctx: RunContext,
    policy: Policy,
    current: Evaluation,
    k: int,
    restarts_left: int,
    report: Report,
) -> IterationOutcome:
    """Iteration ``k``: the L attempts, until one improves on π_k; then, if none did while
    π_k is poor (or, with ``keep_improving``, at all), restart attempts from the budget.

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k.
    current : Evaluation
        perf(π_k).
    k : int
        The iteration, from 1.
    restarts_left : int
        What is left of the run's restart budget.
    report : callable

    Returns
    -------
    IterationOutcome
    """
    boundary = step.boundary(ctx, policy)
    truncation, critic_transitions = step.critic(ctx, policy, k)
    records: list[AttemptRecord] = []
    extra = WorkCount()
    final = None
    for group in schedule(ctx.config, boundary):
        if group.batched:
            out = run_batched(ctx, policy, k, boundary, group, current, report, truncation)
        else:
            numbers = group.numbers
            out = attempts_one_by_one(
                ctx, policy, k, boundary, numbers, current, report, truncation
            )
        records += out.records
        extra.add(out.extra)
        if out.accepted is not None:
            _count_critic(records, critic_transitions)
            return IterationOutcome(records, out.accepted, None, extra)
        final = out.final if group.batched else final
    c = ctx.config
    if restarts_left == 0 or not (c.keep_improving or ctx.judge.poor(current)):
        _count_critic(records, critic_transitions)
        return IterationOutcome(records, None, final, extra)
    first = c.attempts + 1
    numbers = tuple(range(first, first + restarts_left))
    out = attempts_one_by_one(ctx, policy, k, boundary, numbers, current, report, truncation)
    records += out.records
    _count_critic(records, critic_transitions)
    if out.accepted is not None and final is not None:
        extra.evaluation_steps += final.total_steps  # π_k's final evaluation, for nothing
        final = None
    return IterationOutcome(records, out.accepted, final, extra, len(out.records))


def _count_critic(records: list[AttemptRecord], transitions: int) -> None:
    """The critic's training episodes count in the iteration's first attempt (after its
    progress line was printed: the counts of the run are what they add up to)."""
    records[0].simulation_steps += transitions


def attempts_one_by_one(
    ctx: RunContext,
    policy: Policy,
    k: int,
    boundary: BoundaryProjections | None,
    numbers: tuple[int, ...],
    current: Evaluation,
    report: Report,
    truncation: Truncation | None = None,
) -> GroupOutcome:
    """The attempts ``numbers`` one at a time, stopping at the first improving one (the
    sequential definition; each candidate's evaluation stops once it cannot beat π_k).

    Parameters
    ----------
    ctx : RunContext
    policy : Policy
        π_k.
    k : int
        The iteration.
    boundary : BoundaryProjections or None
        π_k's boundary (DRCPI after π0).
    numbers : tuple of int
        The attempts (1..L; restarts continue after L).
    current : Evaluation
        perf(π_k).
    report : callable
    truncation : Truncation, optional
        The iteration's critic.

    Returns
    -------
    GroupOutcome
    """
    judge = ctx.judge
    records = []
    for number in numbers:
        t0 = time.perf_counter()
        attempt = step.attempt(ctx, policy, k, number, boundary, truncation)
        evaluation: Evaluation | Stopped | None = None
        if attempt.candidate is not None:  # π': perf(π') > perf(π_k)?
            rule = StopRule(judge, current, 1, with_final=False)
            episodes = [judge.acceptance_episodes()]
            evaluation = judge.evaluate([attempt.candidate], episodes, rule)[0][0]
        accepted = judge.improves(evaluation, current)
        seconds = time.perf_counter() - t0
        records.append(step.record(attempt, k, evaluation, accepted, seconds, boundary))
        report(records[-1])
        if accepted:
            return GroupOutcome(records, records[-1])
    return GroupOutcome(records, None)
