"""The single-observation decision path of torchdrcpi.gym.agent (NumPy, no torch per call)
against the policies' own batched torch path, and evaluate's result as SB3 users read it.

The reference is the policy called on a torch batch (``policy(states)``, the path every
rollout takes) and its ``decision_function``: the NumPy path must take the same action
wherever the top two decision values are further apart than float64 rounding, including
states bisected onto the decision boundaries, and break exact ties as torch's argmax does.
"""

import math
import time

import numpy as np
import pytest
import torch

from torchdrcpi import domains
from torchdrcpi.domains import gym_ids
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy
from torchdrcpi.policies.batch import kernel_key
from torchdrcpi.svm import OneVsRestSVC

gym = pytest.importorskip("gymnasium")
tgym = pytest.importorskip("torchdrcpi.gym")


@pytest.fixture(autouse=True)
def _one_thread():
    # the reference computations are many small torch batches: on a busy machine torch's
    # thread pool makes each of them 10-50x slower
    from torchdrcpi.threads import thread_policy

    with thread_policy("cpu"):
        yield


KERNELS = {
    "rbf": {"kernel": "rbf", "gamma": 1.0},
    "rbf-narrow": {"kernel": "rbf", "gamma": 10.0},
    "poly": {"kernel": "poly", "degree": 3},
    "poly-2": {"kernel": "poly", "degree": 2},
}


def _policy(domain, kernel: dict, n: int, seed: int, dtype=torch.float64) -> SVMPolicy:
    """An SVM policy fitted on ``n`` scaled states per action, labelled by a wavy rule."""
    g = torch.Generator().manual_seed(seed)
    d, A = domain.state_dim, domain.n_actions
    X = torch.rand(n, d, generator=g, dtype=torch.float64) * 2 - 1
    w = torch.randn(A, d, generator=g, dtype=torch.float64)
    label = (torch.sin(2.0 * X @ w.T) + 0.3 * X[:, :1]).argmax(1)
    clf = OneVsRestSVC(C=10.0, dtype=dtype, **kernel)
    clf.fit([(X, torch.where(label == a, 1.0, -1.0)) for a in range(A)])
    return SVMPolicy(domain, clf)


def _boundary_states(policy, n_pairs: int, seed: int) -> torch.Tensor:
    """States bisected to float64 resolution between pairs of states with different actions."""
    dom = policy.domain
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(4 * n_pairs, dom.state_dim, generator=g, dtype=torch.float64)
    states = dom.state_low + u * (dom.state_high - dom.state_low)
    acts = policy(states)
    lo, hi = states[: 2 * n_pairs], states[2 * n_pairs :]
    keep = acts[: 2 * n_pairs] != acts[2 * n_pairs :]
    lo, hi = lo[keep][:n_pairs], hi[keep][:n_pairs]
    a_lo = policy(lo)
    for _ in range(60):  # well past float64's 52 bits: lo and hi end one ulp apart
        mid = 0.5 * (lo + hi)
        same = (policy(mid) == a_lo)[:, None]
        lo, hi = torch.where(same, mid, lo), torch.where(same, hi, mid)
    return torch.cat([lo, hi])


def _random_states(domain, n: int, seed: int) -> torch.Tensor:
    """States over the box and 20% beyond it on every side."""
    g = torch.Generator().manual_seed(seed)
    u = torch.rand(n, domain.state_dim, generator=g, dtype=torch.float64) * 1.4 - 0.2
    return domain.state_low + u * (domain.state_high - domain.state_low)


def _check_agrees(policy, states: torch.Tensor, rel_tie: float = 1e-12) -> int:
    """NumPy batch, NumPy one-by-one and torch take the same action wherever the top two
    decision values differ by more than rounding (the two computations' values differ by
    up to ~3e-13 for a cubic kernel: ``rel_tie`` 1e-12 of the values' size); return the
    number of states closer than that to a tie. On those, torch's own batch of one state
    and batch of many disagree as often as the NumPy path does with either."""
    actor = policy._numpy_actor()
    assert actor is not None
    expected = policy(states).numpy()
    values = policy.decision_function(states).numpy()
    x = states.numpy()
    batch = actor(x)
    ones = np.array([actor.one(s) for s in x])
    np.testing.assert_allclose(actor.values(x), values, rtol=1e-12, atol=1e-12)
    top2 = np.sort(values, axis=1)[:, -2:]
    gap = top2[:, 1] - top2[:, 0]
    decided = gap > rel_tie * (1.0 + np.abs(values).max(1))
    assert decided.mean() > 0.5  # the comparison is not vacuous
    np.testing.assert_array_equal(batch[decided], expected[decided])
    np.testing.assert_array_equal(ones[decided], expected[decided])
    # within rounding of a tie, either action is one of the two best
    best_two = np.argsort(values, axis=1)[:, -2:]
    for got in (batch, ones):
        assert all(got[i] in best_two[i] for i in np.flatnonzero(~decided))
    return int((~decided).sum())


@pytest.mark.parametrize("kernel", sorted(KERNELS))
@pytest.mark.parametrize("gym_id", gym_ids.ids())
def test_numpy_path_takes_the_batched_policys_actions(gym_id, kernel):
    task = gym_ids.get(gym_id)
    domain = domains.make(task.domain, **dict(task.domain_params))
    for n, seed in ((200, 0), (25, 1)):  # many support vectors, and few
        policy = _policy(domain, KERNELS[kernel], n, seed)
        boundary = _boundary_states(policy, 300, seed)
        states = torch.cat([_random_states(domain, 2000, seed), boundary])
        near_ties = _check_agrees(policy, states)
        assert near_ties >= len(boundary) // 4  # the bisection reached the boundaries


def test_both_polynomial_forms_are_covered():
    # the feature map (many support vectors) and the kernel expansion (few) of the tests above
    domain = domains.make("mountain_car")
    forms = {kernel_key(_policy(domain, KERNELS["poly"], n, s))[1] for n, s in ((200, 0), (25, 1))}
    assert forms == {True, False}


def test_exact_ties_go_to_the_first_action_as_torch_argmax():
    # actions 0 and 2 with no kernel terms and one intercept: an exact tie at every state
    # (torch's product may round two copied columns differently, zero columns it cannot)
    domain = domains.make("acrobot")
    for kernel in ("rbf", "poly"):
        policy = _policy(domain, KERNELS[kernel], 200, 3)
        clf = policy.classifier
        clf.coef_matrix_[:, [0, 2]] = 0.0
        clf.intercept_[[0, 2]] = clf.intercept_[1] + 0.05
        policy._kernel_actor = None
        states = _random_states(domain, 2000, 4)
        expected = policy(states).numpy()
        actor = policy._numpy_actor()
        x = states.numpy()
        assert (expected != 2).all() and (expected == 0).any() and (expected == 1).any()
        np.testing.assert_array_equal(actor(x), expected)
        np.testing.assert_array_equal([actor.one(s) for s in x], expected)


def test_a_float32_policy_decides_in_float32():
    domain = domains.make("mountain_car", dtype=torch.float32)
    policy = _policy(domain, KERNELS["rbf"], 200, 5, dtype=torch.float32)
    states = _random_states(domain, 3000, 6).float()
    actor = policy._numpy_actor()
    values = policy.decision_function(states).numpy()
    top2 = np.sort(values, axis=1)[:, -2:]
    decided = top2[:, 1] - top2[:, 0] > 1e-4
    assert decided.mean() > 0.9
    got = actor(states.double().numpy())
    np.testing.assert_array_equal(got[decided], policy(states).numpy()[decided])


def test_grid_policy_numpy_path_is_the_torch_path_on_cell_edges():
    domain = domains.make("cartpole")
    policy = RandomGridPolicy(domain, seed=7, resolution=10)
    g = torch.Generator().manual_seed(8)
    edges = torch.randint(-2, 13, (3000, 4), generator=g).double() / 10 * 2 - 1  # z on edges
    states = torch.cat([domain.unscale(edges), _random_states(domain, 3000, 9)])
    actor = policy._numpy_actor()
    expected = policy(states).numpy()
    np.testing.assert_array_equal(actor(states.numpy()), expected)
    np.testing.assert_array_equal([actor.one(s) for s in states.numpy()], expected)


def test_a_subclass_with_its_own_call_acts_through_torch():
    domain = domains.make("cartpole")

    class Left(RandomGridPolicy):
        def __init__(self):
            self.domain = domain

        def __call__(self, states):
            return torch.zeros(states.shape[0], dtype=torch.long)

    assert Left()._numpy_actor() is None
    env = gym.make("CartPole-v1")
    obs, _ = env.reset(seed=0)
    assert tgym.agent(Left(), env)(obs) == 0


@pytest.mark.parametrize("gym_id", gym_ids.ids())
def test_agent_acts_as_the_policy_on_the_environments_observations(gym_id):
    task = gym_ids.get(gym_id)
    domain = domains.make(task.domain, **dict(task.domain_params))
    policy = _policy(domain, KERNELS["rbf"], 200, 11)
    env = gym.make(gym_id)
    act = tgym.agent(policy, env)
    obs, _ = env.reset(seed=0)
    for step in range(300):
        a = act(obs)
        state = torch.as_tensor(act.to_state(obs))[None]
        values = policy.decision_function(state)[0].sort().values
        if values[-1] - values[-2] > 1e-9:
            assert act.index(obs) == int(policy(state)[0])
            # the environment's own form: the index (Discrete) or the level (Box)
            np.testing.assert_array_equal(a, act.to_action(int(policy(state)[0])))
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            obs, _ = env.reset(seed=step)
    with pytest.raises(ValueError, match="NaN"):
        act(np.full(env.observation_space.shape, np.nan))


def test_one_decision_costs_about_an_environment_step():
    # CartPole-v1: the torch path cost ~12x env.step per call (benchmarks/agent_speed.py);
    # the bound leaves room for a loaded machine, interleaved so that load hits both
    domain = domains.make("cartpole", noise_std=1.0)
    policy = _policy(domain, KERNELS["rbf"], 60, 12)
    env = gym.make("CartPole-v1")
    act = tgym.agent(policy, env)
    obs, _ = env.reset(seed=0)
    ratios = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(200):
            act(obs)
        t1 = time.perf_counter()
        for _ in range(200):
            _, _, terminated, truncated, _ = env.step(0)
            if terminated or truncated:
                env.reset(seed=0)
        t2 = time.perf_counter()
        ratios.append((t1 - t0) / (t2 - t1))
    assert sorted(ratios)[2] < 4.0


def test_evaluate_runs_a_torch_policy_on_one_thread():
    # batch > 1 was slower than one at a time: the states of a few episodes in torch's
    # thread pool; evaluate now holds torch to one thread while it runs
    domain = domains.make("cartpole")
    seen = []

    class Recording(RandomGridPolicy):
        def __init__(self):
            super().__init__(domain, seed=0)

        def __call__(self, states):
            seen.append(torch.get_num_threads())
            return super().__call__(states)

    env = gym.make("CartPole-v1")
    plain = tgym.evaluate(RandomGridPolicy(domain, seed=0), env, episodes=4)
    before = torch.get_num_threads()
    torch.set_num_threads(2)  # a caller's pool of threads (the fixture's 1 would hide it)
    try:
        assert tgym.evaluate(Recording(), env, episodes=4, batch=4) == plain
        assert set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def test_evaluation_unpacks_as_mean_and_std_and_prints_in_one_line():
    domain = domains.make("cartpole")
    env = gym.make("CartPole-v1")
    ev = tgym.evaluate(RandomGridPolicy(domain, seed=2), env, episodes=100)
    mean, std = ev
    rewards = np.array(ev.episode_rewards)
    assert len(rewards) == 100 and len(set(rewards)) > 1
    assert mean == pytest.approx(rewards.mean()) and std == pytest.approx(rewards.std())
    text = repr(ev)
    assert "\n" not in text and len(text) < 140 and str(ev) == text
    assert "CartPole-v1" in text and "100 episodes" in text
    assert f"{mean:.6g}" in text and f"{std:.6g}" in text
    assert "noise_free" not in text and str(rewards[0]) not in text.split("episodes")[1]
    assert ev.env_id == "CartPole-v1" and math.isfinite(ev.mean_return)
