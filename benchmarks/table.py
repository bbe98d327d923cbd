"""Wall time per run of a Table I sweep, and the speed-up from worker processes.

Runs the same small sweep (default: mountain car, RBF, 4 seeds × 2 algorithms) with 1 and
with N workers, prints each run's wall time and the sweep's total, and checks that the
per-run results are identical whatever the worker count.

Run: ``python benchmarks/table.py [--domain mountain_car] [--runs 4] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import time

from torchdrcpi import experiments


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--domain", default="mountain_car")
    parser.add_argument("--kernel", default="rbf")
    parser.add_argument("--runs", type=int, default=4)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    jobs = experiments.make_jobs([args.domain], [args.kernel], args.runs)
    totals, results = {}, {}
    for workers in (1, args.workers):
        t0 = time.perf_counter()
        results[workers] = experiments.sweep(jobs, workers=workers, progress=False)
        totals[workers] = time.perf_counter() - t0
    print(f"{'run':<34}{'1 worker s':>12}{f'{args.workers} workers s':>14}")
    for a, b in zip(results[1], results[args.workers], strict=True):
        name = f"{a['domain']} {a['kernel']} {a['algorithm']} seed {a['seed']}"
        print(f"{name:<34}{a['time_s']:>12.1f}{b['time_s']:>14.1f}")
    print(f"{'sweep total':<34}{totals[1]:>12.1f}{totals[args.workers]:>14.1f}")
    print(f"speed-up from {args.workers} workers: {totals[1] / totals[args.workers]:.2f}x")
    keys = ("simulation_steps", "rollouts", "attempts", "return", "success")
    same = all(
        all(a[k] == b[k] for k in keys)
        for a, b in zip(results[1], results[args.workers], strict=True)
    )
    print(f"identical results per seed: {same}")


if __name__ == "__main__":
    main()
