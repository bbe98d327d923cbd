"""The SVM classes refuse a boolean C and NaN features."""

from __future__ import annotations

import math

import pytest
import torch

from torchdrcpi.svm import KernelSVC

NAN, INF = math.nan, math.inf


def test_svm_refuses_boolean_C():
    X = torch.randn(6, 2, generator=torch.Generator().manual_seed(0)).double()
    with pytest.raises(ValueError, match="C"):
        KernelSVC(C=True).fit(X, torch.tensor([1.0, -1.0] * 3).double())


def test_svm_predict_refuses_nan():
    X = torch.randn(6, 2, generator=torch.Generator().manual_seed(1)).double()
    m = KernelSVC().fit(X, torch.tensor([1.0, -1.0] * 3).double())
    with pytest.raises(ValueError, match="NaN"):
        m.predict(torch.full((1, 2), NAN).double())
