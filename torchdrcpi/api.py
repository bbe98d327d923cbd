"""The user-facing entry point: :func:`fit` (its result: :mod:`torchdrcpi.result`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._batching import estimate_memory
from torchdrcpi._gym_units import episode_rewards, mean_reward
from torchdrcpi._interrupt import stop_on_sigint
from torchdrcpi._limits import check_memory
from torchdrcpi._platform import describe as describe_platform
from torchdrcpi._progress import progress_level
from torchdrcpi.algorithms import policy_iteration, run_seed
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.domains.gym_ids import GymTask
from torchdrcpi.presets import (  # re-exported: the names tests and docs use from here
    LIBRARY_DEFAULTS,
    PAPER_ALIASES,
    RECIPES,
    domain_defaults,
    resolve_config,
    with_task_settings,
)
from torchdrcpi.records import AttemptRecord
from torchdrcpi.result import FitResult, PoorPolicyWarning, _warn_if_poor, load_result, poor_success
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


def fit(
    domain: str | Domain = "mountain_car",
    *,
    algorithm: str = "drcpi",
    kernel: str = "rbf",
    seed: int = 0,
    device: str | torch.device | None = None,
    dtype: torch.dtype | str | None = None,
    progress: bool | int | Callable[[AttemptRecord], None] | None = True,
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
    progress : bool, int, None or callable
        How much the fit tells on stderr while it runs. ``True`` or ``1`` (default): the
        budget (at most ``max_iterations`` iterations of L attempts, the restarts in
        reserve), π0's performance, then one line per iteration, each with an estimate of
        the time left if nothing more improves; where a person watches (a terminal,
        Jupyter) and tqdm is installed, a bar follows the attempts of the current
        iteration, elsewhere a line says how the iteration goes at most every 30 s. ``2``:
        one line per attempt too (attempt ``a`` of L, or restart ``r`` of the budget). ``0``,
        False or None: nothing. A callable receives each :class:`AttemptRecord` instead.
        With 1 or 2 the summary is printed at the end (stdout).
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
        The final policy, its evaluation and the run's history; with ``progress`` 1 or 2
        its summary has already been printed. A fit by gymnasium id also reports
        gymnasium's units: ``result.task_id`` and ``result.episode_rewards``, gymnasium's
        (undiscounted) episode reward of the final policy on the evaluation episodes.

    Notes
    -----
    Ctrl-C (SIGINT, in the main thread) stops the fit at the next safe point (after the
    current attempt or batch of attempts): ``fit`` returns what it learned so far, the
    best policy accepted, its history and its final evaluation, with
    ``stopped_by="interrupted"``. An interrupt before any policy improved on π0 (during
    perf(π0) or the first attempts) returns π0's result the same way. A second Ctrl-C
    raises :class:`KeyboardInterrupt` at once. The previous SIGINT handler is restored
    afterwards; a caller's own handler (or an ignored SIGINT) is left in charge.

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
    progress = v.progress(progress)
    check_threads(threads)
    config = resolve_config(domain_obj, algorithm, kernel, params)
    return fit_resolved(
        domain_obj, config, seed=seed, progress=progress, threads=threads, task=task
    )


def fit_resolved(
    domain: Domain,
    config: Config,
    *,
    seed: int,
    progress: bool | int | Callable[[AttemptRecord], None] | None,
    threads: int | None,
    task: GymTask | None = None,
) -> FitResult:
    """:func:`fit` once its arguments are checked, its domain built and its config
    resolved (the command line's entry): the run, its summary printed with ``progress``
    1 or 2, the poor-policy warning.

    Parameters
    ----------
    domain : Domain
    config : Config
    seed : int
    progress : bool, int, None or callable
        Checked (:func:`torchdrcpi._validate.progress`).
    threads : int or None
        Checked (:func:`torchdrcpi.threads.check_threads`).
    task : GymTask, optional
        The gymnasium id the domain was built for: the result speaks its units too.

    Returns
    -------
    FitResult
    """
    result = _run(domain, config, seed=seed, progress=progress, threads=threads, task=task)
    if progress_level(progress):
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
    progress: bool | int | Callable[[AttemptRecord], None] | None,
    threads: int | None,
    task: GymTask | None = None,
) -> FitResult:
    """The run of :func:`fit` once its domain is built, its config resolved and its
    arguments checked: a :class:`FitResult`, nothing printed, no warning. The first
    Ctrl-C stops it at a safe point (see :func:`fit`)."""
    check_memory(estimate_memory(domain, config), domain.device)
    units = None if task is None else _progress_units(task, domain, config)
    t0 = time.perf_counter()
    with thread_policy(domain.device, threads), stop_on_sigint() as stop:
        where = describe_platform(domain.device)  # inside: the fit's thread count
        outcome = policy_iteration(
            domain, config, seed=seed, progress=progress, stop=stop, units=units
        )
        rewards: tuple[float, ...] = ()
        if task is not None:  # gymnasium's units, on the final evaluation's episodes
            kept_seed = run_seed(seed, outcome.kept_run, domain.device)
            rewards = episode_rewards(task, domain, outcome.policy, config, kept_seed)
    wall = time.perf_counter() - t0
    result = FitResult.from_outcome(outcome, domain, config, seed, wall, where)
    if task is not None:
        result.task_id, result.episode_rewards = task.gym_id, rewards
    return result


def _progress_units(
    task: GymTask, domain: Domain, config: Config
) -> Callable[[AttemptRecord], str | None]:
    """An accepted attempt's record → gymnasium's mean episode reward, from its own
    noise-free evaluation (nothing run again), for the progress lines; None where that
    evaluation does not fix it."""
    goal = domain.termination_is_success

    def shown(record: AttemptRecord) -> str | None:
        e = record.evaluation
        quiet = e.noise_free if e is not None and domain.noise_std > 0 else e
        mean = None if quiet is None else mean_reward(task, quiet, config, goal)
        if mean is None:
            return None
        return (
            f"episode reward {mean:.1f} on average, noise-free ({task.gym_id}, reward "
            f"threshold {task.reward_threshold:g})"
        )

    return shown
