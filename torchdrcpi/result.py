"""What :func:`~torchdrcpi.fit` returns: :class:`FitResult`, its file, its poor-policy check.

:class:`FitResult` is built from the loop's :class:`~torchdrcpi.records.RunOutcome` by
:meth:`FitResult.from_outcome`; :meth:`FitResult.save` and :func:`load_result` write and
read it through the result-file codec (``_result_file``, which knows no result class).
:func:`poor_success` tells when the final policy is poor, and :class:`PoorPolicyWarning`
is the warning ``fit`` gives then.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from torchdrcpi._gym_units import format_episode_reward, mean_std
from torchdrcpi._progress import format_performance
from torchdrcpi._result_file import read_result, save_result
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.domains.gym_ids import GymTask
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import Policy
from torchdrcpi.records import AttemptRecord, RunOutcome, WorkCount

__all__ = [
    "POOR_SUCCESS",
    "FitResult",
    "PoorPolicyWarning",
    "load_result",
    "poor_policy_message",
    "poor_success",
]


# The figure methods of FitResult share their docstring, but for the function they call.
_FIGURE_DOC = """{summary}

See :func:`torchdrcpi.plotting.{function}`.

Parameters
----------
path : path-like, optional
    Also write the figure there.
**kwargs
    Passed to :func:`~torchdrcpi.plotting.{function}`{passed}.

Returns
-------
matplotlib.figure.Figure
"""


def _figure(function: str, summary: str, passed: str = "") -> Callable:
    def document(method: Callable) -> Callable:
        method.__doc__ = _FIGURE_DOC.format(summary=summary, function=function, passed=passed)
        return method

    return document


@dataclass
class FitResult:
    """What :func:`~torchdrcpi.fit` learned and what it cost.

    Attributes
    ----------
    policy : Policy
        The final policy (an :class:`~torchdrcpi.policies.SVMPolicy`, or π0, a
        :class:`~torchdrcpi.policies.RandomGridPolicy`, if no attempt ever improved on it).
    domain : Domain
    config : Config
    seed : int
    history : list of AttemptRecord
        One record per improvement attempt.
    iterations : int
        Accepted policy improvements.
    attempts, rollouts, simulation_steps : int
        Totals over the run; ``simulation_steps`` counts rollout transitions, and those of
        the episodes that draw visited probe states (``visited_fraction > 0``).
    evaluation_steps : int
        Transitions spent evaluating candidates (and π0) during the run.
    speculative : WorkCount
        Work done by batched iterations beyond the sequential definition's cost (the
        attempts after an accepted one); zero when no iteration was batched.
    wall_time_s : float
        Wall time of the whole run, final evaluation included.
    evaluation : Evaluation
        The final policy on fresh episodes from D (their own random stream, not the
        acceptance episodes), with the domain's control noise.
    evaluation_noise_free : Evaluation
        The same policy from the same initial states, on the domain without control
        noise (``noise_std = 0``): how it does where nothing shakes it, e.g. in
        gymnasium's deterministic environments. Equal to ``evaluation`` on a noise-free
        domain.
    initial_evaluation : Evaluation
        π0 under the acceptance evaluation.
    stopped_by : str
        ``"no improvement"`` (the algorithm's own stop), ``"max_iterations"``, or
        ``"interrupted"`` (Ctrl-C: the fit stopped at a safe point and this is what it had
        learned; see :func:`~torchdrcpi.fit`).
    kept_run : int
        With ``best_of > 1`` (a :class:`~torchdrcpi.config.Config` field): which run was kept
        (0 is the seed's own); the history, counts and evaluations above are that run's.
    run_selection : tuple of Evaluation
        With ``best_of > 1``: every run's final policy on the shared episodes that chose
        between them, in run order; empty with one run.
    other_runs : WorkCount
        The work of the runs not kept, and the selection's evaluation transitions; zero
        with one run. Total work is the counts above plus ``speculative`` plus this; the
        final evaluations (``evaluation``, ``evaluation_noise_free``, the other runs'
        final ones) are not counted in any of them.
    platform : dict of str to str
        Where the fit ran: the library's and torch's versions, the processor and the
        kernels torch picked for it, the thread count, the device (see
        :doc:`/devices`, "Reproducibility": a seed gives the same fit on the same
        platform, not necessarily on another processor). Empty for result files written
        before it was recorded.
    task_id : str or None
        The gymnasium id the fit ran (``fit("CartPole-v1")``), None for a built-in domain
        or a domain object (and in files written before it was recorded).
    episode_rewards : tuple of float
        With ``task_id``: gymnasium's episode reward of the final policy on each episode
        of ``evaluation_noise_free`` (the same initial states, no control noise, as
        gymnasium's environments are deterministic), each cut at the id's time limit:
        the plain sum of gymnasium's rewards, what SB3's ``evaluate_policy`` reports and
        ``reward_threshold`` is read against. Empty otherwise.
    """

    policy: Policy
    domain: Domain
    config: Config
    seed: int
    history: list[AttemptRecord]
    iterations: int
    attempts: int
    rollouts: int
    simulation_steps: int
    evaluation_steps: int
    speculative: WorkCount
    wall_time_s: float
    evaluation: Evaluation
    initial_evaluation: Evaluation
    stopped_by: str
    evaluation_noise_free: Evaluation
    kept_run: int = 0
    run_selection: tuple[Evaluation, ...] = ()
    other_runs: WorkCount = field(default_factory=WorkCount)
    platform: dict[str, str] = field(default_factory=dict)
    task_id: str | None = None
    episode_rewards: tuple[float, ...] = ()

    @property
    def task(self) -> GymTask | None:
        """GymTask or None: the gymnasium id's entry of
        :mod:`torchdrcpi.domains.gym_ids`, when the fit ran one."""
        return gym_ids.get(self.task_id)

    @property
    def mean_reward(self) -> float | None:
        """float or None: the mean of :attr:`episode_rewards` (gymnasium's units), None
        without a gymnasium id."""
        return mean_std(self.episode_rewards)[0] if self.episode_rewards else None

    @property
    def std_reward(self) -> float | None:
        """float or None: the standard deviation of :attr:`episode_rewards` (as SB3's
        ``evaluate_policy``), None without a gymnasium id."""
        return mean_std(self.episode_rewards)[1] if self.episode_rewards else None

    @classmethod
    def from_outcome(
        cls,
        outcome: RunOutcome,
        domain: Domain,
        config: Config,
        seed: int,
        wall_time_s: float,
        platform: dict[str, str],
    ) -> FitResult:
        """The result of a run: the loop's outcome, with what it ran on and what it cost.

        The fields keep their published names where the outcome's differ:
        ``evaluation``, ``evaluation_noise_free`` and ``run_selection`` are the outcome's
        ``final_evaluation``, ``final_evaluation_noise_free`` and ``selection``.

        Parameters
        ----------
        outcome : RunOutcome
            What :func:`~torchdrcpi.algorithms.policy_iteration` returned.
        domain : Domain
            The domain it ran on.
        config : Config
            The run's settings.
        seed : int
            The run's seed.
        wall_time_s : float
            Wall time of the whole run, final evaluation included.
        platform : dict of str to str
            Where it ran (:func:`torchdrcpi._platform.describe`).

        Returns
        -------
        FitResult
        """
        work = outcome.work()
        return cls(
            policy=outcome.policy,
            domain=domain,
            config=config,
            seed=seed,
            history=outcome.history,
            iterations=outcome.iterations,
            attempts=work.attempts,
            rollouts=work.rollouts,
            simulation_steps=work.simulation_steps,
            evaluation_steps=work.evaluation_steps,
            speculative=outcome.speculative,
            wall_time_s=wall_time_s,
            evaluation=outcome.final_evaluation,
            initial_evaluation=outcome.initial_evaluation,
            stopped_by=outcome.stopped_by,
            evaluation_noise_free=outcome.final_evaluation_noise_free,
            kept_run=outcome.kept_run,
            run_selection=outcome.selection,
            other_runs=outcome.other_runs,
            platform=platform,
        )

    def summary(self) -> str:
        """A few readable lines: what ran, what it cost, how good the policy is.

        ``fit`` prints them already when ``progress=True``; ``print(result)`` shows them too.

        Returns
        -------
        str
        """
        c, e, q = self.config, self.evaluation, self.evaluation_noise_free
        task = self.task
        if task is not None:
            on = f"{task.gym_id} ({self.domain.name} domain, {c.kernel} kernel"
        else:
            on = f"{self.domain.name} ({c.kernel} kernel"
        stopped = f"stopped by {self.stopped_by}"
        if self.stopped_by == "interrupted":
            stopped = "interrupted (Ctrl-C), the best policy learned so far"
        lines = [
            f"{c.algorithm.upper()} on {on}, seed {self.seed}): {stopped}",
            f"  iterations {self.iterations}, attempts {self.attempts}, "
            f"rollouts {self.rollouts:,}, simulation steps {self.simulation_steps:,}",
            f"  wall time {self.wall_time_s:.1f} s, evaluation steps {self.evaluation_steps:,}",
        ]
        if task is not None and self.episode_rewards:
            lines.append(
                "  in gymnasium's units (noise-free, as its environment): "
                f"{format_episode_reward(task, self.episode_rewards)}"
            )
        noisy = self.domain.noise_std > 0
        goal = self.domain.termination_is_success
        for label, ev in (("with noise", e), ("noise-free", q)) if noisy else (("", e),):
            where = f" {label}" if label else ""
            perf = format_performance(
                ev.success_rate, ev.mean_steps, ev.mean_return, goal, return_std=ev.std_return
            )
            lines.append(f"  final policy on {ev.episodes} episodes{where}: {perf}")
        if c.success_steps is not None:
            what = "reaching the goal within" if goal else "not failing during"
            lines.append(f"  (success: {what} {c.success_steps} steps)")
        if self.run_selection:
            returns = ", ".join(f"{e.mean_return:.4f}" for e in self.run_selection)
            o = self.other_runs
            lines.append(
                f"  kept run {self.kept_run + 1} of {len(self.run_selection)} (mean "
                f"discounted returns on "
                f"{self.run_selection[0].episodes} shared episodes: {returns}); the other "
                f"runs and the choice: simulation steps {o.simulation_steps:,}, evaluation "
                f"steps {o.evaluation_steps:,}"
            )
        return "\n".join(lines)

    @property
    def _label(self) -> str:
        """The figures' title for this run."""
        c = self.config
        on = self.domain.name if self.task_id is None else self.task_id
        return f"{c.algorithm.upper()} on {on} ({c.kernel}), seed {self.seed}"

    @_figure("plot_iterations", "Figures 1–2 for this run.")
    def plot(self, path=None, **kwargs):
        from torchdrcpi.plotting import plot_iterations

        kwargs = {"evaluation": self.evaluation, "label": self._label, **kwargs}
        return plot_iterations(self.history, self.policy, self.domain, path, **kwargs)

    @_figure(
        "plot_learning_curve",
        "Return and success of the current policy per iteration and vs rollouts.",
    )
    def plot_learning_curve(self, path=None, **kwargs):
        from torchdrcpi.plotting import plot_learning_curve

        kwargs = {"label": self._label, **kwargs}
        return plot_learning_curve(
            self.history,
            self.domain,
            path,
            initial_evaluation=self.initial_evaluation,
            evaluation=self.evaluation,
            **kwargs,
        )

    @_figure(
        "plot_trajectory",
        "The learned policy acting from D: state over time and the phase portrait.",
        " (``episodes``, ``max_steps``, ``seed``, ``noise``)",
    )
    def plot_trajectory(self, path=None, **kwargs):
        from torchdrcpi.plotting import plot_trajectory

        return plot_trajectory(self.policy, self.domain, path, **kwargs)

    @_figure(
        "plot_acrobot_swing",
        "The acrobot's arm swinging up under the learned policy: a strip of frames.",
        " (``frames``, ``max_steps``, ``seed``, ``noise``, ``gif`` for an animation)",
    )
    def plot_arm(self, path=None, **kwargs):
        from torchdrcpi.plotting import plot_acrobot_swing

        return plot_acrobot_swing(self.policy, self.domain, path, **kwargs)

    def save(self, path: str | os.PathLike) -> None:
        """Write the whole result (policy, history, config, evaluations) to ``path``.

        :func:`torchdrcpi.load_result` reads it back, to plot or compare later without
        refitting. The write is atomic and the file carries a checksum, as policy files do;
        it holds plain tensors and JSON only. The candidates of attempts that were not
        accepted are not stored (their ``candidate`` is None after loading).

        Parameters
        ----------
        path : str or os.PathLike
            Where to write, in an existing folder.

        Raises
        ------
        TypeError, ValueError
            ``path`` cannot be written (checked before anything is written).
        OSError
            The write failed; a previous file at ``path`` is untouched.
        """
        save_result(self, path)

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        # the summary, and what else there is to look at: no tensors
        return (
            f"FitResult(\n{self.summary()}\n  history: {len(self.history)} AttemptRecord "
            f"(result.history), policy: {type(self.policy).__name__}\n)"
        )


POOR_SUCCESS = 0.5


class PoorPolicyWarning(UserWarning):
    """:func:`~torchdrcpi.fit`'s policy succeeds in under half of its evaluation episodes (with the
    domain's noise, or without it)."""


def poor_success(result: FitResult) -> str | None:
    """What is poor about ``result``'s final policy, or None when it is not.

    Parameters
    ----------
    result : FitResult

    Returns
    -------
    str or None
        E.g. ``"the final policy succeeds in only 10% without noise"``.
    """
    n = result.evaluation.episodes
    rates = {f"of {n} episodes": result.evaluation.success_rate}
    if result.domain.noise_std > 0:
        rates = {
            f"of {n} episodes with noise": result.evaluation.success_rate,
            "without noise": result.evaluation_noise_free.success_rate,
        }
    poor = [f"{100 * r:.0f}% {how}" for how, r in rates.items() if r < POOR_SUCCESS]
    if not poor:
        return None
    what = "the random initial policy" if result.iterations == 0 else "the final policy"
    return f"{what} succeeds in only {' and '.join(poor)}"


def poor_policy_message(
    result: FitResult, seed: str = "seed", rollouts: str = "K=..."
) -> str | None:
    """The warning about ``result``'s poor final policy, with what to try; None if it is not.

    :func:`~torchdrcpi.fit` warns with it (a :class:`PoorPolicyWarning`), the command line
    prints it, naming its own options.

    Parameters
    ----------
    result : FitResult
    seed, rollouts : str
        How the caller's interface spells the seed and the rollouts per (state, action).

    Returns
    -------
    str or None
    """
    poor = poor_success(result)
    if poor is None:
        return None
    return f"{poor}; try another {seed}, more rollouts ({rollouts}), or the domain's defaults"


def _warn_if_poor(result: FitResult) -> None:
    message = poor_policy_message(result)
    if message is not None:
        # stacklevel 3: the warning points at the caller of fit, which calls this
        warnings.warn(message, PoorPolicyWarning, stacklevel=3)


def load_result(
    path: str | os.PathLike, *, domain: Domain | None = None, device: Any = None
) -> FitResult:
    """Read a :class:`FitResult` written by :meth:`FitResult.save`.

    The file is read with ``torch.load(weights_only=True)`` (no code runs), its checksum
    verified and every field checked before anything is built from it.

    Parameters
    ----------
    path : str or os.PathLike
        The file.
    domain : Domain, optional
        The domain to attach; required for a user-defined domain, otherwise rebuilt from
        the name and parameters stored in the file. The result computes on its device and
        in its dtype.
    device : optional
        Where to rebuild a registered domain (default: the CPU, whatever device the fit
        ran on; ``platform["device"]`` says which). Only without ``domain``.

    Returns
    -------
    FitResult
        The saved result; ``plot``, ``plot_learning_curve`` and ``summary`` work as on the
        original.

    Raises
    ------
    FileNotFoundError
        No such file.
    TypeError
        ``path`` is not a path, or ``domain`` is not a Domain.
    ValueError
        Both ``domain`` and ``device`` are given; the file is not a torchdrcpi result, is
        truncated, damaged or edited (checksum), has another format version, or a field is
        invalid; the message names the field.
    """
    return FitResult(**read_result(path, domain=domain, device=device))
