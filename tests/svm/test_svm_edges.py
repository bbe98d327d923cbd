"""Kernels, gradients, edge cases, batching, validation and serialisation of torchdrcpi.svm."""

from __future__ import annotations

import io
import warnings

import numpy as np
import pytest
import torch

from tests.svm.problems import problem_np as problem
from torchdrcpi.svm import (
    ConvergenceWarning,
    KernelSVC,
    OneVsRestSVC,
    kernel,
    polynomial_kernel,
    rbf_kernel,
    solve_dual,
)
from torchdrcpi.svm.solver import poly_feature_map

GEN = torch.Generator  # every draw below takes a seeded generator


def kkt_gap(m: KernelSVC, X, y, C):
    """libsvm's maximal violating pair gap of a fitted model, recomputed from scratch."""
    alpha = torch.zeros(len(y), dtype=torch.float64)
    alpha[m.support_] = (m.dual_coef_ * y[m.support_]).double()
    K = kernel(m.kernel, X, X, gamma=m.gamma, degree=m.degree, coef0=m.coef0)
    vy = y - K @ (y * alpha)
    up = ((y > 0) & (alpha < C)) | ((y < 0) & (alpha > 0))
    low = ((y > 0) & (alpha > 0)) | ((y < 0) & (alpha < C))
    return float(vy[up].max() - vy[low].min())


# --------------------------------------------------------------------------- kernels


def test_kernels_match_direct_formulas():
    g = torch.Generator().manual_seed(0)
    X = torch.randn(7, 3, dtype=torch.float64, generator=g)
    Y = torch.randn(5, 3, dtype=torch.float64, generator=g)
    d2 = ((X[:, None] - Y[None]) ** 2).sum(-1)
    torch.testing.assert_close(rbf_kernel(X, Y, 0.7), torch.exp(-0.7 * d2))
    torch.testing.assert_close(polynomial_kernel(X, Y, 0.5, 2.0, 3), (0.5 * X @ Y.T + 2.0) ** 3)
    torch.testing.assert_close(kernel("rbf", X, Y, gamma=0.7), rbf_kernel(X, Y, 0.7))
    diag = rbf_kernel(X, X, 1.0).diagonal()
    # Clamped at 0: rounding of ‖x‖² + ‖x‖² − 2x·x never gives exp(+ε) > 1.
    assert (diag <= 1.0).all() and (diag >= 1.0 - 1e-14).all()
    with pytest.raises(ValueError, match="unknown kernel"):
        kernel("linear", X, Y)


@pytest.mark.parametrize(("d", "degree"), [(2, 2), (2, 4), (4, 4)])
def test_poly_feature_map_is_exact(d, degree):
    X = torch.rand(30, d, generator=GEN().manual_seed(1), dtype=torch.float64) * 2 - 1
    F = poly_feature_map(X, 1.0, 1.0, degree)
    assert F.shape[1] == {(2, 2): 6, (2, 4): 15, (4, 4): 70}[(d, degree)]
    torch.testing.assert_close(F @ F.T, polynomial_kernel(X, X, 1.0, 1.0, degree))


# ------------------------------------------------------------------ gradients of the boundary


def test_rbf_gradient_matches_closed_form():
    X, y = problem(300, seed=1)
    m = KernelSVC(kernel="rbf", gamma=1.0).fit(X, y)
    x = (
        torch.rand(50, 2, generator=GEN().manual_seed(2), dtype=torch.float64) * 2 - 1
    ).requires_grad_()
    (g,) = torch.autograd.grad(m.decision_function(x).sum(), x)
    sv, c = m.support_vectors_, m.dual_coef_
    k = rbf_kernel(x.detach(), sv, 1.0)  # [50, nSV]
    closed = 2 * 1.0 * ((c * k)[:, :, None] * (sv[None] - x.detach()[:, None])).sum(1)
    torch.testing.assert_close(g, closed)


def test_poly_gradient_matches_closed_form():
    X, y = problem(300, seed=2)
    deg = 4
    m = KernelSVC(kernel="poly", degree=deg, gamma=1.0, coef0=1.0).fit(X, y)
    x = (
        torch.rand(50, 2, generator=GEN().manual_seed(3), dtype=torch.float64) * 2 - 1
    ).requires_grad_()
    (g,) = torch.autograd.grad(m.decision_function(x).sum(), x)
    sv, c = m.support_vectors_, m.dual_coef_
    base = x.detach() @ sv.T + 1.0
    closed = deg * (c * base ** (deg - 1)) @ sv
    torch.testing.assert_close(g, closed)


def test_one_vs_rest_gradient_per_action():
    data = [problem(200, seed=s) for s in range(3)]
    ovr = OneVsRestSVC().fit(data)
    x = torch.zeros(4, 2, dtype=torch.float64, requires_grad=True)
    F = ovr.decision_function(x)
    for a in range(3):
        (g,) = torch.autograd.grad(F[:, a].sum(), x, retain_graph=True)
        xa = x.detach().clone().requires_grad_()
        (ga,) = torch.autograd.grad(ovr.estimators_[a].decision_function(xa).sum(), xa)
        torch.testing.assert_close(g, ga)


# --------------------------------------------------------------------------- edge cases


def test_duplicates_with_opposite_labels():
    X, y = problem(150, seed=3)
    X = torch.cat([X, X[:40]])
    y = torch.cat([y, -y[:40]])
    m = KernelSVC().fit(X, y)
    assert kkt_gap(m, X, y, 10.0) <= 1e-3
    assert torch.isfinite(m.decision_function(X)).all()


def test_single_class_is_constant():
    X, _ = problem(20)
    for sign in (1.0, -1.0):
        m = KernelSVC().fit(X, torch.full((20,), sign))
        assert m.is_constant_ and len(m.support_) == 0
        assert (m.decision_function(X) == sign).all()
        assert (m.predict(X) == int(sign)).all()


def test_two_points():
    X = torch.tensor([[0.0, 0.0], [1.0, 0.0]], dtype=torch.float64)
    m = KernelSVC(C=10.0).fit(X, torch.tensor([-1.0, 1.0]))
    f = m.decision_function(X)
    assert f[0] < 0 < f[1]
    torch.testing.assert_close(f, torch.tensor([-1.0, 1.0], dtype=torch.float64))  # margin SVs


@pytest.mark.parametrize("C", [1e-4, 1e4])
def test_extreme_C(C):
    X, y = problem(200, seed=4)
    m = KernelSVC(C=C).fit(X, y)
    assert kkt_gap(m, X, y, C) <= 1e-3
    assert abs(float(m.dual_coef_.sum())) <= 1e-10 * C * len(y)  # yᵀα = 0
    if C < 1:
        assert torch.allclose(m.dual_coef_.abs(), torch.tensor(C, dtype=torch.float64))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("C", [1e-6, 1e-5])
def test_extreme_C_poly_through_the_interior_point_path_matches_libsvm(C, seed):
    """Regression: with a tiny C the interior point stopped far from the bounds and the
    snap left yᵀα ≠ 0, which the SMO polish keeps: a wrong optimum reported converged."""
    from sklearn.svm import SVC

    X, y = problem(300, d=2, seed=seed)
    m = KernelSVC(kernel="poly", degree=4, gamma=1.0, coef0=1.0, C=C).fit(X, y)
    assert abs(float(m.dual_coef_.sum())) <= 1e-10 * C * len(y)  # yᵀα = 0
    sk = SVC(kernel="poly", degree=4, gamma=1.0, coef0=1.0, C=C).fit(X.numpy(), y.numpy())
    K = polynomial_kernel(X, X, 1.0, 1.0, 4)
    c = torch.zeros(len(y), dtype=torch.float64)
    c[torch.as_tensor(sk.support_)] = torch.as_tensor(sk.dual_coef_[0])
    libsvm = float(0.5 * c @ K @ c - c.abs().sum())
    assert m.objective_ <= libsvm + 1e-3 * abs(libsvm)
    assert m.objective_ == pytest.approx(libsvm, rel=1e-3)


def test_separable_data_all_margin_correct():
    X, _ = problem(200, seed=5)
    y = torch.where(X[:, 0] > 0.1, 1.0, -1.0)
    X = X[(X[:, 0] - 0.1).abs() > 0.05]
    y = y[(X.new_ones(1) > 0).expand(0)] if False else torch.where(X[:, 0] > 0.1, 1.0, -1.0)
    m = KernelSVC(C=1e3).fit(X, y)
    assert (m.predict(X) == y.long()).all()
    assert (m.decision_function(X) * y >= 1 - 1e-2).all()


def test_one_vs_rest_empty_and_single_class_actions():
    X, y = problem(100)
    ovr = OneVsRestSVC().fit(
        [
            (X, y),
            (torch.zeros(0, 2), torch.zeros(0)),
            (X[:10], torch.ones(10)),
            (X, -torch.ones(100)),
        ]
    )
    assert ovr.n_classes_ == 4
    assert [e.is_constant_ for e in ovr.estimators_] == [False, True, True, True]
    F = ovr.decision_function(X)
    assert (F[:, 1] == -1).all() and (F[:, 2] == 1).all() and (F[:, 3] == -1).all()
    all_empty = OneVsRestSVC().fit([(torch.zeros(0, 3), torch.zeros(0))] * 2)
    assert (all_empty.decision_function(torch.zeros(5, 3)) == -1).all()


def test_batched_equals_separate():
    data = [problem(n, seed=s) for s, n in ((0, 300), (1, 120), (2, 500))]
    ovr = OneVsRestSVC().fit(data)
    Xt = torch.rand(500, 2, generator=GEN().manual_seed(4), dtype=torch.float64) * 2 - 1
    for (X, y), e in zip(data, ovr.estimators_, strict=True):
        single = KernelSVC().fit(X, y)
        assert single.objective_ == pytest.approx(e.objective_, rel=1e-6)
        torch.testing.assert_close(
            single.decision_function(Xt), e.decision_function(Xt), atol=5e-3, rtol=0
        )


def test_solver_methods_agree_and_on_demand_rows():
    X, y = problem(400, seed=6)
    kw = dict(C=10.0, kernel="poly", degree=4, gamma=1.0, coef0=1.0)
    Xb, yb = X[None], y[None]
    ipm = solve_dual(Xb, yb, method="ipm", **kw)
    smo = solve_dual(Xb, yb, method="smo", **kw)
    lazy = solve_dual(Xb, yb, method="smo", memory_budget=1, **kw)
    assert ipm.method == "ipm" and smo.method == "smo"
    assert ipm.converged.all() and smo.converged.all() and lazy.converged.all()
    np.testing.assert_allclose(ipm.objective, smo.objective, rtol=1e-4)
    np.testing.assert_allclose(lazy.objective, smo.objective, rtol=1e-6)


def test_max_iter_warns():
    X, y = problem(300, seed=7)
    with pytest.warns(ConvergenceWarning):
        m = KernelSVC(max_iter=5).fit(X, y)
    assert m.n_iter_ <= 40


def test_float32_and_numpy_inputs():
    X, y = problem(200, seed=8)
    m64 = KernelSVC().fit(X.numpy(), y.numpy())
    m32 = KernelSVC(dtype=torch.float32).fit(X, y)
    assert m32.support_vectors_.dtype == torch.float32
    f32 = m32.decision_function(X)
    assert f32.dtype == torch.float32
    torch.testing.assert_close(f32.double(), m64.decision_function(X), atol=1e-3, rtol=1e-3)


def test_decision_function_chunks_large_inputs():
    data = [problem(300, seed=s) for s in range(3)]
    ovr = OneVsRestSVC().fit(data)
    X = torch.rand(30_000, 2, generator=GEN().manual_seed(5), dtype=torch.float64) * 2 - 1
    F = ovr.decision_function(X)
    torch.testing.assert_close(F[-100:], ovr.decision_function(X[-100:]))


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize(
    ("params", "match"),
    [
        (dict(C=0.0), "C must be"),
        (dict(C=-1.0), "C must be"),
        (dict(gamma=float("nan")), "gamma must be"),
        (dict(kernel="sigmoid"), "unknown kernel"),
        (dict(kernel="poly", degree=0), "degree"),
        (dict(tol=0.0), "tol must be"),
        (dict(max_iter=0), "max_iter"),
    ],
)
def test_bad_parameters(params, match):
    X, y = problem(20)
    with pytest.raises(ValueError, match=match):
        KernelSVC(**params).fit(X, y)


def test_bad_inputs():
    X, y = problem(20)
    Xn = X.clone()
    Xn[3, 1] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        KernelSVC().fit(Xn, y)
    with pytest.raises(ValueError, match="-1 or \\+1"):
        KernelSVC().fit(X, (y > 0).double())
    with pytest.raises(ValueError, match="labels"):
        KernelSVC().fit(X, y[:10])
    with pytest.raises(ValueError, match="2-D"):
        KernelSVC().fit(X[:, 0], y)
    with pytest.raises(ValueError, match="empty"):
        KernelSVC().fit(torch.zeros(0, 2), torch.zeros(0))
    with pytest.raises(ValueError, match="same number of features"):
        OneVsRestSVC().fit([(X, y), (torch.zeros(3, 3), torch.ones(3))])
    with pytest.raises(ValueError, match="pair"):
        OneVsRestSVC().fit([X])
    with pytest.raises(RuntimeError, match="not fitted"):
        KernelSVC().decision_function(X)
    m = KernelSVC().fit(X, y)
    with pytest.raises(ValueError, match="X must be"):
        m.decision_function(torch.zeros(3, 5))


# --------------------------------------------------------------------------- serialisation


def test_to_dict_round_trip_weights_only():
    data = [problem(200, seed=s) for s in range(2)] + [(torch.zeros(0, 2), torch.zeros(0))]
    ovr = OneVsRestSVC(kernel="poly", degree=2).fit(data)
    buf = io.BytesIO()
    torch.save(ovr.to_dict(), buf)
    buf.seek(0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        restored = OneVsRestSVC.from_dict(torch.load(buf, weights_only=True))
    X = torch.rand(300, 2, generator=GEN().manual_seed(6), dtype=torch.float64) * 2 - 1
    assert torch.equal(restored.decision_function(X), ovr.decision_function(X))
    assert restored.get_params() == ovr.get_params()
    for a, b in zip(restored.estimators_, ovr.estimators_, strict=True):
        assert torch.equal(a.dual_coef_, b.dual_coef_) and a.is_constant_ == b.is_constant_


def test_poly_ipm_numerical_breakdown_falls_back_to_the_right_optimum():
    """Regression: three training sets from a pendulum POLY d=2 run on which the interior
    point path once hit a zero pivot (a multiplier overflowing as α reached a bound) and
    the Cholesky of the whole batch failed."""
    from pathlib import Path

    from sklearn.svm import SVC

    from torchdrcpi.svm import OneVsRestSVC

    data = np.load(Path(__file__).parent / "data" / "poly2_ipm_breakdown.npz")
    sets = [(torch.from_numpy(data[f"X{i}"]), torch.from_numpy(data[f"y{i}"])) for i in range(3)]
    clf = OneVsRestSVC(kernel="poly", degree=2, C=10.0, gamma=1.0, coef0=1.0).fit(sets)
    for est, (x, y) in zip(clf.estimators_, sets, strict=True):
        sk = SVC(kernel="poly", degree=2, gamma=1.0, coef0=1.0, C=10.0).fit(x.numpy(), y.numpy())
        K = (x @ x.T + 1.0) ** 2
        c = torch.zeros(len(x), dtype=torch.float64)
        c[torch.as_tensor(sk.support_)] = torch.as_tensor(sk.dual_coef_[0])
        libsvm_obj = float(0.5 * c @ K @ c - c.abs().sum())
        assert est.objective_ == pytest.approx(libsvm_obj, rel=1e-3)
        assert est.objective_ <= libsvm_obj + 1e-9 * abs(libsvm_obj)


@pytest.mark.parametrize("d, degree", [(2, 2), (2, 4), (4, 2)])
def test_poly_decision_through_the_feature_map_equals_the_kernel_expansion(d, degree):
    from torchdrcpi.svm import OneVsRestSVC

    g = torch.Generator().manual_seed(d * 10 + degree)
    X = torch.rand(400, d, generator=g, dtype=torch.float64) * 2 - 1
    noisy = X[:, 0] * X[:, -1] + 0.3 * torch.randn(400, generator=g, dtype=torch.float64)
    y = torch.where(noisy > 0, 1.0, -1.0).to(torch.float64)
    clf = OneVsRestSVC(kernel="poly", degree=degree, gamma=1.0, coef0=1.0).fit([(X, y), (X, -y)])
    assert clf.primal_coef_ is not None  # many support vectors: the primal path is used
    pts = (torch.rand(300, d, generator=g, dtype=torch.float64) * 2 - 1).requires_grad_(True)
    fast = clf.decision_function(pts)
    slow = clf._kernel_params().expand(pts, clf.support_vectors_, clf.coef_matrix_, clf.intercept_)
    torch.testing.assert_close(fast, slow, rtol=1e-10, atol=1e-10)
    (g_fast,) = torch.autograd.grad(fast[:, 0].sum(), pts)
    (g_slow,) = torch.autograd.grad(slow[:, 0].sum(), pts)
    torch.testing.assert_close(g_fast, g_slow, rtol=1e-10, atol=1e-10)
    # The binary estimators agree with their column.
    torch.testing.assert_close(
        clf.estimators_[1].decision_function(pts.detach()),
        fast[:, 1].detach(),
        rtol=1e-10,
        atol=1e-10,
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"kernel": "linear"}, "unknown kernel"),
        ({"C": -1.0}, "C must be"),
        ({"tol": 0.0}, "tol must be"),
        ({"kernel": "poly", "degree": 2.5}, "degree must be"),
    ],
)
def test_solve_dual_validates_its_arguments(kwargs, match):
    from torchdrcpi.svm import solve_dual

    X, y = problem(20, seed=0)
    args = {"C": 1.0, **kwargs}
    with pytest.raises(ValueError, match=match):
        solve_dual(X[None], y[None], **args)
    with pytest.raises(ValueError, match="y must hold"):
        solve_dual(X[None], 2 * y[None], C=1.0)


# ------------------------------------------------------- devices, input kinds, work bound
@pytest.mark.parametrize("device", ["meta", "cpu:1", "nodevice"])
def test_classifiers_check_the_device_up_front(device, no_work):
    X, y = problem(20)
    for make in (
        lambda: KernelSVC(device=device).fit(X, y),
        lambda: OneVsRestSVC(device=device).fit([(X, y)]),
    ):
        with pytest.raises(ValueError, match="available"):
            make()


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_classifiers_refuse_cuda_without_a_driver(no_work):
    X, y = problem(20)
    with pytest.raises(ValueError, match=r"not available here; available: \['cpu'"):
        KernelSVC(device="cuda").fit(X, y)


def test_complex_and_bool_inputs_are_refused_not_cast():
    X, y = problem(30)
    m = KernelSVC().fit(X, y)
    with pytest.raises(ValueError, match="real numbers"):
        m.predict(X.numpy().astype(complex) + 1j)
    with pytest.raises(ValueError, match="real numbers"):
        m.decision_function(X > 0)
    with pytest.raises(ValueError, match="real numbers"):
        solve_dual(X.to(torch.complex128)[None], y[None], C=1.0)
    with pytest.raises(ValueError, match="real numbers"):
        solve_dual((X > 0)[None], y[None], C=1.0)


@pytest.mark.parametrize("max_iter", ["5", 2**63, 5.0, True, -1])
def test_solve_dual_refuses_a_max_iter_that_is_not_an_int64(max_iter, no_work):
    X, y = problem(20)
    with pytest.raises((ValueError, TypeError), match="max_iter must be an integer"):
        solve_dual(X[None], y[None], C=1.0, max_iter=max_iter)
    with pytest.raises((ValueError, TypeError), match="max_iter must be an integer"):
        KernelSVC(max_iter=max_iter).fit(X, y)


@pytest.mark.slow  # 5-20 s
def test_an_ill_conditioned_problem_answers_within_the_iteration_bound():
    """Features scaled by 1e6 and 1e-6 (a poly kernel of degree 3): the gap cannot fall to
    tol in float64. SMO used to spin towards 10⁷ iterations; it now stops at a budget
    scaled to n and says which gap it reached."""
    from torchdrcpi.svm.solver import default_max_iter

    rng = np.random.default_rng(0)
    X = rng.normal(size=(40, 2))
    y = np.where(X[:, 0] + X[:, 1] > 0, 1.0, -1.0)
    Xi = np.c_[X[:, :1] * 1e6, X[:, 1:] * 1e-6]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        m = KernelSVC(kernel="poly", degree=3).fit(Xi, y)
    # n_iter_ counts SMO iterations (bounded) plus the few IPM / active-set steps
    assert m.n_iter_ < 2 * default_max_iter(40) < 10_000_000
    if m.n_iter_ >= default_max_iter(40):  # the bound was hit: a warning with the gap
        assert any(
            issubclass(w.category, ConvergenceWarning)
            and f"max_iter={default_max_iter(40)}" in str(w.message)
            and "gaps" in str(w.message)
            for w in caught
        )


def test_a_tol_below_float64_resolution_is_floored_with_a_warning():
    from torchdrcpi.svm.solver import TOL_FLOOR

    X, y = problem(40)
    with pytest.warns(ConvergenceWarning, match="below what float64"):
        sol = solve_dual(X[None], y[None], C=1.0, tol=1e-300)
    assert bool(sol.converged.all()) and float(sol.gap[0]) <= TOL_FLOOR
    # a normal tol is untouched: the same numbers as before the floor existed
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = solve_dual(X[None], y[None], C=1.0, tol=1e-3)
    assert float(a.gap[0]) <= 1e-3


def test_rbf_does_not_depend_on_a_shift_of_the_data():
    """‖x‖² + ‖y‖² − 2x·y cancels catastrophically far from the origin: the kernel centres
    such data first. Reference: scikit-learn's SVC on the unshifted data."""
    svm = pytest.importorskip("sklearn.svm")
    X, y = problem(40, seed=3)
    shift = 1e8
    ours = KernelSVC(kernel="rbf", gamma=1.0, C=10.0).fit(X + shift, y)
    ref = svm.SVC(kernel="rbf", gamma=1.0, C=10.0, tol=1e-3).fit(X.numpy(), y.numpy())
    f = ours.decision_function(X + shift)
    f_ref = torch.as_tensor(ref.decision_function(X.numpy()))
    torch.testing.assert_close(f, f_ref, rtol=1e-2, atol=1e-2)
    assert (ours.predict(X + shift) == y.long()).double().mean() == ref.score(X.numpy(), y.numpy())


def test_centring_is_exactly_a_no_op_for_data_in_the_scaled_box():
    """The library's inputs lie in [−1, 1]^d: there the distances are the plain expansion's,
    bit for bit (the fits' results do not change)."""
    from torchdrcpi.svm.kernels import squared_distances

    g = torch.Generator().manual_seed(7)
    X = torch.rand(50, 3, generator=g, dtype=torch.float64) * 2 - 1
    Y = torch.rand(20, 3, generator=g, dtype=torch.float64) * 2 - 1
    plain = ((X * X).sum(-1, keepdim=True) + (Y * Y).sum(-1)[None] - 2.0 * (X @ Y.T)).clamp_min(0)
    assert torch.equal(squared_distances(X, Y), plain)
