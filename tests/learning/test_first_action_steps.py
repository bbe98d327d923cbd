"""Rollouts that hold the action under test (``first_action_steps``), against hand-computed
walks and a one-transition-at-a-time reference."""

import pytest
import torch

from tests.walk import Walk
from torchdrcpi import domains
from torchdrcpi.config import Config
from torchdrcpi.episodes import simulate
from torchdrcpi.policies import RandomGridPolicy
from torchdrcpi.rollouts import estimate_q, estimate_q_adaptive_many, estimate_q_many


def always(action):
    return lambda s: torch.full((s.shape[0],), action, dtype=torch.long)


def _reference(domain, policy, states, actions, hold, horizon, noise=None):
    """Each episode stepped alone: ``actions[i]`` for ``hold`` transitions, then the policy;
    ``noise[i, t]`` (if given) is added to the control of transition t."""
    returns, lengths = [], []
    for i in range(states.shape[0]):
        s, ret, disc, t = states[i : i + 1], 0.0, 1.0, 0
        while t < horizon:
            a = torch.tensor([int(actions[i])]) if t < hold else policy(s)
            u = domain.actions[a]
            if noise is not None:
                u = u + noise[i, t] * domain.noise_std
            s, r, term = domain.transition(s, u)
            ret += disc * float(r)
            disc *= domain.gamma
            t += 1
            if bool(term):
                break
        returns.append(ret)
        lengths.append(t)
    return torch.tensor(returns, dtype=torch.float64), lengths


def test_a_held_action_by_hand_on_the_walk():
    walk = Walk()  # step 0.25, γ = 0.9, reward 1 on reaching x >= 1
    g = walk.gamma
    states = torch.tensor([[0.0], [0.0], [0.75], [0.5]], dtype=torch.float64)
    first = torch.tensor([0, 1, 1, 0])
    ep = simulate(walk, always(1), states, first_actions=first, first_action_steps=3, max_steps=20)
    # left 3 from 0 (to -0.75), then 7 right; right 3 from 0 (to 0.75), then 1 right;
    # right from 0.75 ends on the first held step; left 3 from 0.5 (to -0.25), then 5 right
    assert ep.lengths.tolist() == [10, 4, 1, 8]
    assert ep.terminated.tolist() == [True] * 4
    expected = torch.tensor([g**9, g**3, 1.0, g**7], dtype=torch.float64)
    torch.testing.assert_close(ep.returns, expected, rtol=0, atol=1e-15)
    # held for one step: the plain forced first action
    one = simulate(walk, always(1), states, first_actions=first, first_action_steps=1, max_steps=20)
    plain = simulate(walk, always(1), states, first_actions=first, max_steps=20)
    assert torch.equal(one.returns, plain.returns) and torch.equal(one.lengths, plain.lengths)


def test_q_of_a_held_action_by_hand():
    walk = Walk()
    g = walk.gamma
    states = torch.tensor([[0.0], [0.5]], dtype=torch.float64)
    est = estimate_q(walk, always(1), states, n_rollouts=2, horizon=30, first_action_steps=2)
    # from 0: left 2 (to -0.5) then 6 right -> 8 steps; right 2 then 2 right -> 4 steps
    # from 0.5: left 2 (to 0) then 4 right -> 6 steps; right 2 reaches the goal -> 2 steps
    expected = torch.tensor([[g**7, g**3], [g**5, g**1]], dtype=torch.float64)
    torch.testing.assert_close(est.q, expected, rtol=0, atol=1e-15)
    assert est.simulation_steps == 2 * (8 + 4 + 6 + 2)


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_held_rollouts_equal_a_transition_by_transition_reference():
    # many episodes end during the hold (the batch is compacted while the action is held)
    mc = domains.make("mountain_car", noise_std=0.0)
    pi = RandomGridPolicy(mc, seed=3, resolution=6)
    n = 700
    states = mc.sample_uniform(n, torch.Generator().manual_seed(0))
    states[: n // 2, 0] = 0.49  # next to the goal: most of these end within the hold
    states[: n // 2, 1] = 0.02
    first = torch.randint(0, 3, (n,), generator=torch.Generator().manual_seed(1))
    ep = simulate(mc, pi, states, first_actions=first, first_action_steps=6, max_steps=80)
    ret, lengths = _reference(mc, pi, states, first, 6, 80)
    assert (torch.tensor(lengths[: n // 2]) < 6).sum() > 256  # compaction during the hold
    assert ep.lengths.tolist() == lengths
    torch.testing.assert_close(ep.returns, ret, rtol=0, atol=1e-13)
    # with noise: the same numbers as the reference reading the same noise
    noisy = domains.make("mountain_car", noise_std=0.3)
    gen = torch.Generator().manual_seed(2)
    same = torch.Generator().manual_seed(2)  # one float32 normal per episode and step
    eps = torch.stack([torch.randn(n, generator=same) for _ in range(80)], 1).double()
    ep = simulate(
        noisy, pi, states, first_actions=first, first_action_steps=6, max_steps=80, generator=gen
    )
    ret, lengths = _reference(noisy, pi, states, first, 6, 80, noise=eps)
    assert ep.lengths.tolist() == lengths
    torch.testing.assert_close(ep.returns, ret, rtol=0, atol=1e-12)


def test_fixed_and_adaptive_estimates_hold_the_action():
    walk = Walk()
    states = [torch.tensor([[0.0], [0.5]], dtype=torch.float64)]
    gens = [torch.Generator().manual_seed(0)]
    fixed = estimate_q_many(walk, always(1), states, 2, 30, gens, first_action_steps=2)[0]
    adaptive = estimate_q_adaptive_many(
        walk,
        always(1),
        states,
        4,
        30,
        lambda j, r: torch.Generator().manual_seed(r),
        round_size=2,
        first_action_steps=2,
    )[0]
    alone = estimate_q(walk, always(1), states[0], 2, 30, first_action_steps=2)
    torch.testing.assert_close(fixed.q, alone.q, rtol=0, atol=0)
    torch.testing.assert_close(adaptive.q, alone.q, rtol=0, atol=0)
    assert not torch.equal(alone.q, estimate_q(walk, always(1), states[0], 2, 30).q)


def test_bad_first_action_steps_are_refused_before_any_work():
    walk = Walk()
    s = torch.zeros(2, 1, dtype=torch.float64)
    first = torch.tensor([0, 1])
    for bad in (0, 11, 2.0, True):
        with pytest.raises(ValueError, match=r"first_action_steps must be an integer in \[1"):
            simulate(walk, always(1), s, first_actions=first, first_action_steps=bad, max_steps=10)
        with pytest.raises(ValueError, match=r"first_action_steps must be an integer in \[1"):
            estimate_q(walk, always(1), s, 1, 10, first_action_steps=bad)
    with pytest.raises(ValueError, match="needs first_actions"):
        simulate(walk, always(1), s, first_action_steps=2, max_steps=10)
    with pytest.raises(ValueError, match=r"first_action_steps must be an integer in \[1, 100\]"):
        Config(first_action_steps=101)
    with pytest.raises(ValueError, match="first_action_steps must be an integer >= 1"):
        Config(first_action_steps=0)
    assert Config(first_action_steps=100, horizon=100).rollout.first_action_steps == 100


@pytest.mark.parametrize("rollouts", ["fixed", "adaptive"])
def test_the_loop_rolls_out_with_the_configured_hold(monkeypatch, rollouts):
    import torchdrcpi
    from torchdrcpi import rollouts as rollouts_module

    seen = []
    real = rollouts_module.simulate

    def spy(*args, **kwargs):
        seen.append(kwargs.get("first_action_steps", 1))
        return real(*args, **kwargs)

    monkeypatch.setattr(rollouts_module, "simulate", spy)
    kw = dict(K=4, U=30, L=1, evaluation_episodes=5, evaluation_steps=50, max_iterations=1)
    torchdrcpi.fit(
        "pendulum", seed=0, progress=False, rollouts=rollouts, first_action_steps=3, **kw
    )
    assert seen and set(seen) == {3}
