"""perf(π) and the acceptance test "perf(π') > perf(π_k)", with early rejection.

Every candidate of a run is evaluated on the *same* episodes (common random numbers: the
same initial states and noise, drawn from the run's ``"evaluation"`` stream), so that an
attempt is accepted for being better, not luckier; the final policy is evaluated on fresh
episodes (the ``"final"`` stream). :func:`score` orders evaluations under each acceptance
rule; :class:`StopRule` stops evaluating a candidate as soon as the outcome can no longer
change (without changing any decision); :func:`keep_best` chooses among independent runs
(``Config.best_of``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from torchdrcpi._streams import Streams
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Bounds, Evaluation, Stopped, _evaluate_blocks
from torchdrcpi.policies import Policy
from torchdrcpi.records import RunOutcome, WorkCount

__all__ = ["Judge", "StopRule", "keep_best", "score"]

# The stop rule runs after every this many evaluation steps: a stop comes up to 7 steps
# later than it could, for an eighth of the rule's Python cost per step.
_STOP_EVERY = 8


def score(evaluation: Evaluation, acceptance: str, termination_is_success: bool) -> tuple:
    """perf(π) as a tuple compared lexicographically (larger is better).

    Parameters
    ----------
    evaluation : Evaluation
    acceptance : {"return", "success", "robust"}
        See :class:`~torchdrcpi.config.Config`; ``"robust"`` reads the evaluation's
        ``noise_free`` part.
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
        return (evaluation.worse_success_rate, 0.5 * (evaluation.mean_return + quiet.mean_return))
    if termination_is_success:
        return (evaluation.success_rate, -evaluation.mean_steps, evaluation.mean_return)
    return (evaluation.success_rate, evaluation.mean_return)


@dataclass(frozen=True)
class Judge:
    """perf(π) for one run: its domain, its evaluation settings and its random streams.

    Attributes
    ----------
    domain : Domain
    config : Config
    streams : Streams
        The run's streams; each evaluation draws a fresh generator from them, so the same
        stream gives the same episodes whenever it is used.
    """

    domain: Domain
    config: Config
    streams: Streams

    @property
    def paired(self) -> bool:
        """bool: whether perf(π) runs each episode with the noise and without it."""
        return self.config.acceptance == "robust" and self.domain.noise_std > 0

    def acceptance_episodes(self) -> torch.Generator:
        """The generator of the episodes every candidate of the run is judged on.

        Returns
        -------
        torch.Generator
        """
        return self.streams.generator("evaluation")

    def final_episodes(self) -> torch.Generator:
        """The generator of the final policy's fresh episodes.

        Returns
        -------
        torch.Generator
        """
        return self.streams.generator("final")

    def evaluate(
        self,
        policies: Sequence[Policy],
        generators: Sequence[torch.Generator],
        stop_when: StopRule | None = None,
    ) -> tuple[list[Evaluation | Stopped], int]:
        """perf of ``policies`` in one batch, each on its generator's episodes.

        Parameters
        ----------
        policies : sequence of Policy
        generators : sequence of torch.Generator
            One per policy; the same generator object for several policies gives them the
            same episodes.
        stop_when : StopRule, optional
            Stops policies whose outcome can no longer matter.

        Returns
        -------
        evaluations : list of Evaluation or Stopped
        transitions : int
            Transitions simulated in all, stopped evaluations included.
        """
        c = self.config
        return _evaluate_blocks(
            self.domain,
            policies,
            c.evaluation_episodes,
            c.evaluation_steps,
            generators,
            stop_when,
            paired=self.paired,
            success_steps=c.success_steps,
            stop_every=_STOP_EVERY,
        )

    def current(self, policy: Policy) -> Evaluation:
        """perf(π_k) on the acceptance episodes (what a candidate must beat).

        Parameters
        ----------
        policy : Policy

        Returns
        -------
        Evaluation
        """
        evaluation = self.evaluate([policy], [self.acceptance_episodes()])[0][0]
        assert isinstance(evaluation, Evaluation)  # nothing stops it without a rule
        return evaluation

    def final(self, policy: Policy, evaluation: Evaluation | None) -> tuple[Evaluation, Evaluation]:
        """The final policy on fresh episodes, and on the same initial states without noise.

        Parameters
        ----------
        policy : Policy
        evaluation : Evaluation or None
            Its evaluation on the fresh episodes if it ran already (alongside the last
            candidates), else None.

        Returns
        -------
        evaluation, noise_free : Evaluation
        """
        if evaluation is None:
            fresh = self.evaluate([policy], [self.final_episodes()])[0][0]
            assert isinstance(fresh, Evaluation)  # nothing stops it without a rule
            evaluation = fresh
        quiet = evaluation if evaluation.noise_free is None else evaluation.noise_free
        if self.domain.noise_std > 0 and evaluation.noise_free is None:
            c = self.config
            quiet_domain = self.domain.without_noise()
            args = (c.evaluation_episodes, c.evaluation_steps, [self.final_episodes()])
            (alone,), _ = _evaluate_blocks(
                quiet_domain, [policy], *args, success_steps=c.success_steps
            )
            assert isinstance(alone, Evaluation)  # nothing stops it without a rule
            quiet = alone
        return evaluation, quiet

    def score(self, evaluation: Evaluation) -> tuple:
        """:func:`score` under the run's acceptance rule.

        Parameters
        ----------
        evaluation : Evaluation

        Returns
        -------
        tuple of float
        """
        return score(evaluation, self.config.acceptance, self.domain.termination_is_success)

    def improves(self, candidate: Evaluation | Stopped | None, current: Evaluation) -> bool:
        """The acceptance test perf(π') > perf(π_k); a candidate without data, or one whose
        evaluation was stopped as sure to lose, never passes.

        Parameters
        ----------
        candidate : Evaluation, Stopped or None
        current : Evaluation

        Returns
        -------
        bool
        """
        return isinstance(candidate, Evaluation) and self.score(candidate) > self.score(current)

    def poor(self, evaluation: Evaluation) -> bool:
        """Whether π_k's success (the worse of noisy and noise-free) is below the bar under
        which a failed iteration may spend the restart budget.

        Parameters
        ----------
        evaluation : Evaluation

        Returns
        -------
        bool
        """
        return evaluation.worse_success_rate < self.config.restart_below


class StopRule:
    """When to stop evaluating candidates early, without changing any decision.

    - A candidate sure to lose to perf(π_k), its highest reachable score below π_k's, is
      rejected there (:class:`~torchdrcpi.evaluation.Stopped`; its index joins
      :attr:`losers`). It depends on its own episodes and perf(π_k) only, so a candidate
      stops at the same step batched or alone.
    - Once some candidate is sure to beat perf(π_k), the first accepted attempt is at or
      before it: the candidates after it and π_k's final evaluation cannot matter any
      more. Sure means: with return acceptance, its lowest reachable mean return is above
      π_k's highest; with success acceptance on a goal domain, its lowest reachable success
      rate is above π_k's highest.

    Members are ``candidates + [π_k final (when with_final)]``; with paired evaluations
    blocks ``members + j`` are their noise-free twins, judged (and stopped) with them.

    Parameters
    ----------
    judge : Judge
    best : Evaluation
        perf(π_k).
    n_candidates : int
    with_final : bool
        Whether π_k's final evaluation is the last member.
    """

    def __init__(self, judge: Judge, best: Evaluation, n_candidates: int, with_final: bool):
        self.judge, self.best = judge, best
        self.final = n_candidates
        self.members = self.final + (1 if with_final else 0)
        self.with_final = with_final
        self.losers: set[int] = set()
        dom, config = judge.domain, judge.config
        # the bounds are sums in the domain's dtype: stay far above their rounding
        self.tolerance = max(1e-9, 1e3 * torch.finfo(dom.dtype).eps)
        # success rates are multiples of 1/E: half of that separates two of them
        self.half = 0.5 / config.evaluation_episodes
        self.robust = config.acceptance == "robust"
        self.acceptance = "success" if self.robust else config.acceptance
        # winners: with return acceptance the bounds need reward_range; success is only
        # known at the last step for survival domains
        self.winners = not (
            (self.acceptance == "return" and dom.reward_range is None)
            or (self.acceptance == "success" and not dom.termination_is_success)
        )
        # π_k's score, once: its success (the worse of the pair, or its only one) and the
        # return that breaks a tie in success (None: steps rank first, not bounded)
        self.best_success = best.worse_success_rate
        quiet = best.noise_free or best
        self.tie_return: float | None
        if self.robust:
            self.tie_return = 0.5 * (best.mean_return + quiet.mean_return)
        elif not dom.termination_is_success:
            self.tie_return = best.mean_return
        else:
            self.tie_return = None

    def _pairs(self, bounds: list[Bounds]) -> list[Bounds]:
        """One bound per member: a paired member's worse success and mean return of the
        two (robust acceptance's score)."""
        if not self.judge.paired:
            return bounds
        m = self.members
        return [
            Bounds(
                0.5 * (b.return_low + q.return_low),
                0.5 * (b.return_high + q.return_high),
                min(b.success_low, q.success_low),
                min(b.success_high, q.success_high),
            )
            for b, q in zip(bounds[:m], bounds[m:], strict=True)
        ]

    def _margin(self, value: float) -> float:
        return self.tolerance * (1.0 + abs(value))  # far above the rounding of a mean

    def _loses(self, b: Bounds) -> bool:
        """Whether no outcome within ``b`` can beat perf(π_k)."""
        if self.acceptance == "return":
            best = self.best.mean_return
            return b.return_high < best - self._margin(best)
        if b.success_high < self.best_success - self.half:
            return True
        if b.success_high > self.best_success + self.half or self.tie_return is None:
            return False
        # at most π_k's success: the return breaks the tie
        return b.return_high < self.tie_return - self._margin(self.tie_return)

    def _first_sure_winner(self, pairs: list[Bounds]) -> int | None:
        """The first candidate not rejected whose lowest reachable score beats π_k's."""
        if self.acceptance == "return":
            best_high, lows = self.best.mean_return, [b.return_low for b in pairs]
        else:
            best_high, lows = self.best_success, [b.success_low for b in pairs]
        margin = self._margin(best_high)
        for m in range(self.final):
            if m not in self.losers and lows[m] > best_high + margin:
                return m
        return None

    def __call__(self, bounds: list[Bounds]) -> list[int]:
        """The blocks to stop now, given every block's reachable bounds.

        Parameters
        ----------
        bounds : list of Bounds

        Returns
        -------
        list of int
        """
        pairs = self._pairs(bounds)
        stop = []
        for m in range(self.final):
            if m not in self.losers and self._loses(pairs[m]):
                self.losers.add(m)
                stop.append(m)
        winner = self._first_sure_winner(pairs) if self.winners else None
        if winner is not None:
            stop += [*range(winner + 1, self.final)] + ([self.final] if self.with_final else [])
        if self.judge.paired:
            stop += [self.members + j for j in stop]
        return stop


def keep_best(judge: Judge, outcomes: list[RunOutcome]) -> RunOutcome:
    """Of independent runs (``Config.best_of``), the one whose final policy scores best on
    one shared set of episodes (the first of equals), with every run's score and the other
    runs' work.

    Parameters
    ----------
    judge : Judge
        Of the first run's seed (the ``"selection"`` stream gives the shared episodes).
    outcomes : list of RunOutcome
        The runs, in run order.

    Returns
    -------
    RunOutcome
        The kept run, with ``kept_run``, ``selection`` and ``other_runs`` set.
    """
    shared = judge.streams.generator("selection")  # one generator object: the same episodes
    policies = [o.policy for o in outcomes]
    scores, transitions = judge.evaluate(policies, [shared] * len(policies))
    evaluations = [e for e in scores if isinstance(e, Evaluation)]
    kept = max(range(len(outcomes)), key=lambda i: judge.score(evaluations[i]))
    others = WorkCount(evaluation_steps=transitions)
    for i, o in enumerate(outcomes):
        if i != kept:
            others.add(o.work())
            others.add(o.speculative)
    best = outcomes[kept]
    return dataclasses.replace(best, kept_run=kept, selection=tuple(evaluations), other_runs=others)
