"""Wall time per run of a Table I sweep, and the speed-up from worker processes or Ray.

Runs the same small sweep (default: mountain car, RBF, 4 seeds × 2 algorithms) with 1 and
with N workers (and, with ``--ray``, as Ray tasks on a local Ray instance), prints each
run's wall time, the sweep's total and its runs per minute, and checks that the per-run
results are identical whatever the executor and worker count.

Run: ``python -m benchmarks.table [--domain mountain_car] [--runs 4] [--workers 2] [--ray]
[--set NAME=VALUE ...]``.
"""

from __future__ import annotations

import argparse
import os
import time

from torchdrcpi import experiments
from torchdrcpi.cli import _parse_set


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="mountain_car")
    parser.add_argument("--kernel", default="rbf")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--ray", action="store_true", help="also run it on a local Ray instance")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[])
    args = parser.parse_args()
    params = _parse_set(args.set)
    jobs = experiments.make_jobs([args.domain], [args.kernel], args.runs)
    totals, results = {}, {}
    for workers in (1, args.workers):
        t0 = time.perf_counter()
        results[f"{workers}w"] = experiments.sweep(
            jobs, params=params, workers=workers, progress=False
        )
        totals[f"{workers}w"] = time.perf_counter() - t0
    startup = None
    if args.ray:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
        import ray

        t0 = time.perf_counter()  # started here so that its start-up is timed apart
        ray.init(include_dashboard=False, log_to_driver=False)
        startup = time.perf_counter() - t0
        t0 = time.perf_counter()
        results["ray"] = experiments.sweep(jobs, params=params, executor="ray", progress=False)
        totals["ray"] = time.perf_counter() - t0
        ray.shutdown()
    names = {"1w": "1 worker", f"{args.workers}w": f"{args.workers} workers", "ray": "ray"}
    cols = list(results)
    print(f"{'run (s)':<34}" + "".join(f"{names[c]:>12}" for c in cols))
    for rs in zip(*results.values(), strict=True):
        a = rs[0]
        name = f"{a['domain']} {a['kernel']} {a['algorithm']} seed {a['seed']}"
        print(f"{name:<34}" + "".join(f"{r['time_s']:>12.1f}" for r in rs))
    print(f"{'sweep total (s)':<34}" + "".join(f"{totals[c]:>12.1f}" for c in cols))
    rate = "".join(f"{60 * len(jobs) / totals[c]:>12.1f}" for c in cols)
    print(f"{'runs per minute':<34}{rate}")
    if startup is not None:
        print(f"ray.init (local instance, not in the ray total): {startup:.1f} s")
    for c in cols[1:]:
        print(f"speed-up of {names[c]} over 1 worker: {totals['1w'] / totals[c]:.2f}x")
    keys = ("simulation_steps", "rollouts", "attempts", "return", "success", "curve")
    same = all(
        all(rs[0][k] == r[k] for k in keys for r in rs)
        for rs in zip(*results.values(), strict=True)
    )
    print(f"identical results per seed: {same}")
    print(f"load average at the end (1, 5, 15 min): {os.getloadavg()}")


if __name__ == "__main__":
    main()
