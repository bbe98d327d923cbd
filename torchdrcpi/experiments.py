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

import contextlib
import dataclasses
import functools
import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import torch

from torchdrcpi import domains
from torchdrcpi._io import check_input_file, check_output_path
from torchdrcpi._limits import check_memory
from torchdrcpi._progress import (
    RunTimeEstimator,
    SweepProgress,
    format_duration,
    format_performance,
    format_success,
)
from torchdrcpi.algorithms import ALGORITHMS, KERNELS
from torchdrcpi.api import DTYPES, estimate_memory, fit, resolve_config

METRICS = (
    "simulation_steps",
    "rollouts",
    "attempts",
    "time_s",
    "return",
    "success",
    "iterations",
    "evaluation_steps",
)
# Metrics that records made before they existed lack (aggregated as missing there).
NEWER_METRICS = ("success_noise_free", "steps", "steps_noise_free")
RECORD_FORMAT_VERSION = 1
# Seeds per (domain, kernel, algorithm) at most: far beyond any table (a run takes seconds
# to minutes), and a bound that refuses a typo such as runs=10**9 before the job list
# alone exhausts the memory.
MAX_RUNS = 100_000
EXECUTORS = ("local", "ray")
RAY_INSTALL_HINT = 'pip install "torchdrcpi[ray]" (from a checkout: pip install -e ".[ray]")'


@dataclass(frozen=True)
class Job:
    """One run of a sweep.

    Parameters
    ----------
    domain : str
        Registered domain name.
    kernel : {"rbf", "poly"}
        SVM kernel.
    algorithm : {"rcpi", "drcpi"}
        The algorithm.
    seed : int
        The run's seed.
    """

    domain: str
    kernel: str
    algorithm: str
    seed: int

    @property
    def key(self) -> tuple[str, str, str, int]:
        """``(domain, kernel, algorithm, seed)``: identifies the run in a records file."""
        return (self.domain, self.kernel, self.algorithm, self.seed)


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
    if isinstance(runs, bool) or not isinstance(runs, int) or not 1 <= runs <= MAX_RUNS:
        raise ValueError(f"runs must be an integer in [1, {MAX_RUNS}], got {runs!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    return [
        Job(d, k, a, s)
        for d in domain_names
        for k in kernels
        for a in ALGORITHMS
        for s in range(seed, seed + runs)
    ]


def _base_record(job: Job, params: dict[str, Any]) -> dict[str, Any]:
    return {
        "version": RECORD_FORMAT_VERSION,
        "domain": job.domain,
        "kernel": job.kernel,
        "algorithm": job.algorithm,
        "seed": job.seed,
        "params": params,
    }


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
    record = _base_record(job, params)
    try:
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
            if h.accepted:
                curve.append([rollouts, h.evaluation.mean_return, h.evaluation.success_rate])
        record.update(
            status="ok",
            simulation_steps=r.simulation_steps,
            rollouts=r.rollouts,
            attempts=r.attempts,
            time_s=r.wall_time_s,
            iterations=r.iterations,
            evaluation_steps=r.evaluation_steps,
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


# Fields every record has, with their types (seed: a non-negative int).
_RECORD_FIELDS = {"domain": str, "kernel": str, "algorithm": str, "seed": int, "status": str}
_OK_FIELDS = ("params", *METRICS)
_STATUSES = ("ok", "error")


def _check_record(record: Any, where: str) -> None:
    if not isinstance(record, dict):
        raise ValueError(f"{where} is not a record (a JSON object), got {type(record).__name__}")
    version = record.get("version")
    if isinstance(version, bool) or version != RECORD_FORMAT_VERSION:
        raise ValueError(
            f"{where} has record format version {version!r}; this torchdrcpi reads version "
            f"{RECORD_FORMAT_VERSION} (use another records file)"
        )
    for name, kind in _RECORD_FIELDS.items():
        value = record.get(name)
        if isinstance(value, bool) or not isinstance(value, kind):
            raise ValueError(f"{where}: field {name!r} must be a {kind.__name__}, got {value!r}")
    if record["seed"] < 0:
        raise ValueError(f"{where}: field 'seed' must be >= 0, got {record['seed']!r}")
    for name, allowed in (
        ("algorithm", ALGORITHMS),
        ("kernel", KERNELS),
        ("status", _STATUSES),
    ):
        if record[name] not in allowed:
            raise ValueError(
                f"{where}: field {name!r} must be one of {allowed}, got {record[name]!r}"
            )
    if record["status"] == "ok":
        missing = [k for k in _OK_FIELDS if k not in record]
        if missing:
            raise ValueError(f"{where}: a finished run lacks the field(s) {missing}")
        if not isinstance(record["params"], dict):
            raise ValueError(f"{where}: field 'params' must be an object")
        if not isinstance(record.get("config", {}), dict):
            raise ValueError(f"{where}: field 'config' must be an object")
        for m in METRICS + tuple(k for k in NEWER_METRICS if k in record):
            v = record[m]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{where}: field {m!r} must be a finite number, got {v!r}")
    elif not isinstance(record.get("error", ""), str):
        raise ValueError(f"{where}: field 'error' must be a string")


def read_records(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The records of a (possibly interrupted) sweep; a torn last line is ignored.

    A last line without its newline that still parses as a whole record is kept (the
    process died between the record and its newline, or the file was edited).

    Parameters
    ----------
    path : str or os.PathLike
        A JSON-lines records file (it need not exist).

    Returns
    -------
    list of dict
        One record per line, in file order.

    Raises
    ------
    ValueError
        A line (other than a torn last one) is not JSON, is not a record object, has
        another format version, or lacks or mistypes a field; the message names the file
        and the line. Also for a path that is a directory or not a regular file (a FIFO
        would block the read forever).
    """
    check_input_file(path, "records file")
    if not os.path.exists(path):
        return []
    records = []
    with open(path, encoding="utf-8", errors="replace") as f:
        lines = f.read().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        where = f"{os.fspath(path)!r} line {i + 1}"
        try:
            record = json.loads(line)
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                continue  # the process died while writing it: that run reruns
            raise ValueError(f"{where} is not a JSON record") from None
        _check_record(record, where)
        records.append(record)
    return records


def _key(record: dict[str, Any]) -> tuple[str, str, str, int]:
    return (record["domain"], record["kernel"], record["algorithm"], int(record["seed"]))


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
    if isinstance(jobs, str | bytes) or not isinstance(jobs, Sequence):
        raise TypeError(
            f"jobs must be a sequence of Job (see make_jobs), got {type(jobs).__name__}"
        )
    bad = next((j for j in jobs if not isinstance(j, Job)), None)
    if bad is not None:
        raise TypeError(
            f"jobs must be a sequence of Job (see make_jobs), got an item {bad!r} of type "
            f"{type(bad).__name__}"
        )
    if not (isinstance(progress, bool) or callable(progress)):
        raise TypeError(
            "progress must be True, False or a callable taking (done, total, record), "
            f"got {progress!r}"
        )
    params = dict(params or {})
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    check_executor(executor, address, workers)
    if executor == "ray":
        _check_ray_device(params)
    check_params(jobs, params, local=executor == "local")
    if executor == "ray":
        _import_ray()  # fail before anything runs when the extra is missing
    if records_path is not None:
        check_output_path(records_path, "records file")  # before any run, not after one
        check_input_file(records_path, "records file")
    with _records_lock(records_path):
        previous = read_records(records_path) if records_path is not None else []
        done = {_key(r): r for r in previous if r.get("status") == "ok"}
        mismatched = [r for r in done.values() if r.get("params", {}) != params]
        if mismatched:
            raise ValueError(
                f"{os.fspath(records_path)!r} holds runs made with other parameters "
                f"({mismatched[0].get('params')}); use another records file"
            )
        _check_recorded_configs(done.values(), params, records_path)
        if records_path is not None:
            _drop_torn_tail(records_path)
        todo = [j for j in jobs if j.key not in done]
        wanted = {j.key for j in jobs}
        results = {k: r for k, r in done.items() if k in wanted}
        if todo:
            if executor == "ray":
                finished = _ray_runs(todo, params, address)
            else:
                finished = _local_runs(todo, params, workers)
            estimator = RunTimeEstimator(workers=workers if executor == "local" else 1)
            for r in results.values():
                estimator.add(_kind(r), float(r["time_s"]))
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
) -> tuple[list[dict[str, Any]], float]:
    """What :func:`sweep` would run and how long it would take, without running anything.

    The parameters are checked as :func:`sweep` checks them. Runs already in
    ``records_path`` are counted as recorded, and their times teach the estimate
    (:class:`~torchdrcpi._progress.RunTimeEstimator`).

    Parameters
    ----------
    jobs : sequence of Job
    params, workers, records_path, executor :
        As in :func:`sweep`.

    Returns
    -------
    rows : list of dict
        One per (domain, kernel, algorithm): ``runs``, ``recorded``, ``to_run``,
        ``seconds_per_run`` (estimated) and ``seconds`` (their total, one worker).
    seconds : float
        Estimated wall time of the whole sweep with ``workers`` workers.
    """
    params = dict(params or {})
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    check_executor(executor, None, workers)
    check_params(jobs, params, local=executor == "local")
    previous = read_records(records_path) if records_path else []
    done = {_key(r): r for r in previous if r.get("status") == "ok" and r.get("params") == params}
    estimator = RunTimeEstimator(workers=workers if executor == "local" else 1)
    for r in done.values():
        estimator.add(_kind(r), float(r["time_s"]))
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


def format_plan(rows: list[dict[str, Any]], seconds: float, workers: int = 1) -> str:
    """:func:`plan`'s result as a few readable lines.

    Parameters
    ----------
    rows : list of dict
        :func:`plan` rows.
    seconds : float
        :func:`plan`'s estimated wall time.
    workers : int
        Worker processes, for the last line.

    Returns
    -------
    str
    """
    lines = [
        f"{'domain':<13} {'kernel':<6} {'algorithm':<9} {'runs':>5} {'to run':>7} "
        f"{'s/run':>7} {'time':>8}"
    ]
    for r in rows:
        lines.append(
            f"{r['domain']:<13} {r['kernel']:<6} {r['algorithm']:<9} {r['runs']:>5} "
            f"{r['to_run']:>7} {r['seconds_per_run']:>7.1f} {format_duration(r['seconds']):>8}"
        )
    to_run = sum(r["to_run"] for r in rows)
    recorded = sum(r["recorded"] for r in rows)
    lines.append(
        f"{to_run} runs to do ({recorded} already recorded), estimated "
        f"{format_duration(seconds)} with {workers} worker{'s' if workers != 1 else ''} "
        "(typical times of a 2-core CPU, or of the recorded runs)"
    )
    return "\n".join(lines) + "\n"


@contextlib.contextmanager
def _records_lock(path: str | os.PathLike | None) -> Iterator[None]:
    """Hold an exclusive advisory lock (``flock``) on the records file during a sweep.

    A second sweep on the same file, in this or another process, is refused at once
    instead of writing the same runs twice. Where ``fcntl`` is missing (Windows) the
    sweep runs unlocked.
    """
    if path is None:
        yield
        return
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX
        yield
        return
    # The lock lives on the records file itself (created empty if need be): no lock file
    # is left behind, and the lock goes when the process dies, however it dies.
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ValueError(
                f"records file {os.fspath(path)!r} is in use by another sweep (it holds the "
                "file's lock); wait for it to finish or use another records file"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock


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


def check_executor(executor: str, address: str | None, workers: int = 1) -> None:
    """Raise ``ValueError`` for an unknown executor, or an address it cannot use.

    Parameters
    ----------
    executor : str
        ``"local"`` or ``"ray"``.
    address : str or None
        Ray cluster address: None, ``"auto"``, ``"host:port"`` or ``"ray://host:port"``.
    workers : int
        Local worker processes; more than 1 is refused with ``executor="ray"``.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if executor == "local":
        if address is not None:
            raise ValueError(f"address is for executor='ray' only, got address={address!r}")
        return
    if workers != 1:
        raise ValueError(
            "workers sets the local executor's processes; with executor='ray' every CPU of "
            "the Ray cluster is used (to use fewer, start Ray with ray.init(num_cpus=N) or "
            "ray start --num-cpus N)"
        )
    if address is None or address == "auto":
        return
    if not isinstance(address, str):
        raise ValueError(f"address must be a string or None, got {address!r}")
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536) or "/" in host:
        raise ValueError(
            f"address must be 'auto', 'host:port' or 'ray://host:port', got {address!r}"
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
                _append_line(records_path, json.dumps(record) + "\n")
            results[_key(record)] = record
            left.pop(_key(record), None)
            done = total - len(left)
            if record.get("status") == "ok":
                estimator.add(_kind(record), float(record["time_s"]))
            if reporter is not None:
                eta = estimator.remaining(k[:3] for k in left) if left else None
                reporter.update(_progress_line(done, total, record), eta)
            elif callable(progress):
                progress(done, total, record)
    finally:
        if reporter is not None:
            reporter.close()
        # An interrupted driver (Ctrl-C, an error in a progress callback) stops its workers.
        close = getattr(finished, "close", None)
        if close is not None:
            close()


def _kind(record: dict[str, Any]) -> tuple[str, str, str]:
    return (record["domain"], record["kernel"], record["algorithm"])


def _append_line(path: str | os.PathLike, line: str) -> None:
    """Append one whole line with ``O_APPEND`` writes: no buffering splits it."""
    data = line.encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        while data:  # one write() for any record of normal size; loop for partial writes
            data = data[os.write(fd, data) :]
        os.fsync(fd)  # a finished run survives a power cut, not just a killed process
    finally:
        os.close(fd)


def _failed_record(job: Job, params: dict[str, Any], error: str) -> dict[str, Any]:
    record = _base_record(job, params)
    record.update(status="error", error=error)
    return record


def _local_runs(todo: list[Job], params: dict[str, Any], workers: int) -> Iterator[dict]:
    """Records of ``todo`` as they finish, from this process or spawned worker processes."""
    if workers == 1 or len(todo) <= 1:
        for job in todo:
            yield run_job(job, params)
        return
    # spawn: workers start clean (no inherited torch thread pools or CUDA state).
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_exit_with_parent,
        initargs=(os.getpid(),),
    )
    with pool:
        futures = {pool.submit(run_job, job, params): job for job in todo}
        try:
            for fut in as_completed(futures):
                try:
                    record = fut.result()
                except Exception as exc:  # the worker process died (OOM, signal, ...)
                    error = f"worker died: {type(exc).__name__}: {exc}"
                    record = _failed_record(futures[fut], params, error)
                yield record
        finally:
            for fut in futures:
                fut.cancel()


_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_PARENT_POLL_S = 1.0


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the sweep's driver process ``parent`` dies.

    A driver killed with SIGKILL runs no cleanup, and its idle workers would otherwise
    wait for work for as long as they live. On Linux the kernel sends SIGTERM on the
    parent's death (``prctl(PR_SET_PDEATHSIG)``); everywhere, a daemon thread also checks
    once a second whether the worker has been re-parented, and exits if so.
    """
    import signal
    import threading

    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):  # best effort: the thread below still runs
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(_PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)  # nothing to flush: only the driver writes records

    threading.Thread(target=watch, name="torchdrcpi-parent-watch", daemon=True).start()


def ray_available() -> bool:
    """Whether ``executor="ray"`` can run here (the ``ray`` extra is installed).

    Returns
    -------
    bool
    """
    try:
        _import_ray()
    except ImportError:
        return False
    return True


def _import_ray():
    """Ray, imported on first use only: it is an optional extra."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            f"executor='ray' needs Ray, which is not installed: {RAY_INSTALL_HINT}"
        ) from exc
    return ray


def _is_cuda(device: Any) -> bool:
    return device is not None and str(device).startswith("cuda")


def _check_ray_device(params: dict[str, Any]) -> None:
    device = params.get("device")
    if _is_cuda(device) and str(device) != "cuda":
        # Ray hides every GPU but the one it gives a task: that one is always "cuda".
        raise ValueError(
            f"with executor='ray' use device='cuda' (Ray assigns each run its GPU), got {device!r}"
        )


def _ray_resources(params: dict[str, Any]) -> dict[str, Any]:
    """What one run asks of Ray: a CPU, plus a GPU for a CUDA run; never retried by Ray."""
    resources: dict[str, Any] = {"num_cpus": 1, "max_retries": 0}
    if _is_cuda(params.get("device")):
        resources["num_gpus"] = 1
    return resources


def _ray_task(job: Job, params: dict[str, Any]) -> dict[str, Any]:
    """The body of one Ray task: exactly the local worker's run (single-threaded)."""
    return run_job(job, params)


def _ray_runs(todo: list[Job], params: dict[str, Any], address: str | None) -> Iterator[dict]:
    """Records of ``todo`` as they finish, one Ray task per run.

    ``max_retries=0``: a task whose worker process or node dies comes back as a failed
    record at once, which the next sweep on the same records file retries, as with the
    local executor. A Ray instance this function starts is shut down when it ends; one the
    caller initialised is left running.
    """
    ray = _import_ray()
    from ray import exceptions as ray_exceptions

    own = not ray.is_initialized()
    if own:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports sent out
        if address is None:
            # A private local instance on this machine: no dashboard to serve.
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    pending: dict[Any, Job] = {}
    try:
        task = ray.remote(**_ray_resources(params))(_ray_task)
        pending = {task.remote(job, params): job for job in todo}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            try:
                record = ray.get(ref)
            except ray_exceptions.RayError as exc:  # worker crashed, node died, task lost
                error = f"ray task died: {type(exc).__name__}: {_first_line(exc)}"
                record = _failed_record(job, params, error)
            yield record
    finally:
        for ref in pending:  # the driver stopped early: don't leave runs burning CPUs
            with contextlib.suppress(Exception):  # best effort: the cluster may be gone
                ray.cancel(ref, force=True)
        if own:
            ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


def check_params(jobs: Sequence[Job], params: dict[str, Any], local: bool = True) -> None:
    """Raise ``ValueError`` before anything runs if ``params`` are invalid for any job.

    Checks the names and values of the parameters, the device, and the memory estimate of
    each (domain, kernel, algorithm) against the memory the device has.

    Parameters
    ----------
    jobs : sequence of Job
        The runs to check.
    params : dict
        :func:`torchdrcpi.fit` keyword parameters shared by every run.
    local : bool
        The runs use this machine: check the device and the memory here too (a Ray
        sweep's runs use the cluster's nodes, whose devices this machine need not have).
    """
    if not isinstance(params, dict):
        raise TypeError(f"params must be a dict, got {type(params).__name__}")
    reserved = sorted(set(params) & {"domain", "algorithm", "kernel", "seed", "progress"})
    if reserved:
        raise ValueError(f"params must not set {reserved}: every job sets them itself")
    rest = {k: v for k, v in params.items() if k not in ("dtype", "device")}
    if "dtype" in params and params["dtype"] not in DTYPES:
        raise ValueError(f"dtype must be one of {tuple(DTYPES)}, got {params['dtype']!r}")
    dtype = DTYPES[params["dtype"]] if "dtype" in params else None
    for domain, kernel in sorted({(j.domain, j.kernel) for j in jobs}):
        dom = domains.make(domain, device=params.get("device") if local else None, dtype=dtype)
        for algorithm in sorted({j.algorithm for j in jobs}):
            config = resolve_config(domain, algorithm, kernel, rest)
            if local:
                check_memory(estimate_memory(dom, config), dom.device)


def _drop_torn_tail(path: str | os.PathLike) -> None:
    """Cut a last line the process died while writing, so the next record starts clean.

    A last line that is a whole record (only its newline is missing) gets its newline
    instead: :func:`read_records` counted it as done.
    """
    if not os.path.exists(path):
        return
    with open(path, "rb+") as f:
        data = f.read()
        if not data or data.endswith(b"\n"):
            return
        start = data.rfind(b"\n") + 1
        try:
            json.loads(data[start:].decode("utf-8", errors="replace"))
        except json.JSONDecodeError:
            f.truncate(start)
        else:
            f.write(b"\n")


def _progress_line(done: int, total: int, r: dict[str, Any]) -> str:
    head = f"[{done}/{total}] {r['domain']} {r['kernel']} {r['algorithm']} seed {r['seed']}"
    if r["status"] != "ok":
        return f"{head}: FAILED {r['error']}"
    steps = r.get("steps", math.nan)
    run = format_performance(r["success"], steps, r["return"], _is_goal(r["domain"]))
    if "success_noise_free" in r:
        run += f"; noise-free success {format_success(r['success_noise_free'])}"
    return f"{head}: {run} ({r['time_s']:.1f} s)"


@functools.cache
def _is_goal(domain_name: str) -> bool:
    """Whether the domain's episodes succeed by terminating (a goal) or by not doing so."""
    return bool(domains.make(domain_name).termination_is_success)


def _mean_std(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return mean, std


def aggregate(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and standard deviation of :data:`METRICS` per (domain, kernel, algorithm).

    Rows carry ``runs`` (successful runs) and ``failed`` (runs that crashed); metrics are
    over successful runs only.

    Parameters
    ----------
    records : iterable of dict
        Run records, as :func:`sweep` returns them.

    Returns
    -------
    list of dict
        One row per group, with ``<metric>_mean`` and ``<metric>_std`` entries.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    failed: dict[tuple[str, str, str], int] = {}
    for r in records:
        g = (r["domain"], r["kernel"], r["algorithm"])
        groups.setdefault(g, [])
        if r.get("status") == "ok":
            groups[g].append(r)
        else:
            failed[g] = failed.get(g, 0) + 1
    rows = []
    for (d, k, a), rs in groups.items():
        row: dict[str, Any] = {
            "domain": d,
            "kernel": k,
            "algorithm": a,
            "runs": len(rs),
            "failed": failed.get((d, k, a), 0),
        }
        for m in METRICS + NEWER_METRICS:
            values = [float(r[m]) for r in rs if m in r]
            if m in NEWER_METRICS and len(values) < len(rs):
                values = []  # some runs predate the metric: no mean over a subset
            mean, std = _mean_std(values) if values else (math.nan, math.nan)
            row[m], row[f"{m}_std"] = mean, std
            if m.startswith("success"):  # the worst run: "every seed", not the average
                row[f"{m}_min"] = min(values) if values else math.nan
        rows.append(row)
    return rows


def to_json(rows: list[dict[str, Any]], config: dict[str, Any]) -> str:
    """``{"config": ..., "rows": [...]}``; NaN (a group with no successful run) as null.

    Parameters
    ----------
    rows : list of dict
        :func:`aggregate` rows.
    config : dict
        What was run (as :func:`table` returns it).

    Returns
    -------
    str
        Indented JSON.
    """

    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v

    return json.dumps(
        {"config": config, "rows": [{k: clean(v) for k, v in r.items()} for r in rows]},
        indent=2,
    )


def to_markdown(rows: list[dict[str, Any]]) -> str:
    """Table I's layout: per domain and kernel, RCPI and DRCPI with mean ± std over runs.

    Parameters
    ----------
    rows : list of dict
        :func:`aggregate` rows.

    Returns
    -------
    str
        A markdown table, one line per row.
    """
    cols = [
        ("Simulation steps", "simulation_steps", "{:,.0f}"),
        ("Rollouts", "rollouts", "{:,.0f}"),
        ("Attempts", "attempts", "{:.1f}"),
        ("Time (s)", "time_s", "{:.1f}"),
        ("Success", "success", "{:.0%}"),
        ("Success noise-free", "success_noise_free", "{:.0%}"),
        ("Return", "return", "{:.4f}"),
    ]
    lines = [
        "| Domain | Kernel | Algorithm | Runs | " + " | ".join(c for c, _, _ in cols) + " |",
        "|---|---|---|---:|" + "---:|" * len(cols),
    ]
    for r in rows:
        cells = []
        for _, key, fmt in cols:
            m, s = r[key], r[f"{key}_std"]
            cell = "–" if m is None or math.isnan(m) else f"{fmt.format(m)} ± {fmt.format(s)}"
            low = r.get(f"{key}_min")
            if cell != "–" and low is not None and not math.isnan(low):
                cell += f" (min {fmt.format(low)})"
            cells.append(cell)
        runs = f"{r['runs']}" + (f" ({r['failed']} failed)" if r["failed"] else "")
        lines.append(
            f"| {r['domain']} | {r['kernel']} | {r['algorithm'].upper()} | {runs} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(lines) + "\n"


def table(
    domain_names: Sequence[str],
    kernels: Sequence[str],
    runs: int,
    *,
    seed: int = 0,
    params: dict[str, Any] | None = None,
    workers: int = 1,
    records_path: str | os.PathLike | None = None,
    progress: bool | Callable[[int, int, dict[str, Any]], None] = True,
    executor: str = "local",
    address: str | None = None,
) -> tuple[list[dict[str, Any]], dict[str, Any], list[dict[str, Any]]]:
    """Run a sweep and aggregate it: returns ``(rows, config, records)``.

    Parameters
    ----------
    domain_names, kernels : sequence of str
    runs : int
        Seeds per (domain, kernel, algorithm), ``seed .. seed + runs − 1``.
    seed, params, workers, records_path, progress, executor, address :
        As in :func:`make_jobs` and :func:`sweep`.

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
        workers=workers,
        records_path=records_path,
        progress=progress,
        executor=executor,
        address=address,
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
