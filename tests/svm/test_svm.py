"""KernelSVC / OneVsRestSVC against libsvm (scikit-learn's SVC) on the same data."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchdrcpi.svm import KernelSVC, OneVsRestSVC, kernel

svm = pytest.importorskip("sklearn.svm")

# (backend, device): NumPy on the CPU (the default there) and torch on every device here.
BACKENDS = [
    pytest.param("numpy", "cpu", id="numpy-cpu"),
    pytest.param("torch", "cpu", id="torch-cpu"),
    pytest.param(
        "torch",
        "cuda",
        id="torch-cuda",
        marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device"),
    ),
]


def smooth_problem(n: int, d: int, seed: int, noise: float = 0.3):
    """Points uniform in [-1, 1]^d, labels = sign of a smooth function plus noise."""
    rng = np.random.default_rng(seed)
    X = rng.uniform(-1, 1, (n, d))
    w = np.random.default_rng(1000 + seed).normal(size=d)
    f = np.sin(2 * X @ w + seed) + 0.5 * X[:, 0] ** 2 - 0.2
    y = np.where(f + noise * rng.normal(size=n) > 0, 1.0, -1.0)
    return X, y


C = 10.0
CASES = [
    # kernel, degree, d, n
    ("rbf", 3, 2, 300),
    ("rbf", 3, 2, 2000),
    ("rbf", 3, 4, 500),
    ("rbf", 3, 4, 1500),
    ("poly", 2, 2, 400),
    ("poly", 2, 4, 800),
    ("poly", 4, 2, 1500),
    ("poly", 4, 4, 600),
    ("poly", 4, 4, 2000),
]


def dual_objective(kern, degree, X, sv_idx, coef):
    """½ cᵀKc − Σ|c| for dual coefficients c = yα (the libsvm objective)."""
    S = torch.as_tensor(X[sv_idx])
    c = torch.as_tensor(coef, dtype=torch.float64)
    K = kernel(kern, S, S, gamma=1.0, degree=degree, coef0=1.0)
    return float(0.5 * c @ K @ c - c.abs().sum())


def reference(kern, degree, X, y):
    return svm.SVC(C=C, kernel=kern, degree=degree, gamma=1.0, coef0=1.0, tol=1e-3).fit(X, y)


@pytest.mark.parametrize(("backend", "device"), BACKENDS)
@pytest.mark.parametrize(("kern", "degree", "d", "n"), CASES)
def test_matches_libsvm(kern, degree, d, n, backend, device):
    X, y = smooth_problem(n, d, seed=n + d + degree)
    ref = reference(kern, degree, X, y)
    ours = KernelSVC(
        kernel=kern, C=C, gamma=1.0, degree=degree, coef0=1.0, backend=backend, device=device
    ).fit(X, y)
    assert ours.intercept_.device.type == device

    obj_ref = dual_objective(kern, degree, X, ref.support_, ref.dual_coef_[0])
    sv, coef = ours.support_.cpu().numpy(), ours.dual_coef_.cpu().numpy()
    obj_ours = dual_objective(kern, degree, X, sv, coef)
    assert ours.objective_ == pytest.approx(obj_ours, rel=1e-8)
    # Both solve to gap tol; ours may be (slightly) better, never worse beyond 1e-3.
    assert obj_ours <= obj_ref + 1e-3 * abs(obj_ref)
    assert abs(obj_ours - obj_ref) <= 1e-3 * abs(obj_ref)

    X_new = np.random.default_rng(7).uniform(-1, 1, (4000, d))
    f_ref = ref.decision_function(X_new)
    f_ours = ours.decision_function(torch.as_tensor(X_new)).cpu().numpy()
    assert np.mean(np.sign(f_ref) == np.sign(f_ours)) >= 0.99
    # The bias is only determined to within the stopping gap (tol = 1e-3) on each side.
    assert float(ours.intercept_) == pytest.approx(ref.intercept_[0], abs=1e-2)
    np.testing.assert_array_equal(ours.predict(X_new).cpu().numpy(), np.where(f_ours > 0, 1, -1))
    assert np.mean(ours.predict(X_new).cpu().numpy() == ref.predict(X_new)) >= 0.99  # libsvm's


@pytest.mark.parametrize(("backend", "device"), BACKENDS)
@pytest.mark.parametrize("kern", ["rbf", "poly"])
def test_one_vs_rest_matches_libsvm_per_action(kern, backend, device):
    d, n = 2, 600
    data = [smooth_problem(n - 150 * a, d, seed=a) for a in range(3)]
    ovr = OneVsRestSVC(
        kernel=kern, C=C, gamma=1.0, degree=4, coef0=1.0, backend=backend, device=device
    ).fit(data)
    X_new = torch.as_tensor(np.random.default_rng(3).uniform(-1, 1, (3000, d)))
    F = ovr.decision_function(X_new)
    assert F.shape == (3000, 3) and F.device.type == device
    Fc = F.cpu().numpy()
    F_ref = np.empty_like(Fc)
    for a, (X, y) in enumerate(data):
        ref = reference(kern, 4, X, y)
        F_ref[:, a] = ref.decision_function(X_new.numpy())
        agree = np.mean(np.sign(F_ref[:, a]) == np.sign(Fc[:, a]))
        assert agree >= 0.99
        torch.testing.assert_close(F[:, a], ovr.estimators_[a].decision_function(X_new))
    torch.testing.assert_close(ovr.predict(X_new), F.argmax(1))
    # the chosen action is libsvm's one-vs-rest choice (near-ties aside)
    assert np.mean(ovr.predict(X_new).cpu().numpy() == F_ref.argmax(1)) >= 0.98
