"""The user-facing entry point: :func:`fit` and :class:`FitResult`."""

from __future__ import annotations

import os
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._batching import estimate_memory
from torchdrcpi._limits import check_memory
from torchdrcpi._platform import describe as describe_platform
from torchdrcpi._progress import format_performance
from torchdrcpi.algorithms import policy_iteration
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.policies import Policy
from torchdrcpi.presets import (  # re-exported: the names tests and docs use from here
    LIBRARY_DEFAULTS,
    PAPER_ALIASES,
    RECIPES,
    domain_defaults,
    resolve_config,
    with_task_settings,
)
from torchdrcpi.records import AttemptRecord, SpeculativeWork
from torchdrcpi.threads import check_threads, thread_policy

__all__ = [
    "LIBRARY_DEFAULTS",
    "PAPER_ALIASES",
    "RECIPES",
    "FitResult",
    "PoorPolicyWarning",
    "domain_defaults",
    "fit",
    "load_result",
    "poor_success",
    "resolve_config",
    "with_task_settings",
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
    """What :func:`fit` learned and what it cost.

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
    speculative : SpeculativeWork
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
        ``"no improvement"`` (the algorithm's own stop) or ``"max_iterations"``.
    kept_run : int
        With ``best_of > 1`` (a :class:`~torchdrcpi.config.Config` field): which run was kept
        (0 is the seed's own); the history, counts and evaluations above are that run's.
    run_selection : tuple of Evaluation
        With ``best_of > 1``: every run's final policy on the shared episodes that chose
        between them, in run order; empty with one run.
    other_runs : SpeculativeWork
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
    speculative: SpeculativeWork
    wall_time_s: float
    evaluation: Evaluation
    initial_evaluation: Evaluation
    stopped_by: str
    evaluation_noise_free: Evaluation
    kept_run: int = 0
    run_selection: tuple[Evaluation, ...] = ()
    other_runs: SpeculativeWork = field(default_factory=SpeculativeWork)
    platform: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        """A few readable lines: what ran, what it cost, how good the policy is.

        ``fit`` prints them already when ``progress=True``; ``print(result)`` shows them too.

        Returns
        -------
        str
        """
        c, e, q = self.config, self.evaluation, self.evaluation_noise_free
        lines = [
            f"{c.algorithm.upper()} on {self.domain.name} ({c.kernel} kernel, seed "
            f"{self.seed}): stopped by {self.stopped_by}",
            f"  iterations {self.iterations}, attempts {self.attempts}, "
            f"rollouts {self.rollouts:,}, simulation steps {self.simulation_steps:,}",
            f"  wall time {self.wall_time_s:.1f} s, evaluation steps {self.evaluation_steps:,}",
        ]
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
                f"  kept run {self.kept_run + 1} of {len(self.run_selection)} (mean returns on "
                f"{self.run_selection[0].episodes} shared episodes: {returns}); the other "
                f"runs and the choice: simulation steps {o.simulation_steps:,}, evaluation "
                f"steps {o.evaluation_steps:,}"
            )
        return "\n".join(lines)

    @property
    def _label(self) -> str:
        """The figures' title for this run."""
        c = self.config
        return f"{c.algorithm.upper()} on {self.domain.name} ({c.kernel}), seed {self.seed}"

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
        from torchdrcpi._result_file import save_result

        save_result(self, path)

    def __str__(self) -> str:
        return self.summary()

    def __repr__(self) -> str:
        # the summary, and what else there is to look at: no tensors
        return (
            f"FitResult(\n{self.summary()}\n  history: {len(self.history)} AttemptRecord "
            f"(result.history), policy: {type(self.policy).__name__}\n)"
        )


def fit(
    domain: str | Domain = "mountain_car",
    *,
    algorithm: str = "drcpi",
    kernel: str = "rbf",
    seed: int = 0,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = None,
    progress: bool | Callable[[AttemptRecord], None] = True,
    threads: int | None = None,
    domain_params: dict[str, Any] | None = None,
    **params: Any,
) -> FitResult:
    """Learn a policy with DRCPI (default) or RCPI, with the paper's parameters.

    Parameters
    ----------
    domain : str or Domain
        A registered name (see :func:`torchdrcpi.domains.available`), a gymnasium id of
        :mod:`torchdrcpi.domains.gym_ids` (``"MountainCar-v0"``, ``"Acrobot-v1"``,
        ``"CartPole-v1"``: the domain configured as that environment, with the task's
        settings; ``domain_params`` and ``**params`` replace them) or a domain object.
    algorithm : {"drcpi", "rcpi"}
    kernel : {"rbf", "poly"}
    seed : int
        Makes the run reproducible: π0, noise, probes and evaluation all derive from it
        (any non-negative integer; streams come from :class:`numpy.random.SeedSequence`).
    device, dtype :
        For a domain given by name (default CPU, float64; ``dtype`` also as ``"float32"`` /
        ``"float64"``). A domain object carries its own. A device this machine does not
        have is refused with the list of those it has.
    progress : bool, None or callable
        Print one line per attempt (default), or pass each :class:`AttemptRecord` to a
        callable; False or None: nothing.
    threads : int, optional
        torch intra-op threads during the run on a CPU device; default 1 (see
        :func:`torchdrcpi.threads.thread_policy`: one thread is as fast on a quiet machine
        and does not collapse on a busy one). The caller's setting is restored afterwards.
    domain_params : dict, optional
        Parameters of the simulator, for a domain given by name: fields of its parameter
        dataclass (e.g. ``{"noise_std": 0.0}``, ``{"variant": "book"}``; see
        :func:`torchdrcpi.domains.make`).
    **params :
        Any :class:`~torchdrcpi.config.Config` field (``attempts``, ``n_rollouts``,
        ``horizon``, ``epsilon``, ``C``, ``kernel_gamma``, ``degree``, ``n_uniform``,
        ``n_directed``, ``dominance``, ``acceptance``, ``max_iterations``, ...) or the paper's
        letters ``L, K, H, U, M, beta, r, d``; and ``recipe="paper"`` for the paper's
        method exactly, without the library's measured departures (see
        :func:`domain_defaults`).

    Returns
    -------
    FitResult
        The final policy, its evaluation and the run's history; with ``progress=True``
        its summary has already been printed.

    Raises
    ------
    TypeError, ValueError
        Before any work: a bad domain, device, dtype, seed, ``progress``, ``threads`` or
        parameter, or sizes whose memory estimate (:func:`estimate_memory`) exceeds the
        memory available on the device. During the run: a ``ValueError`` from the SVM
        solver (e.g. an overflowing kernel), with the message naming it.

    Examples
    --------
    >>> import torchdrcpi
    >>> result = torchdrcpi.fit("pendulum", progress=False)  # doctest: +SKIP
    >>> result.evaluation.success_rate  # doctest: +SKIP
    """
    dtype = None if dtype is None else v.dtype(dtype)
    if domain_params is not None and not isinstance(domain_params, dict):
        raise TypeError(f"domain_params must be a dict, got {type(domain_params).__name__}")
    task = gym_ids.get(domain)
    if task is not None:  # a gymnasium id: its domain, configured as the environment
        domain, domain_params = task.domain, {**dict(task.domain_params), **(domain_params or {})}
        params = with_task_settings(task, params)
    domain_obj = _domain(domain, device, dtype, domain_params)
    seed = v.seed(seed)
    v.progress(progress)
    check_threads(threads)
    config = resolve_config(domain_obj, algorithm, kernel, params)
    result = _run(domain_obj, config, seed=seed, progress=progress, threads=threads)
    if progress is True:
        print(result.summary(), flush=True)
    _warn_if_poor(result)
    return result


def _domain(
    domain: Any, device: Any, dtype: torch.dtype | None, domain_params: dict | None
) -> Domain:
    """The domain ``fit`` runs on: built from a registered name, or the object given."""
    if isinstance(domain, str):
        return domains.make(domain, device=device, dtype=dtype, **(domain_params or {}))
    if not isinstance(domain, Domain):
        raise TypeError(f"domain must be a name or a Domain, got {type(domain).__name__}")
    if domain_params:
        raise ValueError(
            "domain_params apply to a domain given by name; this one has its own "
            "(build it with the parameters you want)"
        )
    if device is not None or dtype is not None:
        raise ValueError("device/dtype apply to a domain given by name; this one has its own")
    return domain


def _run(
    domain: Domain,
    config: Config,
    *,
    seed: int,
    progress: bool | Callable[[AttemptRecord], None] | None,
    threads: int | None,
) -> FitResult:
    """The run of :func:`fit` once its domain is built, its config resolved and its
    arguments checked: a :class:`FitResult`, nothing printed, no warning."""
    check_memory(estimate_memory(domain, config), domain.device)
    t0 = time.perf_counter()
    with thread_policy(domain.device, threads):
        where = describe_platform(domain.device)  # inside: the fit's thread count
        outcome = policy_iteration(domain, config, seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    work = outcome.work()
    return FitResult(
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
        wall_time_s=wall,
        evaluation=outcome.final_evaluation,
        initial_evaluation=outcome.initial_evaluation,
        stopped_by=outcome.stopped_by,
        evaluation_noise_free=outcome.final_evaluation_noise_free,
        kept_run=outcome.kept_run,
        run_selection=outcome.selection,
        other_runs=outcome.other_runs,
        platform=where,
    )


POOR_SUCCESS = 0.5


class PoorPolicyWarning(UserWarning):
    """:func:`fit`'s policy succeeds in under half of its evaluation episodes (with the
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


def _warn_if_poor(result: FitResult) -> None:
    poor = poor_success(result)
    if poor is not None:
        warnings.warn(
            f"{poor}; try another seed, more rollouts (K=...), or the domain's defaults",
            PoorPolicyWarning,
            stacklevel=3,
        )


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
    from torchdrcpi._result_file import read_result

    return read_result(path, domain=domain, device=device)
