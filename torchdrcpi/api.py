"""The user-facing entry point: :func:`fit` and :class:`FitResult`."""

from __future__ import annotations

import numbers
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from torchdrcpi import domains
from torchdrcpi.algorithms import (
    AttemptRecord,
    Config,
    SpeculativeWork,
    config_fields,
    policy_iteration,
)
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.threads import thread_policy

# Paper defaults that differ per domain, plus one documented deviation: on the
# acrobot the paper's relative dominance gets a few dozen examples from 800 probe states (every
# Q̂ ≈ −43), and the runs reach 61–64% success over 10 seeds; the statistical rule with
# success-first acceptance reaches 95–98% (docs/acrobot.md). The paper's recipe stays one
# keyword away: dominance="relative", acceptance="return".
DOMAIN_DEFAULTS: dict[str, dict[str, Any]] = {
    "pendulum": {"degree": 2},
    "mountain_car": {"degree": 4},
    "acrobot": {
        "degree": 4,
        "n_uniform": 800,
        "n_directed": 100,
        "dominance": "statistical",
        "acceptance": "success",
    },
}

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

DTYPES = {"float64": torch.float64, "float32": torch.float32}


@dataclass
class FitResult:
    """What :func:`fit` learned and what it cost.

    Attributes
    ----------
    policy : callable
        The final policy (an :class:`~torchdrcpi.policies.SVMPolicy`, or π0 if no attempt
        ever improved on it).
    domain : Domain
    config : Config
    seed : int
    history : list of AttemptRecord
        One record per improvement attempt.
    iterations : int
        Accepted policy improvements.
    attempts, rollouts, simulation_steps : int
        Totals over the run; ``simulation_steps`` counts rollout transitions only.
    evaluation_steps : int
        Transitions spent evaluating candidates (and π0) during the run.
    speculative : SpeculativeWork
        Work done by batched iterations beyond the sequential definition's cost (the
        attempts after an accepted one); zero with ``batch_attempts=False``.
    wall_time_s : float
        Wall time of the whole run, final evaluation included.
    evaluation : Evaluation
        The final policy on fresh episodes from D (their own random stream, not the
        acceptance episodes).
    initial_evaluation : Evaluation
        π0 under the acceptance evaluation.
    stopped_by : str
        ``"no improvement"`` (the algorithm's own stop) or ``"max_iterations"``.
    """

    policy: Callable[[Tensor], Tensor]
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

    def summary(self) -> str:
        """A few readable lines: what ran, what it cost, how good the policy is.

        ``fit`` prints them already when ``progress=True``; ``print(result)`` shows them too.

        Returns
        -------
        str
        """
        c, e = self.config, self.evaluation
        return "\n".join(
            [
                f"{c.algorithm.upper()} on {self.domain.name} ({c.kernel} kernel, seed "
                f"{self.seed}): stopped by {self.stopped_by}",
                f"  iterations {self.iterations}, attempts {self.attempts}, "
                f"rollouts {self.rollouts:,}, simulation steps {self.simulation_steps:,}",
                f"  wall time {self.wall_time_s:.1f} s, evaluation steps {self.evaluation_steps:,}",
                f"  final policy on {e.episodes} episodes: return {e.mean_return:.4f} "
                f"(± {e.std_return:.4f}), success {100 * e.success_rate:.1f}%, "
                f"mean steps {e.mean_steps:.1f}",
            ]
        )

    def plot(self, path=None, **kwargs):
        """Figures 1–2 for this run: see :func:`torchdrcpi.plotting.plot_iterations`.

        Parameters
        ----------
        path : path-like, optional
            Also write the figure there.
        **kwargs
            Passed to :func:`~torchdrcpi.plotting.plot_iterations`.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from torchdrcpi.plotting import plot_iterations

        return plot_iterations(self, path, **kwargs)

    def plot_learning_curve(self, path=None, **kwargs):
        """Return and success of the current policy per iteration and vs rollouts.

        See :func:`torchdrcpi.plotting.plot_learning_curve`.

        Parameters
        ----------
        path : path-like, optional
            Also write the figure there.
        **kwargs
            Passed to :func:`~torchdrcpi.plotting.plot_learning_curve`.

        Returns
        -------
        matplotlib.figure.Figure
        """
        from torchdrcpi.plotting import plot_learning_curve

        return plot_learning_curve(self, path, **kwargs)

    def plot_trajectory(self, path=None, **kwargs):
        """The learned policy acting from D: state over time and the phase portrait.

        See :func:`torchdrcpi.plotting.plot_trajectory`.

        Parameters
        ----------
        path : path-like, optional
            Also write the figure there.
        **kwargs
            Passed to :func:`~torchdrcpi.plotting.plot_trajectory` (``episodes``,
            ``max_steps``, ``seed``, ``noise``).

        Returns
        -------
        matplotlib.figure.Figure
        """
        from torchdrcpi.plotting import plot_trajectory

        return plot_trajectory(self.policy, self.domain, path, **kwargs)

    def __repr__(self) -> str:
        return f"FitResult(\n{self.summary()}\n)"


def resolve_config(domain_name: str, algorithm: str, kernel: str, params: dict) -> Config:
    """Paper defaults for ``domain_name``, overridden by ``params`` (aliases allowed).

    Parameters
    ----------
    domain_name : str
        Selects the per-domain defaults (:data:`DOMAIN_DEFAULTS`).
    algorithm : {"drcpi", "rcpi"}
        The algorithm.
    kernel : {"rbf", "poly"}
        The SVM kernel.
    params : dict
        :class:`~torchdrcpi.algorithms.Config` fields or the paper's letters.

    Returns
    -------
    Config

    Raises
    ------
    ValueError
        For an unknown parameter or one given twice (by name and by alias).
    """
    fields = set(config_fields()) - {"algorithm", "kernel"}
    given: dict[str, Any] = {}
    for key, value in params.items():
        name = PAPER_ALIASES.get(key, key)
        if name not in fields:
            allowed = ", ".join(sorted(fields | set(PAPER_ALIASES)))
            raise ValueError(f"unknown parameter {key!r}; allowed: {allowed}")
        if name in given:
            raise ValueError(f"parameter {name!r} given twice (as {key!r} and its alias)")
        given[name] = value
    merged = {**DOMAIN_DEFAULTS.get(domain_name, {}), **given}
    return Config(algorithm=algorithm, kernel=kernel, **merged)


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
        A registered name (see :func:`torchdrcpi.domains.available`) or a domain object.
    algorithm : {"drcpi", "rcpi"}
    kernel : {"rbf", "poly"}
    seed : int
        Makes the run reproducible: π0, noise, probes and evaluation all derive from it.
    device, dtype :
        For a domain given by name (default CPU, float64; ``dtype`` also as ``"float32"`` /
        ``"float64"``). A domain object carries its own.
    progress : bool or callable
        Print one line per attempt (default), or pass each :class:`AttemptRecord` to a
        callable.
    threads : int, optional
        torch intra-op threads during the run on a CPU device; default 1 (see
        :func:`torchdrcpi.threads.thread_policy`: one thread is as fast on a quiet machine
        and does not collapse on a busy one). The caller's setting is restored afterwards.
    domain_params : dict, optional
        Parameters of the simulator, for a domain given by name: fields of its parameter
        dataclass (e.g. ``{"noise_std": 0.0}``, ``{"variant": "book"}``; see
        :func:`torchdrcpi.domains.make`).
    **params :
        Any :class:`~torchdrcpi.algorithms.Config` field (``attempts``, ``n_rollouts``,
        ``horizon``, ``epsilon``, ``C``, ``kernel_gamma``, ``degree``, ``n_uniform``,
        ``n_directed``, ``dominance``, ``acceptance``, ``max_iterations``, ...) or the paper's
        letters ``L, K, H, U, M, beta, r, d``.

    Returns
    -------
    FitResult
        The final policy, its evaluation and the run's history; with ``progress=True``
        its summary has already been printed.

    Examples
    --------
    >>> import torchdrcpi
    >>> result = torchdrcpi.fit("pendulum", progress=False)  # doctest: +SKIP
    >>> result.evaluation.success_rate  # doctest: +SKIP
    """
    if isinstance(dtype, str):
        if dtype not in DTYPES:
            raise ValueError(
                f"dtype must be one of {tuple(DTYPES)} or a torch.dtype, got {dtype!r}"
            )
        dtype = DTYPES[dtype]
    if domain_params is not None and not isinstance(domain_params, dict):
        raise TypeError(f"domain_params must be a dict, got {type(domain_params).__name__}")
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
    config = resolve_config(domain_obj.name, algorithm, kernel, params)

    t0 = time.perf_counter()
    with thread_policy(domain_obj.device, threads):
        outcome = policy_iteration(domain_obj, config, seed=seed, progress=progress)
    wall = time.perf_counter() - t0
    history = outcome.history
    result = FitResult(
        policy=outcome.policy,
        domain=domain_obj,
        config=config,
        seed=seed,
        history=history,
        iterations=outcome.iterations,
        attempts=len(history),
        rollouts=sum(r.rollouts for r in history),
        simulation_steps=sum(r.simulation_steps for r in history),
        evaluation_steps=outcome.initial_evaluation.steps
        + sum(r.evaluation_steps for r in history),
        speculative=outcome.speculative,
        wall_time_s=wall,
        evaluation=outcome.final_evaluation,
        initial_evaluation=outcome.initial_evaluation,
        stopped_by=outcome.stopped_by,
    )
    if progress is True:
        print(result.summary(), flush=True)
    return result
