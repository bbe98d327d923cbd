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
from torchdrcpi._limits import check_memory
from torchdrcpi.algorithms import (
    AttemptRecord,
    Config,
    SpeculativeWork,
    config_fields,
    policy_iteration,
)
from torchdrcpi.domains import Domain, gym_ids
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.threads import thread_policy

# The paper's parameters that differ per domain.
PAPER_DOMAIN_PARAMS: dict[str, dict[str, Any]] = {
    "pendulum": {"degree": 2},
    "mountain_car": {"degree": 4},
    "acrobot": {"degree": 4, "n_uniform": 800, "n_directed": 100},
}

# Where the library's defaults depart from the paper, each measured (docs/results.md,
# docs/beyond_the_paper.md); ``recipe="paper"`` drops them all.
# - acrobot: the paper's relative dominance gets a few dozen examples from 800 probe states
#   (every Q̂ ≈ −43) and reaches 61–64% success over 10 seeds; the statistical rule with
#   success-first acceptance reaches 95–98%.
# - DRCPI on mountain car and the acrobot: adaptive allocation with common random numbers
#   and one recovery attempt per directed iteration: no stuck seeds, far more noise-free
#   success on mountain car, 0.4–0.6× the simulation steps. On the pendulum the paper's
#   DRCPI is already at 100% on every seed, so it keeps the paper's rollouts.
LIBRARY_DEPARTURES: dict[str, dict[str, Any]] = {
    "acrobot": {"dominance": "statistical", "acceptance": "success"},
}
DRCPI_DEPARTURES: dict[str, dict[str, Any]] = {
    "mountain_car": {"rollouts": "adaptive", "crn": True, "recovery_attempts": 1},
    "acrobot": {"rollouts": "adaptive", "crn": True, "recovery_attempts": 1},
}
RECIPES = ("library", "paper")


def domain_defaults(domain_name: str, algorithm: str, recipe: str = "library") -> dict:
    """The defaults ``fit`` uses for a domain: the paper's, plus the library's departures.

    Parameters
    ----------
    domain_name : str
    algorithm : {"rcpi", "drcpi"}
    recipe : {"library", "paper"}
        ``"paper"`` gives the paper's parameters only.

    Returns
    -------
    dict
        :class:`~torchdrcpi.algorithms.Config` field values.
    """
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; allowed: {RECIPES}")
    out = dict(PAPER_DOMAIN_PARAMS.get(domain_name, {}))
    if recipe == "library":
        out.update(LIBRARY_DEPARTURES.get(domain_name, {}))
        if algorithm == "drcpi":
            out.update(DRCPI_DEPARTURES.get(domain_name, {}))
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
        attempts after an accepted one); zero when no iteration was batched.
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
    """The defaults for ``domain_name`` (:func:`domain_defaults`), overridden by ``params``.

    Parameters
    ----------
    domain_name : str
        Selects the per-domain defaults.
    algorithm : {"drcpi", "rcpi"}
        The algorithm.
    kernel : {"rbf", "poly"}
        The SVM kernel.
    params : dict
        :class:`~torchdrcpi.algorithms.Config` fields or the paper's letters, and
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
    merged = {**domain_defaults(domain_name, algorithm, recipe), **given}
    return Config(algorithm=algorithm, kernel=kernel, **merged)


def estimate_memory(domain: Domain, config: Config) -> dict[str, int]:
    """Bytes of the largest allocations a run of ``config`` on ``domain`` makes.

    An estimate from the sizes alone (the batched rollouts, the evaluation batch, the SVM
    Gram matrices, the grid of π0), used to refuse work that cannot fit before it starts.

    Parameters
    ----------
    domain : Domain
    config : Config

    Returns
    -------
    dict of str to int
        Bytes by what they are for; the items are not all alive at once.
    """
    item = torch.empty((), dtype=domain.dtype).element_size()
    d, A = domain.state_dim, domain.n_actions
    # A trajectory row: its state, the RK4 stages and temporaries, return, length, flags,
    # noise and indices.
    row = item * (10 * d + 4) + 40
    n_probes = config.n_uniform
    if config.algorithm == "drcpi":
        n_probes = max(config.n_uniform, config.n_directed)
    batch = config.attempts if config.batch_attempts is not False else 1
    return {
        "rollouts": n_probes * A * config.n_rollouts * batch * row,
        "evaluation": config.evaluation_episodes * (batch + 1) * row,
        "SVM Gram matrices": A * n_probes * n_probes * max(item, 8),
        "initial policy grid": config.initial_resolution**d * 8,
    }


def check_progress(progress: Any) -> None:
    """Raise ``TypeError`` unless ``progress`` is True, False or a callable.

    Parameters
    ----------
    progress : object
        The ``progress`` argument of :func:`fit`.
    """
    if not (isinstance(progress, bool) or callable(progress)):
        raise TypeError(
            f"progress must be True, False or a callable taking an AttemptRecord, got {progress!r}"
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
    if isinstance(dtype, str) or dtype is None:
        if dtype is not None and dtype not in DTYPES:
            raise ValueError(
                f"dtype must be one of {tuple(DTYPES)} or a torch.dtype, got {dtype!r}"
            )
        dtype = None if dtype is None else DTYPES[dtype]
    elif dtype not in DTYPES.values():
        raise ValueError(f"dtype must be one of {tuple(DTYPES)} or a torch.dtype, got {dtype!r}")
    if domain_params is not None and not isinstance(domain_params, dict):
        raise TypeError(f"domain_params must be a dict, got {type(domain_params).__name__}")
    task = gym_ids.get(domain)
    if task is not None:  # a gymnasium id: its domain, configured as the environment
        domain, domain_params = task.domain, {**dict(task.domain_params), **(domain_params or {})}
        given = {PAPER_ALIASES.get(k, k) for k in params}
        params = {**{k: v for k, v in task.defaults().items() if k not in given}, **params}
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
    config = resolve_config(domain_obj.name, algorithm, kernel, params)
    check_memory(estimate_memory(domain_obj, config), domain_obj.device)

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
