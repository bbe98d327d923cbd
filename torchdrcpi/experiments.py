"""The Table I harness: many seeded RCPI/DRCPI runs, aggregated as in the paper.

A *sweep* runs every (domain, kernel, algorithm, seed) job once. RCPI and DRCPI get the same
parameters except how probe states are chosen (SPEC §5). Runs are independent, so they run
in worker processes (``workers``); each run is single-threaded and seeded by its own seed,
so its result does not depend on the worker count. Every finished run is appended at once to
a JSON-lines *records* file: an interrupted sweep resumes from it, and a run that crashed is
written with its error (and retried on resume), never dropped.
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import torch

from torchdrcpi import domains
from torchdrcpi.algorithms import ALGORITHMS, KERNELS
from torchdrcpi.api import DTYPES, fit, resolve_config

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
RECORD_FORMAT_VERSION = 1


@dataclass(frozen=True)
class Job:
    """One run of a sweep."""

    domain: str
    kernel: str
    algorithm: str
    seed: int

    @property
    def key(self) -> tuple[str, str, str, int]:
        return (self.domain, self.kernel, self.algorithm, self.seed)


def make_jobs(
    domain_names: Sequence[str], kernels: Sequence[str], runs: int, seed: int = 0
) -> list[Job]:
    """All (domain, kernel, algorithm, seed) jobs, seeds ``seed .. seed + runs − 1``."""
    for name in domain_names:
        if name not in domains.available():
            raise ValueError(f"unknown domain {name!r}; available: {domains.available()}")
    for k in kernels:
        if k not in KERNELS:
            raise ValueError(f"unknown kernel {k!r}; allowed: {KERNELS}")
    if isinstance(runs, bool) or not isinstance(runs, int) or runs < 1:
        raise ValueError(f"runs must be an integer >= 1, got {runs!r}")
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
    """Run one job single-threaded and return its JSON-able record (never raises)."""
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
            **{"return": r.evaluation.mean_return, "success": r.evaluation.success_rate},
        )
    except Exception as exc:  # a crashed run is reported, not dropped
        record.update(status="error", error=f"{type(exc).__name__}: {exc}")
        record["traceback"] = traceback.format_exc()
    finally:
        torch.set_num_threads(threads)
    return record


def read_records(path: str | os.PathLike) -> list[dict[str, Any]]:
    """The records of a (possibly interrupted) sweep; a torn last line is ignored."""
    if not os.path.exists(path):
        return []
    records = []
    with open(path, encoding="utf-8") as f:
        lines = f.read().splitlines()
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            if i == len(lines) - 1:
                continue  # the process died while writing it: that run reruns
            raise ValueError(f"{os.fspath(path)!r} line {i + 1} is not a JSON record") from None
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
) -> list[dict[str, Any]]:
    """Run ``jobs`` (skipping those already in ``records_path``) and return all records.

    Parameters
    ----------
    jobs : sequence of Job
    params : dict, optional
        :func:`torchdrcpi.fit` keyword parameters shared by every run.
    workers : int
        Worker processes; 1 runs in this process.
    records_path : path-like, optional
        JSON-lines file: finished runs are appended as they complete and skipped on a rerun
        (runs recorded with an error are retried).
    progress : bool or callable
        True prints one line per finished run to stderr; a callable gets
        ``(done, total, record)``.
    """
    params = dict(params or {})
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    check_params(jobs, params)
    previous = read_records(records_path) if records_path else []
    done = {_key(r): r for r in previous if r.get("status") == "ok"}
    mismatched = [r for r in done.values() if r.get("params", {}) != params]
    if mismatched:
        raise ValueError(
            f"{os.fspath(records_path)!r} holds runs made with other parameters "
            f"({mismatched[0].get('params')}); use another records file"
        )
    if records_path:
        _drop_torn_tail(records_path)
    todo = [j for j in jobs if j.key not in done]
    wanted = {j.key for j in jobs}
    results = {k: r for k, r in done.items() if k in wanted}
    total, finished = len(jobs), len(results)

    def report(record: dict[str, Any]) -> None:
        nonlocal finished
        finished += 1
        if records_path:
            with open(records_path, "a", encoding="utf-8") as f:
                f.write(json.dumps(record) + "\n")
        results[_key(record)] = record
        if progress is True:
            print(_progress_line(finished, total, record), file=sys.stderr, flush=True)
        elif callable(progress):
            progress(finished, total, record)

    if workers == 1 or len(todo) <= 1:
        for job in todo:
            report(run_job(job, params))
    else:
        # spawn: workers start clean (no inherited torch thread pools or CUDA state).
        with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
            futures = {pool.submit(run_job, job, params): job for job in todo}
            for fut in as_completed(futures):
                try:
                    record = fut.result()
                except Exception as exc:  # the worker process died (OOM, signal, ...)
                    record = _base_record(futures[fut], params)
                    record.update(status="error", error=f"worker died: {type(exc).__name__}: {exc}")
                report(record)
    return [results[j.key] for j in jobs]


def check_params(jobs: Sequence[Job], params: dict[str, Any]) -> None:
    """Raise ``ValueError`` before anything runs if ``params`` are invalid for any job."""
    rest = {k: v for k, v in params.items() if k not in ("dtype", "device")}
    if "dtype" in params and params["dtype"] not in DTYPES:
        raise ValueError(f"dtype must be one of {tuple(DTYPES)}, got {params['dtype']!r}")
    for domain, kernel in sorted({(j.domain, j.kernel) for j in jobs}):
        resolve_config(domain, "drcpi", kernel, rest)


def _drop_torn_tail(path: str | os.PathLike) -> None:
    """Cut a last line the process died while writing, so the next record starts clean."""
    if not os.path.exists(path):
        return
    with open(path, "rb+") as f:
        data = f.read()
        if data and not data.endswith(b"\n"):
            f.truncate(data.rfind(b"\n") + 1)


def _progress_line(done: int, total: int, r: dict[str, Any]) -> str:
    head = f"[{done}/{total}] {r['domain']} {r['kernel']} {r['algorithm']} seed {r['seed']}"
    if r["status"] != "ok":
        return f"{head}: FAILED {r['error']}"
    return f"{head}: {r['time_s']:.1f} s, return {r['return']:.4f}, success {r['success']:.0%}"


def _mean_std(values: list[float]) -> tuple[float, float]:
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return mean, std


def aggregate(records: Iterable[dict[str, Any]]) -> list[dict[str, Any]]:
    """Mean and standard deviation of :data:`METRICS` per (domain, kernel, algorithm).

    Rows carry ``runs`` (successful runs) and ``failed`` (runs that crashed); metrics are
    over successful runs only.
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
        for m in METRICS:
            mean, std = _mean_std([float(r[m]) for r in rs]) if rs else (math.nan, math.nan)
            row[m], row[f"{m}_std"] = mean, std
        rows.append(row)
    return rows


def to_json(rows: list[dict[str, Any]], config: dict[str, Any]) -> str:
    """``{"config": ..., "rows": [...]}``; NaN (a group with no successful run) as null."""

    def clean(v):
        return None if isinstance(v, float) and math.isnan(v) else v

    return json.dumps(
        {"config": config, "rows": [{k: clean(v) for k, v in r.items()} for r in rows]},
        indent=2,
    )


def to_markdown(rows: list[dict[str, Any]]) -> str:
    """Table I's layout: per domain and kernel, RCPI and DRCPI with mean ± std over runs."""
    cols = [
        ("Simulation steps", "simulation_steps", "{:,.0f}"),
        ("Rollouts", "rollouts", "{:,.0f}"),
        ("Attempts", "attempts", "{:.1f}"),
        ("Time (s)", "time_s", "{:.1f}"),
        ("Return", "return", "{:.4f}"),
        ("Success", "success", "{:.0%}"),
    ]
    lines = [
        "| Domain | Kernel | Algorithm | Runs | " + " | ".join(c for c, _, _ in cols) + " |",
        "|---|---|---|---:|" + "---:|" * len(cols),
    ]
    for r in rows:
        cells = []
        for _, key, fmt in cols:
            m, s = r[key], r[f"{key}_std"]
            cells.append(
                "–" if m is None or math.isnan(m) else f"{fmt.format(m)} ± {fmt.format(s)}"
            )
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
) -> tuple[list[dict[str, Any]], dict[str, Any], list[dict[str, Any]]]:
    """Run a sweep and aggregate it: returns ``(rows, config, records)``."""
    jobs = make_jobs(domain_names, kernels, runs, seed)
    t0 = time.perf_counter()
    records = sweep(
        jobs, params=params, workers=workers, records_path=records_path, progress=progress
    )
    config = {
        "domains": list(domain_names),
        "kernels": list(kernels),
        "runs": runs,
        "seed": seed,
        "params": dict(params or {}),
        "workers": workers,
        "wall_time_s": time.perf_counter() - t0,
        "torch": torch.__version__,
    }
    return aggregate(records), config, records
