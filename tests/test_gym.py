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
        obs, reward, terminated, truncated, _ = env.step(a)
        # the domain's noise-free step from the same state gives the env's next state
        state, _, done = domain.step(state, torch.tensor([a]))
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
        (lambda: gym.make("CartPole-v1"), "matches no torchdrcpi domain"),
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
    with pytest.raises(ValueError, match="force: environment 0.002, domain 0.001"):
        tgym.agent(policy, env)
    with pytest.raises(ValueError, match="matches no torchdrcpi domain"):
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
    ev = tgym.evaluate(policy, env, episodes=5, seed=0)
    assert isinstance(ev, torchdrcpi.Evaluation)
    assert ev.episodes == 5 and ev.success_rate == 1.0
    # the same episodes by hand
    lengths = []
    obs, _ = env.reset(seed=0)
    for k in range(5):
        if k:
            obs, _ = env.reset()
        n = 0
        while True:
            obs, _, term, trunc, _ = env.step(int(obs[1] >= 0) * 2)
            n += 1
            if term or trunc:
                break
        lengths.append(n)
    assert ev.steps == sum(lengths)
    assert ev.mean_steps == pytest.approx(np.mean(lengths))
    expected = [-(1 - 0.99**n) / (1 - 0.99) for n in lengths]
    assert ev.mean_return == pytest.approx(np.mean(expected))
    # a time limit shorter than the episodes: nothing succeeds
    short = tgym.evaluate(policy, env, episodes=2, seed=0, max_steps=10)
    assert short.success_rate == 0.0 and short.steps == 20
    with pytest.raises(ValueError, match="episodes"):
        tgym.evaluate(policy, env, episodes=0)


def test_policy_act_maps_one_numpy_state():
    domain = domains.make("acrobot")
    policy = RandomGridPolicy(domain, seed=2)
    s = np.array([0.1, -0.2, math.pi / 2, 1.0])
    assert policy.act(s) == int(policy(torch.tensor(s)[None])[0])
    with pytest.raises(ValueError, match="4 values"):
        policy.act([0.0, 0.0])
    with pytest.raises(ValueError, match="NaN"):
        policy.act([0.0, float("nan"), 0.0, 0.0])
