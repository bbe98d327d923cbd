"""The torch backend of solve_dual against the NumPy backend and libsvm, on every device."""

from __future__ import annotations

import pytest
import torch

from tests.svm.problems import problem_torch as problem
from torchdrcpi.svm import ConvergenceWarning, KernelSVC, solve_dual
from torchdrcpi.svm import _torch as torch_backend

svm = pytest.importorskip("sklearn.svm")

DEVICES = [
    "cpu",
    pytest.param(
        "cuda", marks=pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
    ),
]


def padded(sizes, d=2, at_end=True):
    """A batch of problems; padding after the data (``at_end``) or interleaved with it."""
    n = max(sizes)
    Xp = torch.zeros(len(sizes), n, d, dtype=torch.float64)
    yp = torch.zeros(len(sizes), n, dtype=torch.float64)
    for b, m in enumerate(sizes):
        X, y = problem(m, d, seed=b)
        idx = (
            torch.arange(m)
            if at_end
            else torch.randperm(n, generator=torch.Generator().manual_seed(b))[:m].sort().values
        )
        Xp[b, idx], yp[b, idx] = X, y
    return Xp, yp


def libsvm_objective(X, y, kw):
    ref = svm.SVC(
        C=kw["C"], tol=1e-3, kernel=kw["kernel"], gamma=1.0, coef0=1.0, degree=kw.get("degree", 3)
    ).fit(X.numpy(), y.numpy())
    from torchdrcpi.svm import kernel

    S = X[torch.as_tensor(ref.support_)]
    c = torch.as_tensor(ref.dual_coef_[0])
    K = kernel(kw["kernel"], S, S, gamma=1.0, degree=kw.get("degree", 3), coef0=1.0)
    return float(0.5 * c @ K @ c - c.abs().sum())


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize(
    "kw",
    [
        dict(C=10.0, kernel="rbf"),
        dict(C=10.0, kernel="rbf", memory_budget=1),  # rows on demand
        dict(C=10.0, kernel="rbf", finish=False),
        dict(C=10.0, kernel="rbf", shrinking=False),
        dict(C=0.05, kernel="rbf"),
        dict(C=10.0, kernel="poly", degree=4),  # the IPM path
        dict(C=10.0, kernel="poly", degree=4, method="smo"),
    ],
)
def test_torch_backend_matches_libsvm_on_a_padded_batch(device, kw):
    sizes = (300, 180, 240)
    X, y = padded(sizes, at_end=False)
    sol = solve_dual(X.to(device), y.to(device), backend="torch", **kw)
    assert sol.backend == "torch"
    for v in (sol.alpha, sol.rho, sol.objective, sol.gap, sol.n_iter, sol.converged):
        assert isinstance(v, torch.Tensor) and v.device.type == device
    assert bool(sol.converged.all()) and bool((sol.gap <= 1e-3).all())
    alpha = sol.alpha.cpu()
    assert bool((alpha[y == 0] == 0).all())  # padding never moves
    assert bool(((alpha >= 0) & (alpha <= kw["C"])).all())
    torch.testing.assert_close(
        (alpha * y).sum(1), torch.zeros(3, dtype=torch.float64), atol=1e-9, rtol=0
    )
    for b in range(3):
        m = y[b] != 0
        ref = libsvm_objective(X[b, m], y[b, m], kw)
        assert abs(float(sol.objective[b]) - ref) <= 1e-3 * abs(ref)


@pytest.mark.parametrize("device", DEVICES)
def test_backends_agree_and_auto_picks_numpy_on_the_cpu(device):
    X, y = padded((250, 200))
    ref = solve_dual(X, y, C=10.0, backend="numpy")
    auto = solve_dual(X.to(device), y.to(device), C=10.0)
    assert auto.backend == ("numpy" if device == "cpu" else "torch")
    tor = solve_dual(X.to(device), y.to(device), C=10.0, backend="torch")
    torch.testing.assert_close(tor.objective.cpu(), ref.objective, rtol=1e-6, atol=0)
    torch.testing.assert_close(tor.rho.cpu(), ref.rho, rtol=0, atol=1e-2)
    # Padding anywhere (explicit mask) gives the optimum of padding at the end.
    Xm, ym = padded((250, 200), at_end=False)
    mid = solve_dual(Xm, ym, C=10.0, backend="numpy")
    torch.testing.assert_close(mid.objective, ref.objective, rtol=1e-6, atol=0)


@pytest.mark.parametrize("check_every", [1, 7, 256])
def test_check_interval_does_not_change_the_optimum(monkeypatch, check_every):
    X, y = padded((300,))
    ref = solve_dual(X, y, C=10.0, backend="numpy")
    monkeypatch.setattr(torch_backend, "CHECK_EVERY", check_every)
    # The default is bound at definition: pass it through the module attribute.
    orig = torch_backend.smo

    def smo(*a, **k):
        k["check_every"] = check_every
        return orig(*a, **k)

    monkeypatch.setattr(torch_backend, "smo", smo)
    sol = solve_dual(X, y, C=10.0, backend="torch")
    torch.testing.assert_close(sol.objective, ref.objective, rtol=1e-6, atol=0)
    assert bool(sol.converged.all())


def test_torch_max_iter_warns_and_stops():
    X, y = problem(300)
    with pytest.warns(ConvergenceWarning):
        m = KernelSVC(max_iter=5, backend="torch").fit(X, y)
    assert m.n_iter_ <= 5 + 40  # SMO budget plus finish steps


def test_unknown_backend_is_refused():
    X, y = problem(20)
    with pytest.raises(ValueError, match="backend"):
        solve_dual(X[None], y[None], C=1.0, backend="jax")
    with pytest.raises(ValueError, match="backend"):
        KernelSVC(backend="jax").fit(X, y)
