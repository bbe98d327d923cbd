"""The user-facing entry point: :func:`fit` (its result: :mod:`torchdrcpi.result`)."""

from __future__ import annotations

import numbers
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
from torchdrcpi.config import Config, config_fields
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.records import AttemptRecord
from torchdrcpi.result import FitResult as FitResult
from torchdrcpi.result import PoorPolicyWarning as PoorPolicyWarning
from torchdrcpi.result import _warn_if_poor
from torchdrcpi.result import load_result as load_result
from torchdrcpi.result import poor_success as poor_success
from torchdrcpi.threads import check_threads, thread_policy

# Where the library's defaults depart from the paper on every domain (each measured:
# docs/beyond_the_paper.md, docs/results.md); domains add their own
# (:attr:`~torchdrcpi.domains.Domain.recommended_settings`). ``recipe="paper"`` drops them.
# - acceptance "robust": a candidate is judged with and without the control noise on the
#   same episodes, and must not lose success on the worse of the two;
# - restarts: a failed iteration of a still-poor policy (success under 95%, the worse of
#   the two) tries further uniform attempts, up to 8 in a run, instead of stopping.
LIBRARY_DEFAULTS: dict[str, Any] = {"acceptance": "robust", "restarts": 8, "restart_below": 0.95}
RECIPES = ("library", "paper")


def domain_defaults(
    domain: str | Domain | type[Domain], algorithm: str, recipe: str = "library"
) -> dict:
    """The defaults ``fit`` uses for a domain: the paper's, plus the library's departures.

    Parameters
    ----------
    domain : str, Domain or Domain subclass
        A registered name, or the domain (its class attributes
        :attr:`~torchdrcpi.domains.Domain.paper_settings` and
        :attr:`~torchdrcpi.domains.Domain.recommended_settings` decide).
    algorithm : {"rcpi", "drcpi"}
    recipe : {"library", "paper"}
        ``"paper"`` gives the paper's parameters only.

    Returns
    -------
    dict
        :class:`~torchdrcpi.config.Config` field values.
    """
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; allowed: {RECIPES}")
    cls = domains.domain_class(domain) if isinstance(domain, str) else domain
    out = dict(cls.paper_settings)
    if recipe == "library":
        out.update(LIBRARY_DEFAULTS)
        out.update(cls.recommended_settings.get("all", {}))
        out.update(cls.recommended_settings.get(algorithm, {}))
    return out


# The paper's letters, accepted as aliases of the descriptive names.
PAPER_ALIASES = {
    "L": "attempts",
    "K": "n_rollouts",
    "H": "horizon",
    "U": "n_uniform",
    "M": "n_directed",
    "beta": "kernel_gamma",
    "r": "coef0",
    "d": "degree",
}

DTYPES = v.FLOAT_DTYPES  # the dtype names fit accepts (kept under its former name)


def resolve_config(
    domain: str | Domain | type[Domain], algorithm: str, kernel: str, params: dict
) -> Config:
    """The defaults for ``domain`` (:func:`domain_defaults`), overridden by ``params``.

    Parameters
    ----------
    domain : str, Domain or Domain subclass
        Selects the per-domain defaults (a registered name, or the domain itself).
    algorithm : {"drcpi", "rcpi"}
        The algorithm.
    kernel : {"rbf", "poly"}
        The SVM kernel.
    params : dict
        :class:`~torchdrcpi.config.Config` fields or the paper's letters, and
        optionally ``recipe`` (``"library"`` or ``"paper"``).

    Returns
    -------
    Config

    Raises
    ------
    ValueError
        For an unknown parameter or one given twice (by name and by alias).
    """
    params = dict(params)
    recipe = params.pop("recipe", "library")
    fields = set(config_fields()) - {"algorithm", "kernel"}
    given: dict[str, Any] = {}
    for key, value in params.items():
        name = PAPER_ALIASES.get(key, key)
        if name not in fields:
            allowed = ", ".join(sorted(fields | set(PAPER_ALIASES) | {"recipe"}))
            raise ValueError(f"unknown parameter {key!r}; allowed: {allowed}")
        if name in given:
            raise ValueError(f"parameter {name!r} given twice (as {key!r} and its alias)")
        given[name] = value
    merged = {**domain_defaults(domain, algorithm, recipe), **given}
    return Config(algorithm=algorithm, kernel=kernel, **merged)


def with_task_settings(task: gym_ids.GymTask, params: dict[str, Any]) -> dict[str, Any]:
    """A call's settings on top of a gymnasium id's (the call's win, by name or letter).

    Parameters
    ----------
    task : GymTask
        The id's entry of :mod:`torchdrcpi.domains.gym_ids`.
    params : dict
        The caller's settings, as given (field names or the paper's letters).

    Returns
    -------
    dict
        ``params`` plus the task's settings the caller did not give.

    Raises
    ------
    ValueError
        ``recipe="paper"`` in ``params``: the task's settings are departures from it.
    """
    given = {PAPER_ALIASES.get(k, k): v for k, v in params.items()}
    if given.get("recipe") == "paper":  # the id's settings are departures themselves
        dynamics = ", ".join(f"{k!r}: {v!r}" for k, v in task.domain_params if k != "noise_std")
        raise ValueError(
            f"recipe='paper' does not apply to the gymnasium id {task.gym_id!r}: its settings "
            "depart from the paper's recipe (see the gymnasium page); for the paper's recipe "
            f"on its dynamics fit the domain by name: fit({task.domain!r}, recipe='paper'"
            + (f", domain_params={{{dynamics}}})" if dynamics else ")")
        )
    return {**task.defaults_besides(given), **params}


def check_progress(progress: Any) -> None:
    """Raise ``TypeError`` unless ``progress`` is True, False, None or a callable.

    Parameters
    ----------
    progress : object
        The ``progress`` argument of :func:`fit` (None is False: no progress lines).
    """
    if not (progress is None or isinstance(progress, bool) or callable(progress)):
        raise TypeError(
            "progress must be True, False, None or a callable taking an AttemptRecord, "
            f"got {progress!r}"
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
    if isinstance(domain, str):
        domain_obj = domains.make(domain, device=device, dtype=dtype, **(domain_params or {}))
    elif isinstance(domain, Domain):
        if domain_params:
            raise ValueError(
                "domain_params apply to a domain given by name; this one has its own "
                "(build it with the parameters you want)"
            )
        if device is not None or dtype is not None:
            raise ValueError("device/dtype apply to a domain given by name; this one has its own")
        domain_obj = domain
    else:
        raise TypeError(f"domain must be a name or a Domain, got {type(domain).__name__}")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    seed = int(seed)
    check_progress(progress)
    check_threads(threads)
    config = resolve_config(domain_obj, algorithm, kernel, params)
    check_memory(estimate_memory(domain_obj, config), domain_obj.device)

    t0 = time.perf_counter()
    with thread_policy(domain_obj.device, threads):
        where = describe_platform(domain_obj.device)  # inside: the fit's thread count
        outcome = policy_iteration(domain_obj, config, seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    result = FitResult.from_outcome(outcome, domain_obj, config, seed, wall, where)
    if progress is True:
        print(result.summary(), flush=True)
    _warn_if_poor(result)
    return result
