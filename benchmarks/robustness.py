"""Does ``fit`` work on every seed? Success with and without the control noise, per row.

Runs the library's defaults (and, with ``--recipe paper``, the paper's method) for the
chosen domains × kernels × algorithms over a range of seeds, with resumable records (one
JSON-lines file per recipe and parameter set under ``--records``; rerun the same command to
resume after an interruption), on local worker processes or Ray. Prints per row: runs,
crashed runs, the minimum / median / mean success with the noise and without it (the same
policy, the same initial states, ``noise_std = 0``), the runs under 90% on either, and the
mean simulation steps (rollout transitions).

Run::

    python -m benchmarks.robustness --domain mountain_car --seeds 0-29 --workers 2
    python -m benchmarks.robustness --domain all --kernel all --algorithm all --seeds 0-29 \\
        --recipe library --recipe paper --records docs/results/robustness

A full run (3 domains × 2 kernels × 2 algorithms × 30 seeds × 2 recipes) takes a few hours
on a 2-core CPU; the acrobot's RCPI rows dominate.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import statistics
import sys

from benchmarks._common import RECORDS, parse_seeds
from torchdrcpi import domains, experiments
from torchdrcpi.cli import _parse_set
from torchdrcpi.config import ALGORITHMS, KERNELS

BUILTIN = ("pendulum", "mountain_car", "acrobot")


def records_file(folder: str, recipe: str, params: dict) -> str:
    """One records file per recipe and parameter set (a resume never mixes them)."""
    tag = hashlib.sha256(json.dumps(params, sort_keys=True).encode()).hexdigest()[:8]
    return os.path.join(folder, f"{recipe}.jsonl" if not params else f"{recipe}-{tag}.jsonl")


def summarize(records: list[dict]) -> list[dict]:
    """Per (domain, kernel, algorithm): the worst, median and mean success, both ways."""
    groups: dict[tuple, list[dict]] = {}
    for r in records:
        groups.setdefault((r["domain"], r["kernel"], r["algorithm"]), []).append(r)
    rows = []
    for (d, k, a), rs in groups.items():
        ok = [r for r in rs if r.get("status") == "ok"]
        row = {"domain": d, "kernel": k, "algorithm": a, "runs": len(ok)}
        row["crashed"] = len(rs) - len(ok)
        for m in ("success", "success_noise_free"):
            v = [r[m] for r in ok if m in r]
            row[m] = (min(v), statistics.median(v), statistics.fmean(v)) if v else None
        row["under_90"] = sorted(
            r["seed"]
            for r in ok
            if r["success"] < 0.9 or r.get("success_noise_free", r["success"]) < 0.9
        )
        row["simulation_steps"] = statistics.fmean(r["simulation_steps"] for r in ok) if ok else 0
        row["time_s"] = statistics.fmean(r["time_s"] for r in ok) if ok else 0
        rows.append(row)
    return rows


def to_markdown(rows: list[dict], recipe: str) -> str:
    """The summary rows as a markdown table."""

    def trio(t):
        return "–" if t is None else " / ".join(f"{100 * x:.0f}" for x in t)

    lines = [
        f"recipe: {recipe}",
        "",
        "| Domain | Kernel | Algorithm | Runs | Crashed | Success min / median / mean (%) "
        "| Noise-free min / median / mean (%) | Seeds under 90% | Simulation steps | Time (s) |",
        "|---|---|---|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        under = ", ".join(map(str, r["under_90"])) or "none"
        lines.append(
            f"| {r['domain']} | {r['kernel']} | {r['algorithm'].upper()} | {r['runs']} | "
            f"{r['crashed']} | {trio(r['success'])} | {trio(r['success_noise_free'])} | "
            f"{under} | {r['simulation_steps']:,.0f} | {r['time_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", action="append", help="a domain, or all (default: all)")
    parser.add_argument("--kernel", action="append", help="rbf, poly or all (default: all)")
    parser.add_argument("--algorithm", action="append", help="drcpi, rcpi or all (default: all)")
    parser.add_argument("--seeds", default="0-29", help="e.g. 0-29 or 0-9,100-104")
    parser.add_argument("--recipe", action="append", help="library and/or paper (default: library)")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--executor", choices=experiments.EXECUTORS, default="local")
    parser.add_argument("--address", default=None, help="Ray cluster address")
    parser.add_argument("--records", default=str(RECORDS / "robustness"), help="records folder")
    parser.add_argument("--out", default=None, help="also write the tables (markdown) here")
    args = parser.parse_args(argv)

    def choose(given, allowed):
        picked = list(allowed) if not given or "all" in given else given
        bad = [x for x in picked if x not in allowed]
        if bad:
            parser.error(f"unknown {bad}; allowed: {list(allowed)} or all")
        return picked

    names = choose(args.domain, [*BUILTIN, *[d for d in domains.available() if d not in BUILTIN]])
    kernels, algorithms = choose(args.kernel, KERNELS), choose(args.algorithm, ALGORITHMS)
    recipes = choose(args.recipe or ["library"], ("library", "paper"))
    seeds = parse_seeds(args.seeds)
    params = _parse_set(args.set)
    os.makedirs(args.records, exist_ok=True)
    jobs = [
        experiments.Job(d, k, a, s)
        for d in names
        for k in kernels
        for a in algorithms
        for s in seeds
    ]
    out = []
    for recipe in recipes:
        run_params = {**params, **({"recipe": "paper"} if recipe == "paper" else {})}
        path = records_file(args.records, recipe, params)
        print(f"{recipe}: {len(jobs)} runs, records in {path}", file=sys.stderr)
        records = experiments.sweep(
            jobs,
            params=run_params,
            workers=args.workers,
            records_path=path,
            executor=args.executor,
            address=args.address,
        )
        text = to_markdown(summarize(records), recipe + (f" {params}" if params else ""))
        print(text)
        out.append(text)
    if args.out:
        from torchdrcpi._io import atomic_write

        atomic_write(args.out, "\n".join(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
