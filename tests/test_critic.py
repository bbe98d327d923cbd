"""The critic's regression: V̂ by ridge regression on kernel features at landmarks."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from torchdrcpi.critic import fit_value


def _data(n=2000, dtype=torch.float64, seed=0):
    g = torch.Generator().manual_seed(seed)
    z = torch.rand(n, 2, generator=g, dtype=dtype) * 2 - 1
    y = torch.sin(3 * z[:, 0]) * torch.cos(2 * z[:, 1])
    return z, y, g


def test_the_weights_are_the_ridge_closed_form():
    z, y, g = _data(n=400)
    value = fit_value(z, y, landmarks=50, gamma=2.0, ridge=1e-2, generator=g)
    # the same problem in numpy: Φ at the chosen landmarks, the normal equations solved
    Z, L = z.numpy(), value.landmarks.numpy()
    phi = np.exp(-2.0 * ((Z[:, None, :] - L[None, :, :]) ** 2).sum(-1))
    n = len(Z)
    w = np.linalg.solve(
        phi.T @ phi / n + 1e-2 * np.eye(50), phi.T @ (y.numpy() - y.mean().item()) / n
    )
    np.testing.assert_allclose(value.weights.numpy(), w, rtol=1e-8, atol=1e-10)
    assert value.bias.item() == pytest.approx(y.mean().item())
    np.testing.assert_allclose(value(z).numpy(), y.mean().item() + phi @ w, rtol=1e-8, atol=1e-10)


def test_a_smooth_value_is_learned_from_noisy_returns():
    z, y, g = _data(n=5000)
    noisy = y + 0.3 * torch.randn(len(y), generator=g, dtype=y.dtype)
    value = fit_value(z, noisy, landmarks=300, gamma=3.0, ridge=1e-4, generator=g)
    test, truth, _ = _data(n=1000, seed=1)
    assert (value(test) - truth).abs().mean() < 0.05  # the noise's std is 0.3


def test_dtype_and_device_follow_the_data():
    z, y, g = _data(n=300, dtype=torch.float32)
    value = fit_value(z, y, landmarks=40, generator=g)
    assert value(z).dtype == torch.float32 and value.weights.device == z.device
    assert value(z[:0]).shape == (0,)


def test_the_landmarks_follow_the_seed():
    z, y, _ = _data(n=300)
    a = fit_value(z, y, landmarks=40, generator=torch.Generator().manual_seed(5))
    b = fit_value(z, y, landmarks=40, generator=torch.Generator().manual_seed(5))
    c = fit_value(z, y, landmarks=40, generator=torch.Generator().manual_seed(6))
    assert torch.equal(a.weights, b.weights) and not torch.equal(a.landmarks, c.landmarks)


@pytest.mark.parametrize(
    "kw, message",
    [({"landmarks": 0}, "landmarks"), ({"gamma": -1.0}, "gamma"), ({"ridge": 0.0}, "ridge")],
)
def test_bad_settings_are_refused_by_name(kw, message):
    z, y, _ = _data(n=20)
    with pytest.raises(ValueError, match=message):
        fit_value(z, y, **kw)


def test_mismatched_targets_are_refused():
    z, y, _ = _data(n=20)
    with pytest.raises(ValueError, match="targets"):
        fit_value(z, y[:5])
