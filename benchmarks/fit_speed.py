"""Full DRCPI fits, this working tree against an older git revision, in the same run.

For each domain (seed 0, the library's defaults, default threads of each revision) a fresh
process runs ``torchdrcpi.fit`` and reports its wall time, the time in each phase
(evaluation, rollouts, SVM fits, boundary projections), the transitions per second of the
rollouts and of the evaluation, and the final success rate. The older revision is checked
out side by side with ``git worktree`` (removed afterwards). With ``--busy`` every fit is
repeated while one competing CPU-bound process (``yes > /dev/null``) runs, and the ratio
busy / quiet is printed.

Run: ``python benchmarks/fit_speed.py [--revision ac646b5] [--domains pendulum ...]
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

# Runs in a fresh interpreter against whichever torchdrcpi PYTHONPATH selects. It wraps
# the phase functions under the names either revision uses (the older one calls
# estimate_q / evaluate per attempt, the newer estimate_q_many / evaluate_many per batch).
CHILD = r"""
import collections, json, sys, time
import torch
import torchdrcpi, torchdrcpi.algorithms as A, torchdrcpi.api as API
T = collections.defaultdict(float)
steps = collections.Counter()

def timed(mod, name, phase, count=None):
    f = getattr(mod, name, None)
    if f is None:
        return
    def g(*a, **k):
        t = time.perf_counter()
        out = f(*a, **k)
        T[phase] += time.perf_counter() - t
        if count is not None:
            steps[phase] += count(out)
        return out
    setattr(mod, name, g)

q_steps = lambda out: sum(q.simulation_steps for q in (out if isinstance(out, list) else [out]))
def ev_steps(out):
    if isinstance(out, tuple):  # the batched evaluation: (evaluations, transitions)
        return out[1]
    return sum(e.steps for e in (out if isinstance(out, list) else [out]))
for name in ("evaluate", "evaluate_many", "_evaluate_blocks"):
    timed(A, name, "evaluation", ev_steps)
timed(API, "evaluate", "evaluation", ev_steps)  # the older revision's final evaluation
for name in ("estimate_q", "estimate_q_many", "estimate_q_adaptive_many"):
    timed(A, name, "rollouts", q_steps)
timed(A, "project_support_vectors", "projections")
fit_svm = A.OneVsRestSVC.fit
def svm(self, *a, **k):
    t = time.perf_counter()
    out = fit_svm(self, *a, **k)
    T["svm"] += time.perf_counter() - t
    return out
A.OneVsRestSVC.fit = svm
threads = []
loop = API.policy_iteration
def run_loop(*a, **k):
    threads.append(torch.get_num_threads())  # what the fit runs with, before any restore
    return loop(*a, **k)
API.policy_iteration = run_loop
params = json.loads(sys.argv[2])
t = time.perf_counter()
r = torchdrcpi.fit(sys.argv[1], seed=int(sys.argv[3]), progress=False, **params)
wall = time.perf_counter() - t
print(json.dumps({
    "wall": wall, "phases": dict(T), "steps": dict(steps), "threads": threads[0],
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
        line = (
            f"{domain:<13} {label:<12} {r['threads']:>3} {r['wall']:>7.2f} "
            f"{ph.get('evaluation', 0):>7.2f} {ph.get('rollouts', 0):>7.2f} "
            f"{ph.get('svm', 0):>6.2f} {ph.get('projections', 0):>6.2f} {roll_rate:>9.2f} "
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
