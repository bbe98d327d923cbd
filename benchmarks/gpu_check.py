"""One-command check of the library on a CUDA machine; prints a table (target: < 5 min).

1. the device-parametrised tests (``-k cuda``), 2. the SVM solver: torch backend on
CUDA against the NumPy backend on the CPU and libsvm (scikit-learn's SVC), one RBF
problem in 4-D per size, n = 200 … 20 000, 3. rollout throughput under an SVM policy
on the device, 4. one short fit per domain with ``device="cuda"``. Each part is
skipped (with the reason) when it cannot run; a part that fails reports its error and
the rest go on. Without CUDA it says so and exits 0: no GPU number is ever made up.

    python -m benchmarks.gpu_check [--device cuda] [--sizes 200 2000 20000] [--budget 60]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]  # the tests run from the repository root

import torchdrcpi  # noqa: E402
from torchdrcpi import domains  # noqa: E402
from torchdrcpi.svm import KernelSpec, KernelSVC, OneVsRestSVC  # noqa: E402

ROWS: list[tuple[str, str, str]] = []  # (part, item, result)


def report(part: str, item: str, result: str) -> None:
    ROWS.append((part, item, result))
    print(f"[{part}] {item}: {result}", flush=True)


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def problem(n: int, d: int, seed: int = 0):
    """The benchmark's smooth boundary with label noise (benchmarks/svm.py)."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    w = np.random.default_rng(100 + seed).normal(size=d)
    y = np.where(
        np.sin(2 * X @ w + seed) + 0.5 * X[:, 0] ** 2 - 0.2 + 0.3 * rng.normal(size=n) > 0,
        1.0,
        -1.0,
    )
    return X, y


def part_tests(timeout: float) -> None:
    cmd = [
        sys.executable,
        "-m",
        "pytest",
        "tests",
        "-q",
        "-k",
        "cuda",
        "-m",
        "not slow",
        "-p",
        "no:cacheprovider",
    ]
    t = time.perf_counter()
    try:
        out = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)
        last = (out.stdout.strip().splitlines() or ["(no output)"])[-1]
        report(
            "tests",
            "pytest -k cuda",
            f"rc={out.returncode} {last} ({time.perf_counter() - t:.0f} s)",
        )
    except subprocess.TimeoutExpired:
        report("tests", "pytest -k cuda", f"timed out after {timeout:.0f} s")


def _objective(X, alpha_y, spec: KernelSpec) -> float:
    S = torch.as_tensor(X)
    c = torch.as_tensor(alpha_y, dtype=torch.float64)
    nz = c != 0
    K = spec.matrix(S[nz], S[nz])
    return float(0.5 * c[nz] @ K @ c[nz] - c[nz].abs().sum())


def part_svm(device: torch.device, sizes, budget: float) -> None:
    from sklearn.svm import SVC

    spec = KernelSpec("rbf", 1.0)
    KernelSVC(backend="torch", device=device).fit(*problem(100, 4))  # warm-up (CUDA context)
    for n in sizes:
        X, y = problem(n, 4, seed=n)
        cells = []
        t = time.perf_counter()
        m = KernelSVC(C=10.0, backend="torch", device=device).fit(X, y)
        sync(device)
        t_t = time.perf_counter() - t
        obj_t = m.objective_
        cells.append(f"torch/{device.type} {t_t:.3f} s ({m.n_iter_} it)")
        # The CPU references only where they fit the time budget (n = 20 000 can take minutes).
        if n <= 5000 or budget > 120:
            t = time.perf_counter()
            ref_np = KernelSVC(C=10.0, backend="numpy").fit(X, y)
            cells.append(f"numpy/cpu {time.perf_counter() - t:.3f} s")
            obj_t_rel = abs(obj_t - ref_np.objective_) / abs(ref_np.objective_)
            cells.append(f"|Δobj| torch vs numpy {obj_t_rel:.1e}")
        t = time.perf_counter()
        sk = SVC(C=10.0, kernel="rbf", gamma=1.0, tol=1e-3).fit(X, y)
        t_s = time.perf_counter() - t
        c = np.zeros(n)
        c[sk.support_] = sk.dual_coef_[0]
        obj_s = _objective(X, c, spec) if n <= 20000 else float("nan")
        cells.append(f"libsvm {t_s:.3f} s, |Δobj|/obj {abs(obj_t - obj_s) / abs(obj_s):.1e}")
        report("svm", f"rbf d=4 n={n}", "; ".join(cells))


def part_rollouts(device: torch.device) -> None:
    from torchdrcpi.policies import SVMPolicy
    from torchdrcpi.rollouts import estimate_q

    for name in ("mountain_car", "acrobot"):
        try:
            domain = domains.make(name, device=device)
            gen = torch.Generator(device=device).manual_seed(0)
            sets = []
            for _ in range(domain.n_actions):
                z = torch.rand(
                    300, domain.state_dim, generator=gen, device=device, dtype=domain.dtype
                )
                lab = torch.rand(300, generator=gen, device=device) < 0.5
                sets.append((z * 2 - 1, torch.where(lab, 1.0, -1.0).to(domain.dtype)))
            policy = SVMPolicy(domain, OneVsRestSVC(C=10.0, device=device).fit(sets))
            states = domain.sample_uniform(100, gen)
            sync(device)
            t = time.perf_counter()
            est = estimate_q(domain, policy, states, 50, 100, gen)
            sync(device)
            dt = time.perf_counter() - t
            report(
                "rollouts",
                f"{name} K=50 H=100 300 SV/action",
                f"{est.simulation_steps / dt:,.0f} transitions/s",
            )
        except Exception as exc:  # report and go on
            report("rollouts", name, f"FAILED {type(exc).__name__}: {exc}")


def part_fits(device: torch.device) -> None:
    for name in domains.available():
        try:
            t = time.perf_counter()
            res = torchdrcpi.fit(
                name, device=str(device), max_iterations=2, evaluation_episodes=10, progress=False
            )
            report(
                "fit",
                f"{name} drcpi rbf, 2 iterations",
                f"{time.perf_counter() - t:.1f} s, {res.iterations} iterations, "
                f"stopped by {res.stopped_by}",
            )
        except Exception as exc:
            report("fit", name, f"FAILED {type(exc).__name__}: {exc}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--device", default="cuda")
    ap.add_argument("--sizes", type=int, nargs="*", default=[200, 2000, 20000])
    ap.add_argument("--budget", type=float, default=60.0, help="seconds for the test part")
    ap.add_argument("--skip", nargs="*", default=[], choices=["tests", "svm", "rollouts", "fit"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    device = torch.device(args.device)
    if device.type == "cuda" and not torch.cuda.is_available():
        print("no CUDA device on this machine: nothing to check (no GPU numbers are produced)")
        return
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu"
    print(f"device {device} ({name}), torch {torch.__version__}", flush=True)
    t0 = time.perf_counter()
    parts = {
        "tests": lambda: part_tests(args.budget),
        "svm": lambda: part_svm(device, args.sizes, args.budget),
        "rollouts": lambda: part_rollouts(device),
        "fit": lambda: part_fits(device),
    }
    for part, fn in parts.items():
        if part in args.skip:
            report(part, "-", "skipped (--skip)")
            continue
        try:
            fn()
        except Exception as exc:
            report(part, "-", f"FAILED {type(exc).__name__}: {exc}")
    print(f"\nsummary on {name} ({time.perf_counter() - t0:.0f} s)")
    width = max(len(r[1]) for r in ROWS)
    for part, item, result in ROWS:
        print(f"{part:<9} {item:<{width}}  {result}")


if __name__ == "__main__":
    main()
