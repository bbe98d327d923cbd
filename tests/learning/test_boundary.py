"""Boundary geometry against closed forms and brute force ."""

import math
from types import SimpleNamespace

import pytest
import torch

from torchdrcpi.boundary import project_support_vectors, sample_directed, split_budget
from torchdrcpi.svm.kernels import kernel


def _hand_set_classifier(name, sv, coef, b, gamma=1.0, degree=1, coef0=0.0):
    """A one-class 'OneVsRestSVC' with hand-chosen support vectors and coefficients."""
    sv = torch.tensor(sv, dtype=torch.float64)
    coef = torch.tensor(coef, dtype=torch.float64)

    def decision_function(x):
        return kernel(name, x, sv, gamma=gamma, degree=degree, coef0=coef0) @ coef + b

    est = SimpleNamespace(
        support_vectors_=sv,
        dual_coef_=coef,
        intercept_=b,
        is_constant_=False,
        decision_function=decision_function,
    )
    return SimpleNamespace(
        estimators_=[est], kernel=name, gamma=gamma, degree=degree, coef0=coef0, n_classes_=1
    )


def test_projection_on_linear_boundary_is_the_orthogonal_projection():
    # POLY degree 1, coef0 0: f(u) = Σ c_j x_j·u + b = w·u + b, a straight line.
    sv = [[0.5, 0.2], [-0.3, 0.4], [0.1, -0.6]]
    coef = [1.0, -0.5, 0.7]
    b = 0.1
    clf = _hand_set_classifier("poly", sv, coef, b, degree=1, coef0=0.0)
    proj = project_support_vectors(clf)
    x = torch.tensor(sv, dtype=torch.float64)
    w = (torch.tensor(coef, dtype=torch.float64)[:, None] * x).sum(0)
    expected = x - ((x @ w + b) / (w @ w))[:, None] * w
    assert len(proj) == 3 and proj.n_not_converged == 0 and proj.n_outside == 0
    torch.testing.assert_close(proj.projections, expected, rtol=0, atol=1e-9)
    # Normal: the unit w, oriented towards f > 0.
    torch.testing.assert_close(proj.normals, (w / w.norm()).expand(3, 2), rtol=0, atol=1e-9)
    torch.testing.assert_close(proj.spreads, (x @ w + b).abs() / w.norm(), rtol=0, atol=1e-9)


def _first_root_along(f, x, direction, r_max=3.0, n=1000):
    """Smallest t in (0, r_max] with f(x + t d) = 0 (grid then bisection), or inf."""
    t = torch.linspace(1e-6, r_max, n, dtype=torch.float64)
    vals = f(x + t[:, None] * direction)
    sign = torch.sign(vals)
    change = (sign[1:] != sign[:-1]).nonzero()
    if change.numel() == 0:
        return math.inf
    i = int(change[0])
    lo, hi = float(t[i]), float(t[i + 1])
    flo = float(f(x + lo * direction[None])[0])
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        fm = float(f(x + mid * direction[None])[0])
        if (fm > 0) == (flo > 0):
            lo, flo = mid, fm
        else:
            hi = mid
    return 0.5 * (lo + hi)


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_projection_on_rbf_boundary_is_the_closest_point_by_brute_force():
    sv = [[-0.4, 0.1], [0.3, -0.2], [0.0, 0.5], [0.5, 0.5]]
    coef = [2.0, -1.5, 1.0, -1.0]
    clf = _hand_set_classifier("rbf", sv, coef, b=-0.2, gamma=2.0)
    f = clf.estimators_[0].decision_function
    proj = project_support_vectors(clf)
    assert proj.n_attempted == 4
    assert len(proj) >= 3
    angles = torch.linspace(0, 2 * math.pi, 361, dtype=torch.float64)[:-1]
    dirs = torch.stack([angles.cos(), angles.sin()], dim=1)
    for x, u, g, s in zip(
        proj.support_vectors, proj.projections, proj.normals, proj.spreads, strict=True
    ):
        # On the boundary.
        assert abs(float(f(u[None])[0])) < 1e-8
        # The closest boundary point: brute force over 360 rays from x.
        best = min(_first_root_along(f, x[None], d) for d in dirs)
        assert float(s) == pytest.approx(best, abs=2e-3 * max(best, 0.1))
        assert float(s) <= best + 1e-9
        # The displacement x − u is along the normal (Lagrange condition).
        v = (x - u) / (x - u).norm()
        assert abs(float(v @ g)) == pytest.approx(1.0, abs=1e-7)


def test_out_of_box_projections_are_discarded():
    # Line x = 1.5: every projection lands outside [−1, 1]^2.
    clf = _hand_set_classifier("poly", [[0.5, 0.0]], [1.0], b=-0.75, degree=1)
    proj = project_support_vectors(clf)
    assert proj.n_attempted == 1 and proj.n_outside == 1 and len(proj) == 0


def test_constant_classifiers_are_skipped():
    clf = _hand_set_classifier("rbf", [[0.0, 0.0]], [1.0], b=-0.5)
    clf.estimators_[0].is_constant_ = True
    proj = project_support_vectors(clf)
    assert proj.n_attempted == 0 and len(proj) == 0


def test_split_budget_largest_remainder_by_hand():
    assert split_budget(torch.tensor([1.0, 1.0, 1.0]), 50).tolist() == [17, 17, 16]
    assert split_budget(torch.tensor([0.5, 0.25, 0.25]), 10).tolist() == [5, 3, 2]
    assert split_budget(torch.tensor([3.0, 0.0]), 7).tolist() == [7, 0]
    assert split_budget(torch.tensor([0.0, 0.0]), 3).tolist() == [2, 1]
    w = torch.rand(37, generator=torch.Generator().manual_seed(1))
    counts = split_budget(w, 100)
    assert int(counts.sum()) == 100
    assert (counts - 100 * w / w.sum()).abs().max() < 1.0


def test_directed_samples_lie_on_the_normal_lines_with_spread_sigma():
    clf = _hand_set_classifier("poly", [[0.2, 0.1], [-0.4, 0.3]], [1.0, 0.5], b=0.05, degree=1)
    proj = project_support_vectors(clf)
    gen = torch.Generator().manual_seed(0)
    z = sample_directed(proj, 4000, gen)
    assert z.shape == (4000, 2) and z.abs().max() <= 1.0
    counts = split_budget(proj.spreads, 4000)
    start = 0
    for i, m in enumerate(counts.tolist()):
        zi = z[start : start + m]
        start += m
        offset = zi - proj.projections[i]
        t = offset @ proj.normals[i]
        inside = (zi.abs() < 1.0).all(dim=1)  # clipped samples leave the line
        residual = offset[inside] - t[inside, None] * proj.normals[i]
        assert residual.abs().max() < 1e-12
        assert float(t.std()) == pytest.approx(float(proj.spreads[i]), rel=0.1)
    with pytest.raises(ValueError, match="out_of_box"):
        sample_directed(proj, 10, gen, out_of_box="wrap")


def test_redraw_keeps_samples_unclipped_when_possible():
    clf = _hand_set_classifier("poly", [[0.9, 0.0]], [1.0], b=-0.7, degree=1)  # line x = 0.7
    proj = project_support_vectors(clf)
    z = sample_directed(proj, 500, torch.Generator().manual_seed(0), out_of_box="redraw")
    assert (z.abs() < 1.0).all()


@pytest.mark.parametrize("name, degree", [("rbf", 3), ("poly", 2), ("poly", 4)])
def test_closed_form_derivatives_equal_autograd_and_give_the_same_projections(name, degree):
    from torchdrcpi.boundary import _Expansion

    gen = torch.Generator().manual_seed(3)
    sv = (torch.rand(30, 4, generator=gen, dtype=torch.float64) * 2 - 1).tolist()
    coef = torch.randn(30, generator=gen, dtype=torch.float64).tolist()
    clf = _hand_set_classifier(name, sv, coef, b=0.3, gamma=0.7, degree=degree, coef0=1.0)
    fast = _Expansion(clf, clf.estimators_[0], "closed_form")
    slow = _Expansion(clf, clf.estimators_[0], "autograd")
    for u in torch.rand(5, 4, generator=gen, dtype=torch.float64) * 2 - 1:
        for a, b in zip(fast.value_grad_hess(u, True), slow.value_grad_hess(u, True), strict=True):
            torch.testing.assert_close(a, b, rtol=1e-10, atol=1e-10)
    p_fast = project_support_vectors(clf, derivatives="closed_form")
    p_slow = project_support_vectors(clf, derivatives="autograd")
    assert len(p_fast) == len(p_slow)
    torch.testing.assert_close(p_fast.projections, p_slow.projections, rtol=0, atol=1e-8)


@pytest.mark.parametrize("name, degree", [("rbf", 3), ("poly", 2), ("poly", 4)])
def test_autograd_normals_of_a_fitted_classifier_equal_the_closed_forms(name, degree):
    from torchdrcpi.boundary import normals
    from torchdrcpi.svm import OneVsRestSVC

    gen = torch.Generator().manual_seed(0)
    X = torch.rand(120, 2, generator=gen, dtype=torch.float64) * 2 - 1
    y = torch.where(X[:, 0] ** 2 + X[:, 1] > 0.3, 1.0, -1.0).to(torch.float64)
    clf = OneVsRestSVC(kernel=name, C=10.0, gamma=1.0, degree=degree, coef0=1.0)
    clf.fit([(X, y), (X, -y)])
    pts = torch.rand(15, 2, generator=gen, dtype=torch.float64) * 2 - 1
    for a in range(2):
        est = clf.estimators_[a]
        sv, c = est.support_vectors_, est.dual_coef_
        if name == "rbf":  # 2β Σ_j y_j α_j (x_j − x) k(x_j, x)
            diff = sv[None, :, :] - pts[:, None, :]
            k = torch.exp(-1.0 * (diff**2).sum(-1))
            expected = 2.0 * ((c * k)[..., None] * diff).sum(1)
        else:  # d Σ_j y_j α_j (x_j·x + r)^(d−1) x_j
            expected = degree * ((c * (pts @ sv.T + 1.0) ** (degree - 1)) @ sv)
        torch.testing.assert_close(normals(clf, a, pts), expected, rtol=1e-10, atol=1e-10)
