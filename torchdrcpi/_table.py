"""A sweep's results in words: the progress line, Table I's aggregation and its layouts."""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable
from typing import Any

from torchdrcpi import domains
from torchdrcpi._progress import format_duration, format_performance, format_success
from torchdrcpi._records_file import METRICS, NEWER_METRICS


def progress_line(done: int, total: int, r: dict[str, Any]) -> str:
    """One line on a finished run: ``[done/total] key: performance (time)``, or its error."""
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
    """The mean and the sample standard deviation; one value has no spread (NaN, not 0)."""
    n = len(values)
    mean = sum(values) / n
    std = math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else math.nan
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
        One row per group, with ``<metric>_mean`` and ``<metric>_std`` entries (the sample
        standard deviation over runs; NaN for a group of one run, whose spread is unknown).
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
    """``{"config": ..., "rows": [...]}``; NaN (a group with no successful run, or the std
    of a one-run group) as null.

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
    """Table I's layout: per domain and kernel, RCPI and DRCPI with mean ± std over runs
    (the mean alone for a group of one run).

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
            if m is None or math.isnan(m):
                cell = "–"
            elif s is None or math.isnan(s):  # one run: no spread to report
                cell = fmt.format(m)
            else:
                cell = f"{fmt.format(m)} ± {fmt.format(s)}"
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
