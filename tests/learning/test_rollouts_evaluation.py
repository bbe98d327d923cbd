import pytest
import torch

from tests.walk import Walk
from torchdrcpi.evaluation import evaluate
from torchdrcpi.rollouts import estimate_q


def always(action):
    return lambda s: torch.full((s.shape[0],), action, dtype=torch.long)


def test_q_of_fixed_policy_equals_hand_computed_discounted_sum():
    walk = Walk()
    g = walk.gamma
    states = torch.tensor([[0.0], [0.5]], dtype=torch.float64)
    est = estimate_q(walk, always(1), states, n_rollouts=3, horizon=10)
    # From 0: right reaches 1 after 4 steps (reward at step 4 -> γ^3); left goes to -0.25
    # then needs 5 more steps (γ^5). From 0.5: right 2 steps (γ), left 4 steps (γ^3).
    expected = torch.tensor([[g**5, g**3], [g**3, g**1]], dtype=torch.float64)
    torch.testing.assert_close(est.q, expected, rtol=0, atol=1e-12)
    assert torch.all(est.std == 0)
    assert est.rollouts == 2 * 2 * 3
    # Transitions until termination: (6 + 4 + 4 + 2) per trial, 3 trials.
    assert est.simulation_steps == 3 * (6 + 4 + 4 + 2)


def test_horizon_truncates_rollouts():
    walk = Walk()
    states = torch.tensor([[0.0]], dtype=torch.float64)
    est = estimate_q(walk, always(1), states, n_rollouts=1, horizon=4)
    # Left needs 6 steps: truncated at 4 with no reward; right reaches at step 4.
    torch.testing.assert_close(est.q, torch.tensor([[0.0, walk.gamma**3]], dtype=torch.float64))
    assert est.simulation_steps == 8


def test_q_std_is_spread_of_rollout_returns():
    walk = Walk(noise_std=1.0)
    states = torch.zeros(4, 1, dtype=torch.float64)
    gen = torch.Generator().manual_seed(0)
    est = estimate_q(walk, always(1), states, n_rollouts=20, horizon=30, generator=gen)
    assert (est.std > 0).all()
    # Same seed => identical estimate.
    est2 = estimate_q(
        walk,
        always(1),
        states,
        n_rollouts=20,
        horizon=30,
        generator=torch.Generator().manual_seed(0),
    )
    torch.testing.assert_close(est.q, est2.q, rtol=0, atol=0)


def test_bad_rollout_arguments():
    walk = Walk()
    with pytest.raises(ValueError, match=">= 1"):
        estimate_q(walk, always(1), torch.zeros(1, 1, dtype=torch.float64), 0, 10)
    with pytest.raises(ValueError, match="shape"):
        estimate_q(walk, always(1), torch.zeros(1, 2, dtype=torch.float64), 1, 10)


def test_evaluate_goal_domain_by_hand():
    walk = Walk()
    ev = evaluate(walk, always(1), episodes=5, max_steps=50)
    assert ev.success_rate == 1.0
    assert ev.mean_steps == 4.0
    assert ev.mean_return == pytest.approx(walk.gamma**3)
    assert ev.steps == 5 * 4
    ev = evaluate(walk, always(0), episodes=3, max_steps=50)
    assert ev.success_rate == 0.0
    assert ev.mean_steps == 50.0
    assert ev.mean_return == 0.0
    assert ev.steps == 3 * 50


def test_evaluate_survival_domain_counts_falling_as_failure():
    from torchdrcpi import domains

    pend = domains.make("pendulum")
    gen = torch.Generator().manual_seed(0)
    # Pushing one way all the time topples the pendulum within a few seconds.
    ev = evaluate(pend, always(2), episodes=20, max_steps=200, generator=gen)
    assert ev.success_rate == 0.0
    assert ev.mean_steps < 200
    # Every step before the fall earns 1 (the falling step 0): an episode of T steps returns
    # (1 - γ^(T-1)) / (1 - γ), concave in T, so the mean return is at most that of the mean
    # length (Jensen), and above that of the shortest possible episode (one step: 0)
    g = pend.gamma
    assert 0 < ev.mean_return <= (1 - g ** (ev.mean_steps - 1)) / (1 - g) + 1e-12


def test_goal_reached_exactly_at_the_step_limit_is_not_a_success():
    # Walk reaches the goal at step 4: "in < max_steps steps" fails for max_steps = 4.
    walk = Walk()
    assert evaluate(walk, always(1), episodes=2, max_steps=5).success_rate == 1.0
    ev = evaluate(walk, always(1), episodes=2, max_steps=4)
    assert ev.success_rate == 0.0 and ev.mean_steps == 4.0


def test_success_steps_counts_the_goal_within_them_the_last_included():
    # Walk reaches the goal at step 4 (gymnasium counts a goal on the limit's last step).
    walk = Walk()
    within = evaluate(walk, always(1), episodes=2, max_steps=50, success_steps=4)
    assert within.success_rate == 1.0 and within.mean_steps == 4.0
    late = evaluate(walk, always(1), episodes=2, max_steps=50, success_steps=3)
    assert late.success_rate == 0.0
    # the episodes still run to max_steps: the return and steps do not change
    assert late.mean_return == within.mean_return and late.steps == within.steps


def test_success_steps_on_a_survival_domain_counts_a_late_fall_as_a_success():
    from torchdrcpi import domains

    pend = domains.make("pendulum")
    falls = evaluate(pend, always(2), episodes=20, max_steps=200, seed=0)
    first_fall = int(min(falls.mean_steps, 200))
    ev = evaluate(pend, always(2), episodes=20, max_steps=200, seed=0, success_steps=1)
    assert ev.success_rate == 1.0  # nobody falls on the first step
    ev = evaluate(pend, always(2), episodes=20, max_steps=200, seed=0, success_steps=200)
    assert ev.success_rate == falls.success_rate == 0.0
    assert first_fall > 1


@pytest.mark.parametrize("bad", [0, 51, 2.5, True, "4"])
def test_success_steps_must_be_within_max_steps(bad):
    with pytest.raises(ValueError, match="success_steps"):
        evaluate(Walk(), always(1), episodes=1, max_steps=50, success_steps=bad)
