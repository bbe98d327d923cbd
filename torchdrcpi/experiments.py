"""The Table I harness: many seeded RCPI/DRCPI runs, aggregated as in the paper.

A *sweep* runs every (domain, kernel, algorithm, seed) job once. RCPI and DRCPI get the same
parameters except how probe states are chosen. Runs are independent, so they run in
parallel: in local worker processes (``executor="local"``, ``workers``) or as tasks on a Ray
cluster (``executor="ray"``, see ``docs/cluster.md``). Each run is single-threaded and
seeded by its own seed, so its result depends on neither the executor nor the worker count.
One driver, in the calling process, is the only writer of a JSON-lines *records* file: every
finished run is appended to it at once, an interrupted sweep resumes from it, and a run that
crashed (or whose worker process or node died) is written with its error and retried on
resume, never dropped.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from typing import Any

import torch

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._executors import (
    EXECUTORS,
    RAY_INSTALL_HINT,
    check_executor,
    check_not_spawning,
    check_ray_device,
    import_ray,
    local_runs,
    ray_available,
    ray_runs,
)
from torchdrcpi._interrupt import sigint_aborts
from torchdrcpi._io import check_input_file, check_output_path
from torchdrcpi._progress import RunTimeEstimator, SweepProgress
from torchdrcpi._records_file import (
    METRICS,
    NEWER_METRICS,
    RECORD_FORMAT_VERSION,
    Job,
    append_line,
    base_record,
    drop_torn_tail,
    read_records,
    record_key,
    record_kind,
    records_lock,
)
from torchdrcpi._sweep_checks import check_jobs, check_params, recordable_params
from torchdrcpi._table import aggregate, format_plan, progress_line, to_json, to_markdown
from torchdrcpi.api import fit, resolve_config
from torchdrcpi.config import ALGORITHMS, KERNELS

__all__ = [
    "EXECUTORS",
    "MAX_RUNS",
    "METRICS",
    "NEWER_METRICS",
    "RAY_INSTALL_HINT",
    "RECORD_FORMAT_VERSION",
    "Job",
    "aggregate",
    "check_executor",
    "check_jobs",
    "check_params",
    "format_plan",
    "make_jobs",
    "plan",
    "ray_available",
    "read_records",
    "run_job",
    "sweep",
    "table",
    "to_json",
    "to_markdown",
]

# Seeds per (domain, kernel, algorithm) at most: far beyond any table (a run takes seconds
# to minutes), and a bound that refuses a typo such as runs=10**9 before the job list
# alone exhausts the memory.
MAX_RUNS = 100_000


def make_jobs(
    domain_names: Sequence[str], kernels: Sequence[str], runs: int, seed: int = 0
) -> list[Job]:
    """All (domain, kernel, algorithm, seed) jobs, seeds ``seed .. seed + runs − 1``.

    Parameters
    ----------
    domain_names : sequence of str
        Registered domain names.
    kernels : sequence of str
        ``"rbf"`` and/or ``"poly"``.
    runs : int
        Seeds per (domain, kernel, algorithm), from 1 to :data:`MAX_RUNS`.
    seed : int
        The first seed.

    Returns
    -------
    list of Job
        RCPI and DRCPI for every domain, kernel and seed.
    """
    for name in domain_names:
        if name not in domains.available():
            raise ValueError(f"unknown domain {name!r}; available: {domains.available()}")
    for k in kernels:
        if k not in KERNELS:
            raise ValueError(f"unknown kernel {k!r}; allowed: {KERNELS}")
    runs = v.integer(runs, "runs", low=1, high=MAX_RUNS)
    seed = v.seed(seed)
    return [
        Job(d, k, a, s)
        for d in domain_names
        for k in kernels
        for a in ALGORITHMS
        for s in range(seed, seed + runs)
    ]


# The costs and the length of a run, recorded under the FitResult's own names.
_RESULT_COUNTS = ("simulation_steps", "rollouts", "attempts", "iterations", "evaluation_steps")


def run_job(job: Job, params: dict[str, Any]) -> dict[str, Any]:
    """Run one job single-threaded and return its JSON-able record (never raises).

    Parameters
    ----------
    job : Job
        The run.
    params : dict
        :func:`torchdrcpi.fit` keyword parameters.

    Returns
    -------
    dict
        ``status`` ``"ok"`` with the run's metrics and learning curve, or ``"error"`` with
        the error message.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    record = base_record(job, params)
    try:
        with sigint_aborts():  # Ctrl-C ends the sweep: a fit stopped early is no record
            r = fit(
                job.domain,
                algorithm=job.algorithm,
                kernel=job.kernel,
                seed=job.seed,
                progress=False,
                **params,
            )
        curve, rollouts = [], 0
        for h in r.history:  # performance of the current policy vs cumulative rollouts
            rollouts += h.rollouts
            if h.accepted and h.evaluation is not None:  # an accepted one was evaluated
                curve.append([rollouts, h.evaluation.mean_return, h.evaluation.success_rate])
        record.update(
            status="ok",
            **{name: getattr(r, name) for name in _RESULT_COUNTS},
            time_s=r.wall_time_s,
            stopped_by=r.stopped_by,
            curve=curve,
            initial=[r.initial_evaluation.mean_return, r.initial_evaluation.success_rate],
            # every setting the run used, defaults included: a resume after the library's
            # defaults changed is then refused, not mixed in silently
            config=dataclasses.asdict(r.config),
            **{"return": r.evaluation.mean_return, "success": r.evaluation.success_rate},
            # the same policy from the same initial states without the control noise
            success_noise_free=r.evaluation_noise_free.success_rate,
            steps=r.evaluation.mean_steps,
            steps_noise_free=r.evaluation_noise_free.mean_steps,
        )
    except Exception as exc:  # a crashed run is reported, not dropped
        record.update(status="error", error=f"{type(exc).__name__}: {exc}")
        record["traceback"] = traceback.format_exc()
    finally:
        torch.set_num_threads(threads)
    return record


def sweep(
    jobs: Sequence[Job],
    *,
    params: dict[str, Any] | None = None,
    workers: int = 1,
    records_path: str | os.PathLike | None = None,
    progress: bool | Callable[[int, int, dict[str, Any]], None] = True,
    executor: str = "local",
    address: str | None = None,
) -> list[dict[str, Any]]:
    """Run ``jobs`` (skipping those already in ``records_path``) and return all records.

    Parameters
    ----------
    jobs : sequence of Job
    params : dict, optional
        :func:`torchdrcpi.fit` keyword parameters shared by every run.
    workers : int
        Local worker processes; 1 runs in this process. Only for ``executor="local"``: a
        Ray sweep runs as many runs at once as the cluster has CPUs (or GPUs).
    records_path : path-like, optional
        JSON-lines file: finished runs are appended as they complete and skipped on a rerun
        (runs recorded with an error are retried). This process is its only writer, whatever
        the executor; it holds an advisory lock (``flock``) on the file while it runs, and a
        second sweep on the same file is refused with a ``ValueError``.
    progress : bool or callable
        True prints one line per finished run to stderr, with the runs done, the total and
        an estimate of the time left; a callable gets ``(done, total, record)``.
    executor : {"local", "ray"}
        ``"local"``: spawned worker processes on this machine. ``"ray"``: one Ray task per
        run (one CPU, or one GPU and one CPU when ``params["device"]`` is CUDA); needs the
        ``ray`` extra (``pip install "torchdrcpi[ray]"``), imported only here.
    address : str, optional
        Ray only: the cluster to join, ``"auto"`` (a cluster started on this node with
        ``ray start``), ``"host:port"`` or ``"ray://host:port"`` (Ray Client). None starts
        a local Ray instance on this machine, or uses the one this process already
        initialised with ``ray.init``.

    Returns
    -------
    list of dict
        One record per job, in the order of ``jobs``: the recorded ones and the new ones.
    """
    check_not_spawning()  # first: a worker re-running an unguarded script stops here
    jobs = check_jobs(jobs)
    if not (isinstance(progress, bool) or callable(progress)):
        raise TypeError(
            "progress must be True, False or a callable taking (done, total, record), "
            f"got {progress!r}"
        )
    params = recordable_params(params)
    workers = v.positive_int(workers, "workers", high=None)
    check_executor(executor, address, workers)
    if executor == "ray":
        check_ray_device(params)
    check_params(jobs, params, local=executor == "local")
    if executor == "ray":
        import_ray()  # fail before anything runs when the extra is missing
    _check_records_path(records_path)
    with records_lock(records_path):
        previous = read_records(records_path) if records_path is not None else []
        done = _resumable(previous, params, records_path)
        if records_path is not None:
            drop_torn_tail(records_path)
        todo = [j for j in jobs if j.key not in done]
        wanted = {j.key for j in jobs}
        results = {k: r for k, r in done.items() if k in wanted}
        if todo:
            if executor == "ray":
                finished = ray_runs(run_job, todo, params, address)
            else:
                finished = local_runs(run_job, todo, params, workers)
            estimator = RunTimeEstimator(workers=workers if executor == "local" else 1)
            for r in results.values():
                estimator.add(record_kind(r), float(r["time_s"]))
            _drive(
                finished,
                [j.key for j in todo],
                len(jobs),
                results,
                records_path,
                progress,
                estimator,
            )
    return [results[j.key] for j in jobs]


def plan(
    jobs: Sequence[Job],
    *,
    params: dict[str, Any] | None = None,
    workers: int = 1,
    records_path: str | os.PathLike | None = None,
    executor: str = "local",
    address: str | None = None,
) -> tuple[list[dict[str, Any]], float]:
    """What :func:`sweep` would run and how long it would take, without running anything.

    The parameters are checked as :func:`sweep` checks them, and records made with other
    parameters are refused as :func:`sweep` refuses them. Runs already in
    ``records_path`` are counted as recorded, and their times teach the estimate
    (:class:`~torchdrcpi._progress.RunTimeEstimator`).

    Parameters
    ----------
    jobs : sequence of Job
    params, workers, records_path, executor, address :
        As in :func:`sweep`, and refused where :func:`sweep` refuses them (Ray is neither
        imported nor joined).

    Returns
    -------
    rows : list of dict
        One per (domain, kernel, algorithm): ``runs``, ``recorded``, ``to_run``,
        ``seconds_per_run`` (estimated) and ``seconds`` (their total, one worker).
    seconds : float
        Estimated wall time of the whole sweep with ``workers`` workers.
    """
    jobs = check_jobs(jobs)
    params = recordable_params(params)
    workers = v.positive_int(workers, "workers", high=None)
    check_executor(executor, address, workers)
    check_params(jobs, params, local=executor == "local")
    _check_records_path(records_path)
    previous = read_records(records_path) if records_path is not None else []
    done = _resumable(previous, params, records_path)  # refused as the sweep would refuse it
    estimator = RunTimeEstimator(workers=workers if executor == "local" else 1)
    for r in done.values():
        estimator.add(record_kind(r), float(r["time_s"]))
    rows: dict[tuple[str, str, str], dict[str, Any]] = {}
    todo = []
    for j in jobs:
        kind = j.key[:3]
        row = rows.setdefault(
            kind,
            {
                "domain": j.domain,
                "kernel": j.kernel,
                "algorithm": j.algorithm,
                "runs": 0,
                "recorded": 0,
                "to_run": 0,
            },
        )
        row["runs"] += 1
        if j.key in done:
            row["recorded"] += 1
        else:
            row["to_run"] += 1
            todo.append(kind)
    for kind, row in rows.items():
        row["seconds_per_run"] = estimator.run_seconds(kind)
        row["seconds"] = row["seconds_per_run"] * row["to_run"]
    return list(rows.values()), estimator.remaining(todo)


def _check_records_path(records_path: str | os.PathLike | None) -> None:
    """A records file the sweep can read and append to, checked before any run."""
    if records_path is not None:
        check_output_path(records_path, "records file")
        check_input_file(records_path, "records file")


def _resumable(previous: list[dict[str, Any]], params: dict[str, Any], records_path) -> dict:
    """The finished runs of ``previous`` by key; refused if any was made with other
    parameters or settings than ``params`` would use now."""
    done = {record_key(r): r for r in previous if r.get("status") == "ok"}
    mismatched = [r for r in done.values() if r.get("params", {}) != params]
    if mismatched:
        raise ValueError(
            f"{os.fspath(records_path)!r} holds runs made with other parameters "
            f"({mismatched[0].get('params')}); use another records file"
        )
    _check_recorded_configs(done.values(), params, records_path)
    return done


def _check_recorded_configs(records, params: dict[str, Any], records_path) -> None:
    """Refuse to resume runs whose recorded settings differ from what a run would use now.

    Records carry the resolved :class:`~torchdrcpi.config.Config` (defaults included);
    records written before that field existed are not checked.
    """
    rest = {k: v for k, v in params.items() if k not in ("dtype", "device", "domain_params")}
    for r in records:
        recorded = r.get("config")
        if not recorded:
            continue
        now = dataclasses.asdict(resolve_config(r["domain"], r["algorithm"], r["kernel"], rest))
        diff = sorted(k for k in set(now) | set(recorded) if now.get(k) != recorded.get(k))
        if diff:
            k = diff[0]
            raise ValueError(
                f"{os.fspath(records_path)!r} holds a {r['domain']} {r['algorithm']} run made "
                f"with {k}={recorded.get(k)!r}, but a run now uses {k}={now.get(k)!r} (the "
                "library's defaults may have changed); use another records file"
            )


def _drive(
    finished: Iterator[dict[str, Any]],
    todo: list[tuple[str, str, str, int]],
    total: int,
    results: dict[tuple[str, str, str, int], dict[str, Any]],
    records_path: str | os.PathLike | None,
    progress: bool | Callable[[int, int, dict[str, Any]], None],
    estimator: RunTimeEstimator,
) -> None:
    """The executor-independent part of a sweep: record, collect and report each run."""
    left = {k: 1 for k in todo}
    reporter = SweepProgress(total, total - len(todo)) if progress is True else None
    try:
        for record in finished:
            if records_path:
                append_line(records_path, json.dumps(record) + "\n")
            results[record_key(record)] = record
            left.pop(record_key(record), None)
            done = total - len(left)
            if record.get("status") == "ok":
                estimator.add(record_kind(record), float(record["time_s"]))
            if reporter is not None:
                eta = estimator.remaining(k[:3] for k in left) if left else None
                reporter.update(progress_line(done, total, record), eta)
            elif callable(progress):
                progress(done, total, record)
    finally:
        if reporter is not None:
            reporter.close()
        # An interrupted driver (Ctrl-C, an error in a progress callback) stops its workers.
        close = getattr(finished, "close", None)
        if close is not None:
            close()


def table(
    domain_names: Sequence[str],
    kernels: Sequence[str],
    runs: int,
    *,
    seed: int = 0,
    params: dict[str, Any] | None = None,
    executor: str = "local",
    address: str | None = None,
    workers: int = 1,
    records_path: str | os.PathLike | None = None,
    progress: bool | Callable[[int, int, dict[str, Any]], None] = True,
) -> tuple[list[dict[str, Any]], dict[str, Any], list[dict[str, Any]]]:
    """Run a sweep and aggregate it: returns ``(rows, config, records)``.

    Parameters
    ----------
    domain_names, kernels : sequence of str
    runs : int
        Seeds per (domain, kernel, algorithm), ``seed .. seed + runs − 1``.
    seed, params, executor, address, workers, records_path, progress :
        As in :func:`make_jobs` and :func:`sweep` (what runs, where, and its bookkeeping).

    Returns
    -------
    rows : list of dict
        :func:`aggregate` of the records.
    config : dict
        What was run, with the executor and the sweep's wall time.
    records : list of dict
        One per run, as :func:`sweep` returns them.
    """
    jobs = make_jobs(domain_names, kernels, runs, seed)
    t0 = time.perf_counter()
    records = sweep(
        jobs,
        params=params,
        executor=executor,
        address=address,
        workers=workers,
        records_path=records_path,
        progress=progress,
    )
    config = {
        "domains": list(domain_names),
        "kernels": list(kernels),
        "runs": runs,
        "seed": seed,
        "params": dict(params or {}),
        "executor": executor,
        "workers": workers,
        "wall_time_s": time.perf_counter() - t0,
        "torch": torch.__version__,
    }
    return aggregate(records), config, records
