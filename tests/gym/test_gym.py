"""torchdrcpi.gym against gymnasium's own environments, including the refusal cases."""

import math

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.policies import RandomGridPolicy

gym = pytest.importorskip("gymnasium")
tgym = pytest.importorskip("torchdrcpi.gym")


def _acrobot_env(dt=0.05, book_or_nips="nips", **kw):
    env = gym.make("Acrobot-v1", **kw)
    env.unwrapped.dt = dt
    env.unwrapped.book_or_nips = book_or_nips
    return env


def test_mountain_car_agent_follows_the_policy_and_the_env_matches_the_domain():
    domain = domains.make("mountain_car", noise_std=0.0)
    policy = RandomGridPolicy(domain, seed=3)
    env = gym.make("MountainCar-v0")
    act = tgym.agent(policy, env)
    obs, _ = env.reset(seed=0)
    state = torch.tensor(obs, dtype=torch.float64)[None]
    for _ in range(50):
        a = act(obs)
        assert a == int(policy(torch.tensor(obs, dtype=torch.float64)[None])[0])
        obs, _reward, terminated, truncated, _ = env.step(a)
        # the domain's noise-free step from the same state gives the env's next state
        state, _, _done = domain.step(state, torch.tensor([a]))
        np.testing.assert_allclose(state[0].numpy(), obs, atol=1e-6)
        if terminated or truncated:
            break


def test_acrobot_observation_maps_to_domain_state_and_dynamics_agree():
    domain = domains.make("acrobot", noise_std=0.0)
    env = _acrobot_env()
    obs, _ = env.reset(seed=1)
    internal = env.unwrapped.state.copy()  # (θ1, θ2, θ̇1, θ̇2)
    s = tgym.observation_to_state(env, domain, obs)
    np.testing.assert_allclose(s, internal[[0, 2, 1, 3]], atol=1e-6)
    policy = RandomGridPolicy(domain, seed=0)
    act = tgym.agent(policy, env)
    state = torch.tensor(internal[[0, 2, 1, 3]], dtype=torch.float64)[None]
    for _ in range(40):
        a = act(obs)
        obs, _, terminated, _, _ = env.step(a)
        state, _, _ = domain.step(state, torch.tensor([a]))
        np.testing.assert_allclose(state[0].numpy(), env.unwrapped.state[[0, 2, 1, 3]], atol=1e-8)
        if terminated:
            break


def test_book_variant_matches_book_env():
    domain = domains.make("acrobot", variant="book")
    tgym.agent(RandomGridPolicy(domain, seed=0), _acrobot_env(book_or_nips="book"))


@pytest.mark.parametrize(
    "make_env, message",
    [
        (lambda: gym.make("Acrobot-v1"), "dt: environment 0.2, domain 0.05"),
        (lambda: _acrobot_env(book_or_nips="book"), "book_or_nips"),
        (lambda: _acrobot_env(dt=0.1), "dt: environment 0.1"),
        (lambda: gym.make("CartPole-v1"), "simulates 'cartpole'"),
        (lambda: gym.make("Pendulum-v1"), "simulates 'pendulum_swingup'"),
        (lambda: gym.make("FrozenLake-v1"), "matches no torchdrcpi domain"),
        (lambda: gym.make("MountainCar-v0"), "simulates 'mountain_car'"),
    ],
)
def test_acrobot_policy_refuses_other_envs(make_env, message):
    policy = RandomGridPolicy(domains.make("acrobot"), seed=0)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tgym.agent(policy, make_env())


def test_mountain_car_policy_refuses_changed_dynamics_and_other_envs():
    policy = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    env = gym.make("MountainCar-v0")
    env.unwrapped.force = 0.002
    with pytest.raises(ValueError, match=r"force: environment 0.002, domain 0.001"):
        tgym.agent(policy, env)
    with pytest.raises(ValueError, match="simulates 'mountain_car_continuous'"):
        tgym.agent(policy, gym.make("MountainCarContinuous-v0"))
    with pytest.raises(ValueError, match="policy's domain is 'mountain_car'"):
        tgym.agent(policy, _acrobot_env())
    other = RandomGridPolicy(domains.make("mountain_car", goal=0.45), seed=0)
    with pytest.raises(ValueError, match="goal_position"):
        tgym.agent(other, gym.make("MountainCar-v0"))
    with pytest.raises(TypeError, match="carry its domain"):
        tgym.agent(lambda s: s[:, 0].long(), gym.make("MountainCar-v0"))


def test_evaluate_counts_episodes_and_agrees_with_a_hand_loop():
    domain = domains.make("mountain_car")

    class Energy(RandomGridPolicy):
        """Push in the direction of the velocity: reaches the goal from every start."""

        def __init__(self):
            self.domain = domain

        def __call__(self, states):
            return torch.where(states[:, 1] >= 0, 2, 0)

    policy = Energy()
    env = gym.make("MountainCar-v0", max_episode_steps=500)
    ev = tgym.evaluate(policy, env, episodes=5, seed=3)
    assert isinstance(ev, torchdrcpi.Evaluation) and isinstance(ev, tgym.GymEvaluation)
    assert ev.episodes == 5 and ev.success_rate == 1.0
    # the same episodes by hand: episode k resets with seed 3 + k
    lengths, rewards = [], []
    for k in range(5):
        obs, _ = env.reset(seed=3 + k)
        n, total = 0, 0.0
        while True:
            obs, reward, term, trunc, _ = env.step(int(obs[1] >= 0) * 2)
            n, total = n + 1, total + reward
            if term or trunc:
                break
        lengths.append(n)
        rewards.append(total)
    assert ev.steps == sum(lengths)
    assert ev.mean_steps == pytest.approx(np.mean(lengths))
    # gymnasium's yardstick: the undiscounted episode reward, as evaluate_policy reports it
    assert ev.episode_rewards == tuple(rewards)
    assert ev.mean_reward == pytest.approx(np.mean(rewards))
    assert ev.std_reward == pytest.approx(np.std(rewards))
    assert ev.mean_reward == pytest.approx(-np.mean(lengths))  # −1 per step
    # the discounted figure under its own name
    expected = [-(1 - 0.99**n) / (1 - 0.99) for n in lengths]
    assert ev.mean_return == pytest.approx(np.mean(expected))
    # a time limit shorter than the episodes: nothing succeeds
    short = tgym.evaluate(policy, env, episodes=2, seed=0, max_steps=10)
    assert short.success_rate == 0.0 and short.steps == 20 and short.mean_reward == -10.0
    with pytest.raises(ValueError, match="episodes"):
        tgym.evaluate(policy, env, episodes=0)


def test_evaluate_in_batches_runs_the_same_episodes():
    # episodes of different lengths side by side, some cut by max_steps, a last group
    # smaller than the others; the caller's env is one of the copies
    class Pump(RandomGridPolicy):
        """Push with the velocity: reaches the goal, at different times from different starts."""

        def __init__(self):
            self.domain = domains.make("mountain_car")

        def __call__(self, states):
            return torch.where(states[:, 1] >= 0, 2, 0)

    policy, env = Pump(), gym.make("MountainCar-v0")
    one = tgym.evaluate(policy, env, episodes=7, seed=5, max_steps=121)
    cut = [r == -121.0 for r in one.episode_rewards]
    assert any(cut) and not all(cut) and len(set(one.episode_rewards)) >= 3
    for batch in (3, 7, 50):
        assert tgym.evaluate(policy, env, episodes=7, seed=5, max_steps=121, batch=batch) == one
    cart = RandomGridPolicy(domains.make("cartpole"), seed=1)
    env = gym.make("CartPole-v1")
    assert tgym.evaluate(cart, env, episodes=6, batch=4) == tgym.evaluate(cart, env, episodes=6)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="batch must be an integer >= 1"):
            tgym.evaluate(cart, env, episodes=2, batch=bad)
    # wrappers that record episodes would miss those run in the copies
    recorded = gym.wrappers.RecordEpisodeStatistics(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="RecordEpisodeStatistics wrapper would not see them"):
        tgym.evaluate(cart, recorded, episodes=6, batch=3)
    tgym.evaluate(cart, recorded, episodes=6)
    assert len(recorded.return_queue) == 6


def test_cartpole_episode_reward_equals_a_hand_loop_and_success_is_surviving():
    domain = domains.make("cartpole")
    policy = RandomGridPolicy(domain, seed=5)
    env = gym.make("CartPole-v1")
    ev = tgym.evaluate(policy, env, episodes=4, seed=10)
    totals = []
    for k in range(4):
        obs, _ = env.reset(seed=10 + k)
        total, done = 0.0, False
        while not done:
            a = int(policy(torch.tensor(obs, dtype=torch.float64)[None])[0])
            obs, reward, term, trunc, _ = env.step(a)
            total += reward
            done = term or trunc
        totals.append(total)
    assert ev.episode_rewards == tuple(totals)
    assert ev.success_rate == float(np.mean([t == 500 for t in totals]))

    class Balance(RandomGridPolicy):
        """Push towards the pole's lean and its velocity: balances 500 steps from D."""

        def __init__(self):
            self.domain = domain

        def __call__(self, states):
            return (states[:, 2] + 0.3 * states[:, 3] + 0.01 * states[:, 1] > 0).long()

    good = tgym.evaluate(Balance(), env, episodes=3)
    assert good.mean_reward == 500.0 and good.success_rate == 1.0


@pytest.mark.parametrize("seed", [1.5, True, -1, "3", None])
def test_evaluate_refuses_a_seed_that_is_not_a_non_negative_integer(seed):
    policy = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    with pytest.raises(ValueError, match="seed must be a non-negative integer"):
        tgym.evaluate(policy, gym.make("MountainCar-v0"), episodes=1, seed=seed)


def test_evaluate_accepts_numpy_integers_and_refuses_bad_max_steps():
    policy = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    env = gym.make("MountainCar-v0")
    a = tgym.evaluate(policy, env, episodes=np.int64(2), seed=np.int64(4), max_steps=5)
    b = tgym.evaluate(policy, env, episodes=2, seed=4, max_steps=5)
    assert a == b
    for bad in (1.5, 0, True):
        with pytest.raises(ValueError, match="max_steps"):
            tgym.evaluate(policy, env, episodes=1, max_steps=bad)


def test_evaluate_needs_a_time_limit():
    policy = RandomGridPolicy(domains.make("cartpole"), seed=0)
    with pytest.raises(ValueError, match="no time limit"):
        tgym.evaluate(policy, gym.make("CartPole-v1").unwrapped, episodes=1)
    ev = tgym.evaluate(policy, gym.make("CartPole-v1").unwrapped, episodes=1, max_steps=7)
    assert ev.steps <= 7


@pytest.mark.parametrize(
    "wrap",
    [
        lambda e: gym.wrappers.NormalizeObservation(e),
        lambda e: gym.wrappers.TransformObservation(e, lambda o: 2 * o, e.observation_space),
        lambda e: gym.wrappers.DtypeObservation(e, np.float16),
        lambda e: gym.wrappers.TransformAction(e, lambda a: 1 - a, e.action_space),
        lambda e: gym.wrappers.StickyAction(e, 0.5),
        lambda e: gym.wrappers.FrameStackObservation(e, 2),
        lambda e: gym.wrappers.TimeLimit(gym.wrappers.NormalizeObservation(e), 100),
    ],
)
def test_wrappers_that_change_observations_or_actions_are_refused(wrap):
    policy = RandomGridPolicy(domains.make("cartpole"), seed=0)
    env = wrap(gym.make("CartPole-v1"))
    with pytest.raises(ValueError, match="may change its observations or actions"):
        tgym.agent(policy, env)


def test_rescaled_observations_are_refused():
    policy = RandomGridPolicy(domains.make("mountain_car"), seed=0)
    env = gym.wrappers.RescaleObservation(gym.make("MountainCar-v0"), -1.0, 1.0)
    with pytest.raises(ValueError, match="wrapped in RescaleObservation"):
        tgym.agent(policy, env)


def test_bookkeeping_wrappers_are_accepted():
    policy = RandomGridPolicy(domains.make("cartpole"), seed=0)
    env = gym.wrappers.RecordEpisodeStatistics(gym.make("CartPole-v1"))
    env = gym.wrappers.TimeLimit(env, 50)
    ev = tgym.evaluate(policy, env, episodes=2)
    assert ev.steps <= 100
    env = gym.wrappers.TransformReward(gym.make("CartPole-v1"), lambda r: 2 * r)
    ev = tgym.evaluate(policy, env, episodes=1)  # rewards are reported as the env pays them
    assert ev.mean_reward == 2 * ev.mean_steps


@pytest.mark.parametrize(
    "observation, error, message",
    [
        (np.zeros(4, dtype=complex) + 1j, TypeError, "real numbers"),
        (np.zeros(4, dtype=bool), TypeError, "real numbers"),
        (np.array(["a", "b", "c", "d"]), TypeError, "real numbers"),
        (np.zeros(3), ValueError, "4 values"),
    ],
)
def test_agent_refuses_observations_that_are_not_a_state(observation, error, message):
    act = tgym.agent(RandomGridPolicy(domains.make("cartpole"), seed=0), gym.make("CartPole-v1"))
    with pytest.raises(error, match=message):
        act(observation)


def test_library_evaluate_takes_a_seed_like_gym_evaluate():
    domain = domains.make("pendulum")  # noisy falls: returns differ between seeds
    policy = RandomGridPolicy(domain, seed=1)
    by_seed = torchdrcpi.evaluate(domain, policy, 5, 50, seed=7)
    by_generator = torchdrcpi.evaluate(domain, policy, 5, 50, torch.Generator().manual_seed(7))
    assert by_seed == by_generator
    assert torchdrcpi.evaluate(domain, policy, 5, 50, seed=8) != by_seed
    with pytest.raises(ValueError, match="not both"):
        torchdrcpi.evaluate(domain, policy, 5, 50, torch.Generator(), seed=7)
    for bad in (1.5, True, -2, "7"):
        with pytest.raises(ValueError, match="seed must be a non-negative integer"):
            torchdrcpi.evaluate(domain, policy, 5, 50, seed=bad)


def test_policy_act_maps_one_numpy_state():
    domain = domains.make("acrobot")
    policy = RandomGridPolicy(domain, seed=2)
    s = np.array([0.1, -0.2, math.pi / 2, 1.0])
    assert policy.act(s) == int(policy(torch.tensor(s)[None])[0])
    with pytest.raises(ValueError, match="4 values"):
        policy.act([0.0, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        policy.act([0.0, float("nan"), 0.0, 0.0])
