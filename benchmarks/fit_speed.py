"""Full DRCPI fits, this working tree against an older git revision, in the same run.

For each domain (seed 0, the library's defaults, default threads of each revision) a fresh
process runs ``torchdrcpi.fit`` and reports its wall time, the time in each phase
(evaluation, rollouts, SVM fits, boundary projections, from the library's
``torchdrcpi.<phase>`` profiler labels in a second, profiled run of the same fit), the
transitions per second of the rollouts and of the evaluation, and the final success rate.
The older revision is checked out side by side with ``git worktree`` (removed afterwards).
With ``--busy`` every fit is repeated while one competing CPU-bound process
(``yes > /dev/null``) runs, and the ratio busy / quiet is printed.

Run: ``python -m benchmarks.fit_speed [--revision ac646b5] [--domains pendulum ...]
[--busy] [--set NAME=VALUE ...]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from torchdrcpi.cli import _parse_set  # the command line's NAME=VALUE rules

ROOT = Path(__file__).resolve().parents[1]

# Runs in a fresh interpreter against whichever torchdrcpi PYTHONPATH selects: the fit once
# as is (its wall time) and once under torch.profiler.profile, whose torchdrcpi.<phase>
# labels (record_function scopes in the library's hot functions) give the time in each
# phase: the union of a label's intervals, so that nested calls count once. A revision
# without the labels reports no phases. The profiled run is slower (the profiler records
# every tensor operation: ~4x for a small mountain-car fit), so the phases are its
# fractions scaled to the unprofiled wall time: an estimate, as the profiler slows phases
# of many small operations (the episode engine) more than the SVM's large ones.
CHILD = r"""
import json, sys, time
import torch
import torchdrcpi
PHASES = {"torchdrcpi.evaluation": "evaluation", "torchdrcpi.rollouts": "rollouts",
          "torchdrcpi.svm.fit": "svm", "torchdrcpi.boundary": "projections",
          "torchdrcpi.simulate": "engine"}
params = json.loads(sys.argv[2])
seen = []  # the threads the fit runs with (it restores the caller's setting after)
def fit(progress=False):
    return torchdrcpi.fit(sys.argv[1], seed=int(sys.argv[3]), progress=progress, **params)
t = time.perf_counter()
try:  # a progress callable sees the fit's own thread setting
    r = fit(lambda record: seen.append(torch.get_num_threads()))
except (TypeError, ValueError):  # a revision without progress callables
    t = time.perf_counter()
    r = fit()
wall = time.perf_counter() - t
threads = seen[0] if seen else torch.get_num_threads()
activities = [torch.profiler.ProfilerActivity.CPU]
t = time.perf_counter()
with torch.profiler.profile(activities=activities) as prof:
    fit()
profiled = time.perf_counter() - t
spans = {}
raw = getattr(prof.profiler, "kineto_results", None)
if raw is not None:  # torch's raw events: parsing all into FunctionEvents takes minutes
    for e in raw.events():
        if e.name() in PHASES:
            spans.setdefault(PHASES[e.name()], []).append((e.start_ns(), e.end_ns()))
else:
    for e in prof.events():
        if e.name in PHASES:
            span = (1000 * e.time_range.start, 1000 * e.time_range.end)
            spans.setdefault(PHASES[e.name], []).append(span)
def union(intervals):  # nanoseconds covered by at least one interval
    total, end = 0, None
    for a, b in sorted(intervals):
        if end is None or a > end:
            total, end = total + b - a, b
        elif b > end:
            total, end = total + b - end, b
    return total
scale = wall / profiled
phases = {k: union(v) * 1e-9 * scale for k, v in spans.items()}
spec = r.speculative
evaluated = r.evaluation_steps + r.evaluation.total_steps + getattr(spec, "evaluation_steps", 0)
print(json.dumps({
    "wall": wall, "profiled": profiled, "phases": phases, "threads": threads,
    "steps": {"rollouts": r.simulation_steps + getattr(spec, "simulation_steps", 0),
              "evaluation": evaluated},
    "success": r.evaluation.success_rate, "iterations": r.iterations, "attempts": r.attempts,
    "rollouts": r.rollouts, "simulation_steps": r.simulation_steps,
    "mean_return": r.evaluation.mean_return, "evaluation_steps": r.evaluation_steps,
}))
"""


def run_fit(pythonpath: Path, domain: str, params: dict, threads: int | None, seed: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(pythonpath)}
    if threads is not None:
        env["OMP_NUM_THREADS"] = str(threads)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, domain, json.dumps(params), str(seed)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
        cwd=pythonpath,  # `python -c` puts the working directory first on sys.path
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _mean(runs: list[dict]) -> dict:
    """Seed-averaged record: means of times, counts and success; attempts summed."""
    n = len(runs)
    out = {k: sum(r[k] for r in runs) / n for k in ("wall", "success")}
    out["threads"] = runs[0]["threads"]
    out["iterations"] = sum(r["iterations"] for r in runs)
    out["attempts"] = sum(r["attempts"] for r in runs)
    # what the fits learned, seed by seed (older revisions may not report every key)
    out["outcome"] = [
        [r.get(k) for k in ("iterations", "attempts", "simulation_steps", "mean_return")]
        for r in runs
    ]
    out["evaluation_steps"] = sum(r.get("evaluation_steps") or 0 for r in runs) / n
    for key in ("phases", "steps"):
        names = {k for r in runs for k in r[key]}
        out[key] = {k: sum(r[key].get(k, 0) for r in runs) / n for k in names}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--revision", default="ac646b5", help="older revision to compare with")
    parser.add_argument("--domains", nargs="+", default=["pendulum", "mountain_car", "acrobot"])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--busy", action="store_true", help="also with a competing process")
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[])
    parser.add_argument(
        "--tree-set",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="a parameter for this tree's fits only (one the older revision does not know)",
    )
    parser.add_argument(
        "--baseline-threads",
        type=int,
        default=1,
        help="also run the older revision with this many threads (0: skip)",
    )
    args = parser.parse_args()
    params, tree_params = _parse_set(args.set), _parse_set(args.set + args.tree_set)
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old), args.revision],
            check=True,
        )
        try:
            rows = []
            for domain in args.domains:
                variants = [(args.revision, old, None)]
                if args.baseline_threads:
                    variants.append(
                        (f"{args.revision}/{args.baseline_threads}t", old, args.baseline_threads)
                    )
                variants.append(("this tree", ROOT, None))
                for label, path, threads in variants:
                    p = tree_params if path == ROOT else params
                    runs = [run_fit(path, domain, p, threads, s) for s in args.seeds]
                    res = _mean(runs)
                    if args.busy:
                        hog = subprocess.Popen("yes > /dev/null", shell=True)
                        try:
                            busy = [run_fit(path, domain, p, threads, s) for s in args.seeds]
                            res["busy"] = _mean(busy)["wall"]
                        finally:
                            hog.kill()
                            subprocess.run("pkill -x yes", shell=True, check=False)
                    rows.append((domain, label, res))
                    print(f"  done {domain} @ {label}: {res['wall']:.1f} s", file=sys.stderr)
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False
            )
    head = (
        f"{'domain':<13} {'revision':<12} {'thr':>3} {'wall s':>7} {'eval s':>7} "
        f"{'roll s':>7} {'svm s':>6} {'proj s':>6} {'roll Mt/s':>9} {'eval Mt/s':>9} "
        f"{'it/att':>6} {'success':>7}"
        + (f" {'busy s':>7} {'busy/quiet':>10}" if args.busy else "")
    )
    print(f"seeds {args.seeds} (times and success: means over the seeds; it/att: totals)")
    if args.set or args.tree_set:
        print(f"parameters: {params}; this tree: {tree_params}")
    print(head)
    base, outcomes = {}, {}
    for domain, label, r in rows:
        ph, st = r["phases"], r["steps"]
        roll_rate = st.get("rollouts", 0) / ph["rollouts"] / 1e6 if ph.get("rollouts") else 0
        eval_rate = st.get("evaluation", 0) / ph["evaluation"] / 1e6 if ph.get("evaluation") else 0

        def phase(name: str, width: int, ph: dict = ph) -> str:
            # "-": a revision without the profiler labels
            return f"{ph[name]:>{width}.2f}" if name in ph else f"{'-':>{width}}"

        line = (
            f"{domain:<13} {label:<12} {r['threads']:>3} {r['wall']:>7.2f} "
            f"{phase('evaluation', 7)} {phase('rollouts', 7)} "
            f"{phase('svm', 6)} {phase('projections', 6)} {roll_rate:>9.2f} "
            f"{eval_rate:>9.2f} {r['iterations']:>2}/{r['attempts']:<3} "
            f"{100 * r['success']:>6.0f}%"
        )
        if args.busy:
            line += f" {r['busy']:>7.2f} {r['busy'] / r['wall']:>10.2f}"
        print(line)
        if label != "this tree":
            base.setdefault(domain, {})[label] = r["wall"]
            outcomes[domain] = r["outcome"]
        else:
            ups = ", ".join(f"{w / r['wall']:.2f}x over {k}" for k, w in base[domain].items())
            same = outcomes[domain] == r["outcome"]
            print(
                f"{'':<13} speed-up {ups}; same fits as {args.revision} (iterations, "
                f"attempts, rollout transitions, final return, every seed): "
                f"{'yes' if same else 'NO'}"
            )


if __name__ == "__main__":
    main()
