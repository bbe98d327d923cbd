"""What a run produced: one record per attempt, its work counts, the outcome."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from torch import Tensor

from torchdrcpi.boundary import BoundaryProjections
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import Policy, SVMPolicy

__all__ = ["AttemptRecord", "RunOutcome", "SpeculativeWork", "WorkCount"]


@dataclass
class AttemptRecord:
    """What one improvement attempt did.

    ``probe_kind`` is ``"uniform"``, ``"directed"``, ``"uniform-fallback"`` (DRCPI found no
    valid projection and probed uniformly), ``"uniform-recovery"`` (a DRCPI recovery
    attempt, :attr:`Config.recovery_attempts`) or ``"uniform-restart"`` (an attempt beyond
    the L of a failed iteration, :attr:`Config.restarts`). ``training_sizes`` holds
    (positives, negatives) per action; ``support_vectors`` the support-vector count per
    action of the candidate; ``evaluation`` is None when the probes gave no training data
    at all, or when the candidate's evaluation was stopped as soon as it could no longer
    beat π_k (``rejected_at``: the step it stopped at; ``evaluation_steps`` then counts the
    transitions it ran). ``iteration`` counts from 1, as ``attempt`` does. ``seconds`` is
    the attempt's wall time; in a batch of attempts, the batch's time shared equally by the
    attempts recorded from it.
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
    rejected_at: int | None = None

    def __repr__(self) -> str:
        # shapes, not tensors: a history of 30 attempts stays readable
        e = self.evaluation
        if e is not None:
            perf = f"<success {100 * e.success_rate:.3g}%, steps {e.mean_steps:.0f}>"
        elif self.rejected_at is not None:
            perf = f"<rejected at step {self.rejected_at}>"
        else:
            perf = "None"
        return (
            f"AttemptRecord(iteration={self.iteration}, attempt={self.attempt}, "
            f"probe_kind={self.probe_kind!r}, probe_states=<{list(self.probe_states.shape)}>, "
            f"training_sizes={self.training_sizes}, support_vectors={self.support_vectors}, "
            f"evaluation={perf}, accepted={self.accepted}, rollouts={self.rollouts}, "
            f"seconds={self.seconds:.2f})"
        )


@dataclass
class WorkCount:
    """A count of work: attempts, rollouts and transitions.

    What it counts depends on where it is: :attr:`RunOutcome.speculative` counts the work a
    batched iteration did beyond the sequential definition's, :attr:`RunOutcome.other_runs`
    the work of the runs that were not kept, :meth:`RunOutcome.work` the run's own.

    Attributes
    ----------
    attempts : int
    rollouts, simulation_steps : int
        Rollouts, and rollout transitions (with those spent drawing visited probe states).
    evaluation_steps : int
        Evaluation transitions.
    """

    attempts: int = 0
    rollouts: int = 0
    simulation_steps: int = 0
    evaluation_steps: int = 0

    def add(self, other: WorkCount) -> None:
        """Add ``other``'s counts to these.

        Parameters
        ----------
        other : WorkCount
        """
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))


#: The former name of :class:`WorkCount` (it counts more than speculative work).
SpeculativeWork = WorkCount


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
    speculative : WorkCount
        The work batched iterations did beyond the sequential definition's: the attempts
        after an iteration's accepted one (their rollouts, rollout transitions and
        evaluation transitions), and the final-policy evaluations run alongside iterations
        that then did improve; zero when no iteration was batched.
    kept_run : int
        Which of ``config.best_of`` independent runs this is (0 with one run).
    selection : tuple of Evaluation
        With several runs: each run's final policy on the shared selection episodes, in run
        order (empty with one run).
    other_runs : WorkCount
        The work of the runs not kept (their attempts, rollouts, rollout transitions and
        evaluation transitions, speculative work included; their final evaluations, like
        the kept run's, are not counted) and the selection's evaluation transitions; zero
        with one run.
    """

    policy: Policy
    initial_evaluation: Evaluation
    final_evaluation: Evaluation
    final_evaluation_noise_free: Evaluation
    history: list[AttemptRecord]
    iterations: int
    stopped_by: str
    speculative: WorkCount
    kept_run: int = 0
    selection: tuple[Evaluation, ...] = ()
    other_runs: WorkCount = field(default_factory=WorkCount)

    def work(self) -> WorkCount:
        """This run's counts as the sequential definition runs it: its attempts, their
        rollouts and rollout transitions, and the evaluation transitions (π0's included);
        neither ``speculative`` nor ``other_runs``.

        Returns
        -------
        WorkCount
        """
        h = self.history
        return WorkCount(
            attempts=len(h),
            rollouts=sum(r.rollouts for r in h),
            simulation_steps=sum(r.simulation_steps for r in h),
            evaluation_steps=self.initial_evaluation.total_steps
            + sum(r.evaluation_steps for r in h),
        )
