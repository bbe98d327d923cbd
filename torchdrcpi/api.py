"""The user-facing entry point: :func:`fit` (its result: :mod:`torchdrcpi.result`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import torch

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._batching import estimate_memory
from torchdrcpi._limits import check_memory
from torchdrcpi._platform import describe as describe_platform
from torchdrcpi.algorithms import policy_iteration
from torchdrcpi.config import Config
from torchdrcpi.domains import Domain, gym_ids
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
    return FitResult.from_outcome(outcome, domain, config, seed, wall, where)
