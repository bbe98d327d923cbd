"""Fit and decision-function speed of torchdrcpi.svm against libsvm (scikit-learn's SVC).

Three one-vs-rest problems per row (one per action, as in the RL loop), C = 10,
tol = 1e-3; RBF (gamma 1) and POLY (degree 4, gamma 1, coef0 1); 2-D and 4-D.
Columns: ours batched (OneVsRestSVC, one batched solve, NumPy backend), ours one by
one (three KernelSVC fits), ours batched with the torch backend on ``--device``
(default CPU), scikit-learn SVC three times, all in this run, best of ``--repeat``.
Then decision_function throughput on 10^5 points. Everything on one CPU thread.

    python -m benchmarks.svm [--repeat 3] [--quick] [--device cuda] [--sizes 200 2000]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # before NumPy loads BLAS: libsvm is single-threaded

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from sklearn.svm import SVC  # noqa: E402

from torchdrcpi.svm import KernelSVC, OneVsRestSVC  # noqa: E402

KERNELS = {
    "rbf": dict(kernel="rbf", gamma=1.0),
    "poly4": dict(kernel="poly", degree=4, gamma=1.0, coef0=1.0),
}


def problem(n: int, d: int, action: int, noise: float = 0.3):
    """Smooth boundary plus label noise (most support vectors at the bound, as in RL data)."""
    rng = np.random.default_rng(action)
    X = rng.uniform(-1, 1, (n, d))
    w = np.random.default_rng(100 + action).normal(size=d)
    f = np.sin(2 * X @ w + action) + 0.5 * X[:, 0] ** 2 - 0.2
    y = np.where(f + noise * rng.normal(size=n) > 0, 1.0, -1.0)
    return X, y


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="n = 200, 800 only")
    ap.add_argument("--device", default="cpu", help="device of the torch-backend column")
    ap.add_argument("--sizes", type=int, nargs="*", help="problem sizes (overrides --quick)")
    ap.add_argument("--no-decision", action="store_true", help="skip the decision table")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sizes = (200, 800) if args.quick else (200, 800, 2000)
    sizes = tuple(args.sizes) if args.sizes else sizes
    dev = torch.device(args.device)

    # Warm-up (imports, first-call allocations).
    OneVsRestSVC().fit([problem(100, 2, a) for a in range(3)])
    OneVsRestSVC(backend="torch", device=dev).fit([problem(100, 2, a) for a in range(3)])

    print(
        f"fit time (s) of three one-vs-rest problems, best of {args.repeat}; torch "
        f"{torch.__version__}, 1 thread; torch backend on {dev}; no compilation step"
    )
    hdr = (
        f"{'kernel':>6} {'d':>2} {'n':>5} | {'batched':>8} {'1-by-1':>8} {'torch':>8} "
        f"{'sklearn':>8} | {'ratio':>6} | {'method':>6} {'iters (ours)':>20} "
        f"{'max |Δobj|/obj':>14} {'torch Δobj':>10}"
    )
    print(hdr)
    print("-" * len(hdr))
    fitted = {}
    for kname, kw in KERNELS.items():
        for d in (2, 4):
            for n in sizes:
                data = [problem(n, d, a) for a in range(3)]
                t_b, ovr = best(
                    lambda data=data, kw=kw: OneVsRestSVC(C=10.0, **kw).fit(data), args.repeat
                )
                t_1, _ = best(
                    lambda data=data, kw=kw: [KernelSVC(C=10.0, **kw).fit(X, y) for X, y in data],
                    args.repeat,
                )
                t_t, ovr_t = best(
                    lambda data=data, kw=kw: OneVsRestSVC(
                        C=10.0, backend="torch", device=dev, **kw
                    ).fit(data),
                    args.repeat,
                )
                t_s, refs = best(
                    lambda data=data, kw=kw: [
                        SVC(C=10.0, tol=1e-3, **kw).fit(X, y) for X, y in data
                    ],
                    args.repeat,
                )
                rel = max(
                    abs(e.objective_ - _sk_obj(r, X, kw)) / abs(_sk_obj(r, X, kw))
                    for e, r, (X, _) in zip(ovr.estimators_, refs, data, strict=True)
                )
                rel_t = max(
                    abs(e.objective_ - _sk_obj(r, X, kw)) / abs(_sk_obj(r, X, kw))
                    for e, r, (X, _) in zip(ovr_t.estimators_, refs, data, strict=True)
                )
                method = "ipm" if kname == "poly4" else "smo"
                print(
                    f"{kname:>6} {d:>2} {n:>5} | {t_b:8.3f} {t_1:8.3f} {t_t:8.3f} {t_s:8.3f} | "
                    f"{t_b / t_s:6.2f} | {method:>6} {ovr.n_iter_.tolist()!s:>20} "
                    f"{rel:14.1e} {rel_t:10.1e}",
                    flush=True,
                )
                fitted[(kname, d, n)] = (ovr, refs)

    if args.no_decision:
        return
    print("\ndecision_function on 1e5 points, all three actions (s), best of", args.repeat)
    hdr = (
        f"{'kernel':>6} {'d':>2} {'n':>5} {'#SV':>6} | {'ours':>7} {'sklearn':>8} | {'speed-up':>8}"
    )
    print(hdr)
    print("-" * len(hdr))
    for (kname, d, n), (ovr, refs) in fitted.items():
        if n != sizes[-1]:
            continue
        Xt = np.random.default_rng(5).uniform(-1, 1, (100_000, d))
        Xtt = torch.as_tensor(Xt)
        t_o, _ = best(lambda Xtt=Xtt, ovr=ovr: ovr.decision_function(Xtt), args.repeat)
        t_s, _ = best(lambda Xt=Xt, refs=refs: [r.decision_function(Xt) for r in refs], args.repeat)
        nsv = ovr.support_vectors_.shape[0]
        print(
            f"{kname:>6} {d:>2} {n:>5} {nsv:>6} | {t_o:7.3f} {t_s:8.3f} | {t_s / t_o:7.2f}x",
            flush=True,
        )


def _sk_obj(ref, X, kw) -> float:
    """libsvm's dual objective ½ cᵀKc − Σ|c| from its support vectors."""
    from torchdrcpi.svm import KernelSpec

    S = torch.as_tensor(X[ref.support_])
    c = torch.as_tensor(ref.dual_coef_[0])
    spec = KernelSpec(kw["kernel"], kw["gamma"], kw.get("degree", 3), kw.get("coef0", 1.0))
    K = spec.matrix(S, S)
    return float(0.5 * c @ K @ c - c.abs().sum())


if __name__ == "__main__":
    main()
