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

import dataclasses
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field

import torch

from torchdrcpi import _attempt as step
from torchdrcpi._attempt import Report, RunContext
from torchdrcpi._batching import GroupOutcome, run_batched, schedule
from torchdrcpi._progress import Progress, reporter
from torchdrcpi._streams import Streams
from torchdrcpi.acceptance import StopRule, keep_best
from torchdrcpi.boundary import BoundaryProjections
from torchdrcpi.config import Config
from torchdrcpi.critic import Truncation
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation, Stopped
from torchdrcpi.policies import Policy, RandomGridPolicy
from torchdrcpi.records import AttemptRecord, RunOutcome, WorkCount

__all__ = [
    "IterationOutcome",
    "attempts_one_by_one",
    "iteration",
    "policy_iteration",
    "run",
    "run_seed",
]


def policy_iteration(
    domain: Domain,
    config: Config,
    *,
    seed: int = 0,
    progress: bool | int | Callable[[AttemptRecord], None] | None = False,
    stop: Callable[[], bool] | None = None,
    units: Callable[[AttemptRecord], str | None] | None = None,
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
    progress : bool, int, None or callable
        True or 1 prints a line per iteration to stderr (with the budgets and an estimate
        of the time left), 2 a line per attempt too; a callable receives each record.
    stop : callable, optional
        Asked at the loop's safe points (after perf(π0), after every attempt or batch of
        attempts, between iterations): once it returns True the run ends there, with the
        best policy accepted so far, ``stopped_by="interrupted"``; with ``best_of`` the
        runs not started yet are not run.
    units : callable, optional
        An accepted attempt's record → text (or None), added to the progress line of its
        iteration (a fit by gymnasium id: its episode reward).

    Returns
    -------
    RunOutcome
    """
    goal = domain.termination_is_success
    if config.best_of == 1:
        ctx = RunContext.of(domain, config, seed)
        return run(ctx, reporter(progress, goal, config=config, units=units), stop)
    outcomes = []
    for r in range(config.best_of):
        ctx = RunContext.of(domain, config, run_seed(seed, r, domain.device))
        prefix = f"run {r + 1}/{config.best_of} "
        report = reporter(progress, goal, prefix, config=config, units=units)
        outcomes.append(run(ctx, report, stop))
        if outcomes[-1].stopped_by == "interrupted":
            break  # the runs not started are not run
    if outcomes[-1].stopped_by != "interrupted":
        return keep_best(RunContext.of(domain, config, seed).judge, outcomes)
    # interrupted: the runs done are compared (none to compare with after the first)
    best = (
        outcomes[0]
        if len(outcomes) == 1
        else keep_best(RunContext.of(domain, config, seed).judge, outcomes)
    )
    return dataclasses.replace(best, stopped_by="interrupted")


def run_seed(seed: int, r: int, device: torch.device) -> int:
    """The seed of run ``r`` of ``best_of`` independent runs (run 0: the fit's own).

    Parameters
    ----------
    seed : int
        The fit's seed.
    r : int
        The run, from 0.
    device : torch.device
        The domain's device (its streams').

    Returns
    -------
    int
    """
    return seed if r == 0 else Streams(seed, device).seed_of("runs", r)


def run(
    ctx: RunContext, report: Report | Progress, stop: Callable[[], bool] | None = None
) -> RunOutcome:
    """One run of the loop from the π0 of its seed.

    Parameters
    ----------
    ctx : RunContext
    report : callable or Progress
        Receives every attempt's record (a :class:`~torchdrcpi._progress.Progress` also
        the run's milestones).
    stop : callable, optional
        See :func:`policy_iteration`.

    Returns
    -------
    RunOutcome
    """
    hooks = report if isinstance(report, Progress) else reporter(report)
    stop = stop or _never
    config, judge = ctx.config, ctx.judge
    policy: Policy = RandomGridPolicy(
        ctx.domain, ctx.streams.seed_of("initial_policy"), config.initial_resolution
    )
    t0 = time.perf_counter()
    initial = current = judge.current(policy)  # perf(π0)
    hooks.started(initial, time.perf_counter() - t0)
    history: list[AttemptRecord] = []
    speculative = WorkCount()
    restarts_left = config.restarts
    final: Evaluation | None = None  # π_k on fresh episodes, if an iteration measured it
    k, stopped_by = 0, "no improvement"
    while True:
        if stop():  # before any policy is learnt, π0 is the result
            stopped_by = "interrupted"
            break
        if k >= config.max_iterations:
            stopped_by = "max_iterations"
            warnings.warn(
                f"stopped after max_iterations={config.max_iterations} improvements",
                stacklevel=3,  # the caller of policy_iteration
            )
            break
        hooks.iteration_started(k + 1, restarts_left, _may_restart(ctx, current, restarts_left))
        out = iteration(ctx, policy, current, k + 1, restarts_left, hooks.attempt, stop)
        history += out.records
        speculative.add(out.extra)
        restarts_left -= out.restarts_used
        if out.accepted is None:  # no attempt improved: π_k is the result
            hooks.iteration_ended(k + 1, out.records, None, restarts_left, False)
            final = out.final
            stopped_by = "interrupted" if out.interrupted else stopped_by
            break
        assert out.accepted.candidate is not None and out.accepted.evaluation is not None
        policy, current = out.accepted.candidate, out.accepted.evaluation
        next_restarts = _may_restart(ctx, current, restarts_left)
        hooks.iteration_ended(k + 1, out.records, out.accepted, restarts_left, next_restarts)
        k += 1
    hooks.finished(stopped_by)
    evaluation, noise_free = judge.final(policy, final)
    return RunOutcome(policy, initial, evaluation, noise_free, history, k, stopped_by, speculative)


def _never() -> bool:
    return False


def _may_restart(ctx: RunContext, current: Evaluation, restarts_left: int) -> bool:
    """Whether an iteration from π_k (``current``: perf(π_k)) that improves nothing in
    its L attempts goes on with restarts (the rule :func:`iteration` applies)."""
    c = ctx.config
    return restarts_left > 0 and (c.keep_improving or ctx.judge.poor(current))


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
    interrupted : bool
        The run's ``stop`` asked to end before an attempt improved.
    """

    records: list[AttemptRecord]
    accepted: AttemptRecord | None
    final: Evaluation | None = None
    extra: WorkCount = field(default_factory=WorkCount)
    restarts_used: int = 0
    interrupted: bool = False


def iteration(
    ctx: RunContext,
    policy: Policy,
    current: Evaluation,
    k: int,
    restarts_left: int,
    report: Report,
    stop: Callable[[], bool] | None = None,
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
    stop : callable, optional
        Asked after every attempt (or batch): True ends the iteration there, without an
        improvement, ``interrupted``.

    Returns
    -------
    IterationOutcome
    """
    stop = stop or _never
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
                ctx, policy, k, boundary, numbers, current, report, truncation, stop
            )
        records += out.records
        extra.add(out.extra)
        if out.accepted is not None:
            _count_critic(records, critic_transitions)
            return IterationOutcome(records, out.accepted, None, extra)
        final = out.final if group.batched else final
        if stop():  # a safe point: between attempts, after a batch
            _count_critic(records, critic_transitions)
            return IterationOutcome(records, None, final, extra, interrupted=True)
    c = ctx.config
    if not _may_restart(ctx, current, restarts_left):
        _count_critic(records, critic_transitions)
        return IterationOutcome(records, None, final, extra)
    first = c.attempts + 1
    numbers = tuple(range(first, first + restarts_left))
    out = attempts_one_by_one(ctx, policy, k, boundary, numbers, current, report, truncation, stop)
    records += out.records
    _count_critic(records, critic_transitions)
    if out.accepted is not None and final is not None:
        extra.evaluation_steps += final.total_steps  # π_k's final evaluation, for nothing
        final = None
    interrupted = out.accepted is None and stop()
    return IterationOutcome(records, out.accepted, final, extra, len(out.records), interrupted)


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
    stop: Callable[[], bool] | None = None,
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
    stop : callable, optional
        Asked after every attempt that did not improve: True ends the group there.

    Returns
    -------
    GroupOutcome
    """
    stop = stop or _never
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
        if stop():
            break
    return GroupOutcome(records, None)
