"""The lookahead policy against a hand-rolled loop of the domain's own step, the policy
improvement theorem, and gymnasium's own environment."""

import numpy as np
import pytest
import torch

from torchdrcpi import domains
from torchdrcpi.episodes import simulate
from torchdrcpi.policies import LookaheadPolicy, Policy, RandomGridPolicy


def _mountain_car(**kw):
    return domains.make("mountain_car", noise_std=0.3, **kw)


class Late(Policy):
    """Push with the velocity, but coast while drifting slowly left: reaches the goal from
    every start, not in the fewest steps (so a lookahead has something to change)."""

    def __init__(self, domain):
        self.domain = domain

    def __call__(self, states):
        v = states[:, 1]
        return torch.where(v >= 0, 2, torch.where(v < -0.005, 0, 1))

    def save(self, path):
        raise NotImplementedError


def _starts(domain, n, seed=0):
    return domain.sample_initial(n, torch.Generator().manual_seed(seed))


def _hand_returns(domain, policy, state, first, horizon, steps=False):
    """One episode by the domain's step, one transition at a time: ``first``, then π;
    its discounted return (its length with ``steps``)."""
    quiet = domain.without_noise()
    s, total, discount, n = state[None, :], 0.0, 1.0, 0
    a = torch.tensor([first])
    while n < horizon:
        s, r, done = quiet.step(s, a, None)
        n += 1
        total += discount * float(r[0])
        discount *= domain.gamma
        if bool(done[0]):
            break
        a = policy(s)
    return n if steps else total


def test_action_values_and_choices_equal_a_hand_loop():
    domain = _mountain_car()
    base = Late(domain)
    planner = LookaheadPolicy(base, horizon=150)
    states = _starts(domain, 6)
    q = planner.action_values(states)
    assert q.shape == (6, 3) and q.dtype == domain.dtype
    hand = torch.tensor(
        [[_hand_returns(domain, base, s, a, 150) for a in range(3)] for s in states],
        dtype=domain.dtype,
    )
    torch.testing.assert_close(q, hand, rtol=1e-12, atol=1e-14)
    # every rollout ran until the goal (reached within the horizon here) or the horizon
    assert planner.transitions == sum(
        _hand_returns(domain, base, s, a, 150, steps=True) for s in states for a in range(3)
    )
    own = base(states)
    best = hand.max(1)
    expected = torch.where(best.values > hand.gather(1, own[:, None])[:, 0], best.indices, own)
    assert torch.equal(planner(states), expected)
    # single states (as gymnasium's agent asks) give the same actions
    assert [planner.act(s.tolist()) for s in states] == expected.tolist()


def test_ties_keep_the_base_policy_action():
    # one transition far from the goal: every action returns 0, so nothing may change
    domain = _mountain_car()
    base = RandomGridPolicy(domain, seed=3)
    states = _starts(domain, 50, seed=1)
    planner = LookaheadPolicy(base, horizon=1)
    assert bool((planner.action_values(states) == 0).all())
    assert torch.equal(planner(states), base(states))


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_never_worse_than_the_base_policy_noise_free(dtype):
    # deterministic simulator, rollouts longer than any episode: exact Q, so the
    # improvement theorem holds start by start
    domain = _mountain_car(dtype=dtype)
    base = Late(domain)
    quiet = domain.without_noise()
    starts = _starts(domain, 20, seed=2)
    mine = simulate(quiet, base, starts, max_steps=250)
    planner = LookaheadPolicy(base, horizon=250)
    better = simulate(quiet, planner, starts, max_steps=250)
    assert bool(mine.terminated.all()) and bool(better.terminated.all())
    assert bool((better.lengths <= mine.lengths).all())
    assert int(better.lengths.sum()) < int(mine.lengths.sum())
    assert planner(starts).dtype == torch.int64


@pytest.mark.slow  # 5-20 s
def test_in_gymnasium_episode_by_episode_no_worse():
    gym = pytest.importorskip("gymnasium")
    import torchdrcpi.gym as tgym

    domain = _mountain_car()
    base = Late(domain)
    env = gym.make("MountainCar-v0")
    # exact in the simulator; in gymnasium up to round-off (float32 observations), which
    # decides no near-tie on these four episodes
    mine = tgym.evaluate(base, env, episodes=4, seed=7)
    planned = tgym.evaluate(LookaheadPolicy(base, horizon=200), env, episodes=4, seed=7)
    assert all(p >= m for p, m in zip(planned.episode_rewards, mine.episode_rewards, strict=True))
    assert planned.mean_reward > mine.mean_reward
    assert np.isfinite(planned.mean_reward)


def test_bad_arguments_are_refused_before_any_work():
    domain = _mountain_car()
    base = Late(domain)
    for bad in (0, -3, 2.5, True, "10"):
        with pytest.raises((TypeError, ValueError), match="horizon"):
            LookaheadPolicy(base, horizon=bad)
    with pytest.raises(TypeError, match="policy"):
        LookaheadPolicy(lambda s: s[:, 0].long(), horizon=10)
    planner = LookaheadPolicy(base, horizon=10)
    with pytest.raises(ValueError, match="shape"):
        planner(torch.zeros(3, 5, dtype=torch.float64))
    with pytest.raises(TypeError, match="base policy"):
        planner.save("x.pt")
    assert "horizon=10" in repr(planner) and "Late" in repr(planner)


class Coast(Policy):
    """Never pushes: from the valley's bottom no episode reaches the goal."""

    def __init__(self, domain):
        self.domain = domain
        self.calls = 0

    def __call__(self, states):
        self.calls += 1
        return torch.ones(states.shape[0], dtype=torch.int64)

    def save(self, path):
        raise NotImplementedError


def test_the_count_is_the_planning_alone_in_long_simulated_episodes():
    # past 256 steps simulate records its step; it must not call the policy once more to
    # build an example input (a planner would plan, and count, one decision too many)
    domain = _mountain_car()
    starts = _starts(domain, 4, seed=3)
    coast = Coast(domain)
    ep = simulate(domain.without_noise(), coast, starts, max_steps=300)
    assert not bool(ep.terminated.any()) and coast.calls == 300  # one per step
    planner = LookaheadPolicy(Coast(domain), horizon=1)
    ep = simulate(domain.without_noise(), planner, starts, max_steps=300)
    assert not bool(ep.terminated.any())
    assert planner.transitions == 300 * 4 * domain.n_actions  # N · n_actions per decision


def test_states_of_another_floating_dtype_are_planned_in_the_domain_s():
    domain = _mountain_car()
    planner = LookaheadPolicy(Late(domain), horizon=150)
    states = _starts(domain, 5, seed=4)
    assert torch.equal(planner(states.float()), planner(states.float().double()))
    assert planner.action_values(states.float()).dtype == domain.dtype


def test_a_gain_within_round_off_keeps_the_base_action_and_a_larger_one_does_not():
    domain = _mountain_car()
    base = Late(domain)
    planner = LookaheadPolicy(base, horizon=5)
    states = _starts(domain, 2, seed=5)
    own = base(states)
    eps = torch.finfo(torch.float64).eps
    q = torch.full((2, 3), 1.0, dtype=torch.float64)
    other = (own + 1) % 3
    q[0, other[0]] = 1.0 + 2 * eps  # round-off: below 4·eps·(1 + |q|)
    q[1, other[1]] = 1.0 + 64 * eps  # a real (if tiny) gain
    planner._values = lambda s: q
    assert planner(states).tolist() == [int(own[0]), int(other[1])]
