"""Kernels that overflow float64 are refused at once with a ValueError naming the cause."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from tests.svm.problems import problem_torch
from torchdrcpi.svm import KernelSVC, OneVsRestSVC, solve_dual
from torchdrcpi.svm.kernels import KernelSpec


def problem(n: int = 60, d: int = 2, seed: int = 0):
    return problem_torch(n, d, seed, rule="linear")


BACKENDS = ["numpy", "torch"]


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("params", "scale", "match"),
    [
        (dict(kernel="poly", coef0=-1e300, degree=2), 1.0, "coef0=-1e\\+300"),
        (dict(kernel="poly", gamma=1e100, degree=4), 1.0, "gamma=1e\\+100"),
        (dict(kernel="rbf"), 1e200, "max \\|x\\| = 1e\\+200|rescale"),
        (dict(kernel="poly", degree=3), 1e120, "rescale the data"),
    ],
)
def test_overflowing_kernels_raise_quickly(backend, params, scale, match, no_work):
    X, y = problem()  # no_work: refused before any solver iteration
    with pytest.raises(ValueError, match=match):
        KernelSVC(backend=backend, **params).fit(X * scale, y)
    with pytest.raises(ValueError, match="overflows float64"):
        OneVsRestSVC(backend=backend, **params).fit([(X * scale, y), (X * scale, -y)])


@pytest.mark.parametrize("backend", BACKENDS)
def test_solve_dual_refuses_nan_and_overflow(backend):
    X, y = problem()
    Xn = X.clone()
    Xn[5, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        solve_dual(Xn[None], y[None], C=1.0, backend=backend)
    spec = KernelSpec("poly", gamma=1.0, degree=2, coef0=-1e300)
    with pytest.raises(ValueError, match="kernel 'poly'"):
        solve_dual(X[None], y[None], C=1.0, kernel=spec, backend=backend)
    # NaN in padding is never read: the mask, not the values, marks padding.
    Xp = torch.cat([X, torch.full((3, 2), float("nan"), dtype=torch.float64)])
    yp = torch.cat([y, torch.zeros(3, dtype=torch.float64)])
    ref = solve_dual(X[None], y[None], C=1.0, backend=backend)
    pad = solve_dual(Xp[None], yp[None], C=1.0, backend=backend)
    torch.testing.assert_close(pad.objective, ref.objective, rtol=1e-9, atol=0)


def test_large_but_finite_scale_still_solves():
    """Points far apart (RBF Gram ≈ identity) are a legitimate problem, not an overflow."""
    X, y = problem(40)
    sol = solve_dual((X * 1e3)[None], y[None], C=1.0)
    assert bool(sol.converged.all()) and torch.isfinite(sol.objective).all()
    # Gram = I in float64: libsvm on the precomputed identity is the reference.
    svm = pytest.importorskip("sklearn.svm")
    ref = svm.SVC(C=1.0, kernel="precomputed", tol=1e-3).fit(np.eye(40), y.numpy())
    c = np.zeros(40)
    c[ref.support_] = ref.dual_coef_[0]
    obj_ref = 0.5 * c @ c - np.abs(c).sum()
    assert float(sol.objective[0]) == pytest.approx(obj_ref, rel=1e-3)


def test_fit_refuses_an_overflowing_kernel_quickly():
    # the kernel's scale shows only once training data exist: refused at the first SVM fit,
    # before any attempt is recorded (not after the run)
    torchdrcpi = pytest.importorskip("torchdrcpi")
    attempts = []
    with pytest.raises(ValueError, match="overflows float64"):
        torchdrcpi.fit(
            "pendulum",
            kernel="poly",
            beta=1e100,
            n_rollouts=5,
            horizon=20,
            n_uniform=100,
            n_directed=2,
            attempts=1,
            max_iterations=1,
            evaluation_episodes=2,
            evaluation_steps=10,
            progress=attempts.append,
        )
    assert attempts == []
