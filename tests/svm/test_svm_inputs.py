"""The SVMs refuse inputs they cannot compute on, with a ValueError naming the input: no
features, tensors on the meta device (no values) or sparse ones, at fit and at predict."""

import pytest
import torch

from torchdrcpi.svm import KernelSVC, OneVsRestSVC

X = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 1.0], [1.0, 0.0]], dtype=torch.float64)
Y = torch.tensor([1.0, -1.0, 1.0, -1.0])
NO_FEATURES = torch.zeros(4, 0, dtype=torch.float64)
META = torch.zeros(4, 2, dtype=torch.float64, device="meta")


def _fits():
    return {
        "KernelSVC": lambda x: KernelSVC().fit(x, Y),
        "OneVsRestSVC": lambda x: OneVsRestSVC().fit([(x, Y), (x, -Y)]),
    }


@pytest.mark.parametrize("which", ["KernelSVC", "OneVsRestSVC"])
def test_fit_refuses_a_training_set_without_features(which):
    with pytest.raises(ValueError, match=r"X.* must have at least one feature .* shape \(4, 0\)"):
        _fits()[which](NO_FEATURES)


@pytest.mark.parametrize("which", ["KernelSVC", "OneVsRestSVC"])
@pytest.mark.parametrize("bad", [META, X.to_sparse()], ids=["meta", "sparse"])
def test_fit_refuses_tensors_without_dense_values(which, bad):
    with pytest.raises(ValueError, match=r"X.* must be a dense tensor with values"):
        _fits()[which](bad)


@pytest.mark.parametrize("bad", [META[:3], X.to_sparse()], ids=["meta", "sparse"])
def test_predict_refuses_tensors_without_dense_values(bad):
    for model in (KernelSVC().fit(X, Y), OneVsRestSVC().fit([(X, Y), (X, -Y)])):
        with pytest.raises(ValueError, match="X must be a dense tensor with values"):
            model.predict(bad)
        with pytest.raises(ValueError, match="X must be a dense tensor with values"):
            model.decision_function(bad)


def test_labels_on_the_meta_device_are_refused():
    with pytest.raises(ValueError, match=r"y must be a dense tensor with values"):
        KernelSVC().fit(X, Y.to("meta"))


def test_valid_inputs_still_fit_and_predict_alike():
    a = OneVsRestSVC().fit([(X, Y), (X, -Y)]).predict(X)
    b = OneVsRestSVC().fit([(X.numpy(), Y.numpy()), (X.tolist(), (-Y).tolist())]).predict(X)
    assert torch.equal(a, b)
    empty = OneVsRestSVC().fit([(X, Y), ([], [])])  # an action without data: constant
    assert empty.predict(X).shape == (4,)
