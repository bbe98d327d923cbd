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


# --- the critic in the rollouts: Q̂ = Σ_{t<m} γ^t r_t + γ^m V̂(s_m) -----------------------

from tests.walk import Walk  # noqa: E402
from torchdrcpi.critic import Truncation  # noqa: E402
from torchdrcpi.episodes import simulate  # noqa: E402
from torchdrcpi.rollouts import estimate_q_adaptive_many, estimate_q_many  # noqa: E402


def _right(s):
    return torch.ones(s.shape[0], dtype=torch.long)


def _true_value(walk):
    """V of "always right" on the walk: the goal after n steps pays γ^(n−1)."""

    def value(z):
        x = walk.unscale(z)[:, 0]
        n = torch.ceil((1.0 - x) / walk.params.step - 1e-9).clamp(min=1)
        return walk.gamma ** (n - 1)

    return value


def _probes():
    return torch.linspace(-1.0, 0.9, 20, dtype=torch.float64)[:, None]


@pytest.mark.parametrize("m", [1, 2, 5])
def test_the_exact_value_beyond_m_gives_the_full_rollout(m):
    walk = Walk()
    full = estimate_q_many(walk, _right, [_probes()], 1, 30, [None])[0]
    cut = Truncation(_true_value(walk), m)
    short = estimate_q_many(walk, _right, [_probes()], 1, 30, [None], truncation=cut)[0]
    torch.testing.assert_close(short.q, full.q, rtol=0, atol=1e-12)
    assert short.simulation_steps < full.simulation_steps  # m steps at most, not 30


def test_a_zero_critic_at_m_equal_h_is_the_paper_rollout():
    walk = Walk(noise_std=0.3)
    zero = Truncation(lambda z: torch.zeros(z.shape[0], dtype=z.dtype), 12)
    gens = [torch.Generator().manual_seed(4)]
    paper = estimate_q_many(walk, _right, [_probes()], 3, 12, gens)[0]
    gens = [torch.Generator().manual_seed(4)]
    critic = estimate_q_many(walk, _right, [_probes()], 3, 12, gens, truncation=zero)[0]
    assert torch.equal(paper.q, critic.q) and paper.simulation_steps == critic.simulation_steps


def test_a_terminal_before_m_adds_nothing():
    walk = Walk()
    one = Truncation(lambda z: torch.ones(z.shape[0], dtype=z.dtype), 3)
    states = torch.tensor([[0.75], [0.0]], dtype=torch.float64)
    q = estimate_q_many(walk, _right, [states], 1, 10, [None], truncation=one)[0].q
    g = walk.gamma
    # from 0.75 right ends at once (reward 1); left, then right twice: 0.5, 0.75, 1.0 ends
    # at the third step (γ², nothing added); a bootstrap would have added γ³ · 1
    assert q[0].tolist() == pytest.approx([g**2, 1.0], abs=1e-12)
    # from 0: nothing reached within 3 steps either way
    assert q[1].tolist() == pytest.approx([g**3, g**3], abs=1e-12)


def test_batched_probe_sets_equal_one_by_one_with_the_critic():
    walk = Walk(noise_std=0.3)
    cut = Truncation(_true_value(walk), 4)
    a, b = _probes()[:7], _probes()[7:]

    def gens():
        return [torch.Generator().manual_seed(1), torch.Generator().manual_seed(2)]

    both = estimate_q_many(walk, _right, [a, b], 5, 20, gens(), truncation=cut, crn=True)
    g1, g2 = gens()
    alone = [
        estimate_q_many(walk, _right, [a], 5, 20, [g1], truncation=cut, crn=True)[0],
        estimate_q_many(walk, _right, [b], 5, 20, [g2], truncation=cut, crn=True)[0],
    ]
    for x, y in zip(both, alone, strict=True):
        assert torch.equal(x.q, y.q) and x.simulation_steps == y.simulation_steps


def test_adaptive_rounds_use_the_critic_too():
    walk = Walk()
    cut = Truncation(_true_value(walk), 2)
    full = estimate_q_many(walk, _right, [_probes()], 4, 30, [None])[0]
    adaptive = estimate_q_adaptive_many(
        walk, _right, [_probes()], 4, 30, lambda j, r: None, round_size=2, truncation=cut
    )[0]
    torch.testing.assert_close(adaptive.q, full.q, rtol=0, atol=1e-12)


def test_the_critic_m_must_lie_within_the_horizon():
    walk = Walk()
    with pytest.raises(ValueError, match="critic_steps"):
        estimate_q_many(walk, _right, [_probes()], 1, 5, [None], truncation=Truncation(len, 6))


def test_the_walk_value_is_learned_from_episode_returns():
    walk = Walk()
    g = torch.Generator().manual_seed(0)
    starts = walk.sample_uniform(3000, g)
    returns = simulate(walk, _right, starts, max_steps=50).returns
    value = fit_value(walk.scale(starts), returns, landmarks=200, gamma=20.0, generator=g)
    grid = torch.linspace(-1.0, 0.99, 400, dtype=torch.float64)[:, None]
    truth = _true_value(walk)(walk.scale(grid))
    assert (value(walk.scale(grid)) - truth).abs().mean() < 0.02


# --- the critic's targets where it is queried: visited states every m steps -------------

from torchdrcpi.critic import visited_targets  # noqa: E402


def test_visited_targets_are_the_states_every_m_steps_with_their_returns_to_go():
    walk = Walk()
    g = walk.gamma
    starts = torch.tensor([[-1.0], [0.5]], dtype=torch.float64)
    found = visited_targets(walk, _right, starts, max_steps=20, every=3)
    # from -1 the goal is 8 steps right: targets at t = 0, 3, 6 (x = -1, -0.25, 0.5; the
    # goal 8, 5, 2 steps on, paying γ^7, γ^4, γ); from 0.5 at t = 0 only (γ)
    got = sorted(zip(found.states[:, 0].tolist(), found.returns.tolist(), strict=True))
    want = [(-1.0, g**7), (-0.25, g**4), (0.5, g), (0.5, g)]
    assert [x for x, _ in got] == pytest.approx([x for x, _ in want], abs=1e-12)
    assert [y for _, y in got] == pytest.approx([y for _, y in want], abs=1e-12)
    assert found.transitions == 8 + 2 == simulate(walk, _right, starts, max_steps=20).transitions
    # and they are V of the policy there
    torch.testing.assert_close(
        found.returns, _true_value(walk)(walk.scale(found.states)), rtol=0, atol=1e-12
    )


def test_visited_targets_stop_at_half_the_horizon_and_cut_episodes_return_what_they_got():
    walk = Walk()
    starts = torch.tensor([[-1.0]], dtype=torch.float64)
    # max_steps 6: t = 0..3 are targets (t <= 6 // 2); the goal (8 steps) lies beyond
    found = visited_targets(walk, _right, starts, max_steps=6, every=1)
    assert sorted(found.states[:, 0].tolist()) == pytest.approx([-1.0, -0.75, -0.5, -0.25])
    assert found.returns.tolist() == [0.0] * 4 and found.transitions == 6


def test_visited_targets_follow_the_seed_and_the_dtype():
    walk = Walk(noise_std=0.3, dtype=torch.float32)
    starts = walk.sample_uniform(50, torch.Generator().manual_seed(0))

    def run(seed):
        gen = torch.Generator().manual_seed(seed)
        return visited_targets(walk, _right, starts, max_steps=30, every=2, generator=gen)

    a, b, c = run(3), run(3), run(4)
    assert torch.equal(a.states, b.states) and torch.equal(a.returns, b.returns)
    assert not torch.equal(a.returns, c.returns)
    assert a.states.dtype == a.returns.dtype == torch.float32


def test_a_critic_fitted_on_visited_targets_learns_the_walk_value():
    walk = Walk()
    g = torch.Generator().manual_seed(0)
    found = visited_targets(walk, _right, walk.sample_uniform(500, g), max_steps=50, every=1)
    value = fit_value(walk.scale(found.states), found.returns, landmarks=200, gamma=20.0)
    grid = torch.linspace(-1.0, 0.99, 400, dtype=torch.float64)[:, None]
    truth = _true_value(walk)(walk.scale(grid))
    assert (value(walk.scale(grid)) - truth).abs().mean() < 0.02


@pytest.mark.parametrize(
    "kw, message",
    [({"max_steps": 0}, "max_steps"), ({"every": 0}, "every")],
)
def test_visited_targets_refuse_bad_settings_by_name(kw, message):
    walk = Walk()
    starts = torch.zeros(3, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match=message):
        visited_targets(walk, _right, starts, **{"max_steps": 10, "every": 2, **kw})
    with pytest.raises(ValueError, match="start"):
        visited_targets(walk, _right, starts[:0], max_steps=10, every=2)


# --- fit with a critic ---------------------------------------------------------------------

import torchdrcpi  # noqa: E402

TINY = dict(K=4, U=40, M=12, L=2, H=40, evaluation_episodes=6, evaluation_steps=200)
CRITIC = dict(critic=True, critic_steps=10, critic_starts=50, critic_landmarks=30)


def test_a_fit_with_the_critic_is_reproducible_and_counts_its_episodes():
    a = torchdrcpi.fit("mountain_car", seed=1, progress=False, max_iterations=2, **TINY, **CRITIC)
    b = torchdrcpi.fit("mountain_car", seed=1, progress=False, max_iterations=2, **TINY, **CRITIC)
    assert [r.simulation_steps for r in a.history] == [r.simulation_steps for r in b.history]
    assert torch.equal(a.history[0].probe_states, b.history[0].probe_states)
    # every rollout runs m = 10 steps at most; the first attempt of an iteration also
    # counts the critic's episodes (50 of at most 200 steps)
    first = a.history[0]
    assert first.simulation_steps > first.rollouts * 10
    assert all(r.simulation_steps <= r.rollouts * 10 for r in a.history[1:] if r.iteration == 1)


def test_a_float32_fit_with_the_critic_computes_in_float32():
    r = torchdrcpi.fit(
        "mountain_car", seed=0, progress=False, dtype="float32", max_iterations=1, **TINY, **CRITIC
    )
    assert r.domain.dtype == torch.float32 and r.history[0].probe_states.dtype == torch.float32


@pytest.mark.parametrize("targets", ["visited", "both"])
def test_a_fit_with_visited_targets_is_reproducible_and_batching_changes_nothing(targets):
    kw = dict(seed=1, progress=False, max_iterations=2, **TINY, **CRITIC)
    kw["critic_targets"] = targets
    a, b = (torchdrcpi.fit("mountain_car", batch_attempts=m, **kw) for m in (True, False))
    c = torchdrcpi.fit("mountain_car", batch_attempts=True, **kw)
    for x in (b, c):
        assert [(r.iteration, r.attempt, r.accepted) for r in a.history] == [
            (r.iteration, r.attempt, r.accepted) for r in x.history
        ]
        assert [r.evaluation for r in a.history] == [r.evaluation for r in x.history]
        assert a.simulation_steps == x.simulation_steps
    # the targets differ from the box's: another critic, other rollouts
    box = torchdrcpi.fit("mountain_car", batch_attempts=True, **{**kw, "critic_targets": "box"})
    assert [r.evaluation for r in box.history] != [r.evaluation for r in a.history]


def test_an_unknown_critic_target_is_refused_before_any_work():
    with pytest.raises(ValueError, match="critic_targets must be one of"):
        torchdrcpi.fit("mountain_car", critic=True, critic_targets="tails", progress=False)
