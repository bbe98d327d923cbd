"""The continuous mountain car against gymnasium's Continuous_MountainCarEnv
(MountainCarContinuous-v0), step for step, and torchdrcpi.gym's Box actions on it."""

import numpy as np
import pytest
import torch

from tests.gym.box_actions import assert_agent_sends_box_actions, episode_rewards_by_hand
from torchdrcpi import domains
from torchdrcpi.domains import MountainCarContinuous
from torchdrcpi.policies import RandomGridPolicy

gym = pytest.importorskip("gymnasium")
tgym = pytest.importorskip("torchdrcpi.gym")

# gymnasium stores its state in float32 and computes the force term in float32
F32 = 1e-7


def _near_goal(x, v):
    return abs(x - 0.45) < 1e-6 or abs(v) < 1e-6


def test_one_step_matches_gymnasium_on_random_states_and_forces():
    domain = domains.make("mountain_car_continuous")
    env = gym.make("MountainCarContinuous-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(5)
    n = 4000
    x = rng.uniform(-1.2, 0.6, n)
    x[:300] = rng.uniform(-1.2, -1.15, 300)  # near the left wall: the inelastic wall
    v = rng.uniform(-0.07, 0.07, n)
    v[:300] = rng.uniform(-0.07, 0.0, 300)
    # forces inside and beyond gymnasium's clip [-1, 1]
    u = rng.uniform(-1.5, 1.5, n).astype(np.float32).astype(np.float64)
    nxt, rewards, done = domain.transition(torch.tensor(np.stack([x, v], 1)), torch.tensor(u))
    goals = walls = 0
    for i in range(n):
        env.state = np.array([x[i], v[i]])
        _, reward, terminated, truncated, _ = env.step(np.array([u[i]], dtype=np.float32))
        np.testing.assert_allclose(nxt[i].numpy(), env.state, rtol=0, atol=F32)
        assert not truncated
        if not _near_goal(*env.state):
            assert bool(done[i]) == terminated
            np.testing.assert_allclose(float(rewards[i]), reward, rtol=0, atol=1e-6)
        goals += terminated
        walls += env.state[0] == -1.2 and env.state[1] == 0.0
    assert goals > 200 and walls > 50  # the goal and the wall were both exercised


def test_episodes_match_gymnasium_until_the_goal_or_the_limit():
    domain = domains.make("mountain_car_continuous")
    env = gym.make("MountainCarContinuous-v0")
    rng = np.random.default_rng(2)
    ends = {"goal": 0, "limit": 0}
    for episode in range(6):
        obs, _ = env.reset(seed=episode)
        x0 = env.unwrapped.state[0]
        assert -0.6 <= x0 <= -0.4 and env.unwrapped.state[1] == 0.0  # D
        pump = episode % 2 == 0  # half the episodes push with the velocity: they reach the goal
        while True:
            state = torch.tensor(env.unwrapped.state, dtype=torch.float64)[None]
            a = int(obs[1] >= 0) if pump else int(rng.integers(0, 2))
            obs, reward, terminated, truncated, _ = env.step(np.array([[-0.5, 0.5][a]]))
            # each step from gymnasium's own (float32) state
            nxt, r, done = domain.step(state, torch.tensor([a]))
            np.testing.assert_allclose(nxt[0].numpy(), env.unwrapped.state, rtol=0, atol=F32)
            np.testing.assert_allclose(float(r[0]), reward, rtol=0, atol=1e-6)
            assert bool(done[0]) == terminated
            if terminated or truncated:
                break
        ends["goal" if terminated else "limit"] += 1
        assert terminated == pump  # random pushes do not climb the hill within 999 steps
    assert ends == {"goal": 3, "limit": 3}


def test_spaces_levels_and_bad_parameters():
    d = domains.make("mountain_car_continuous")
    assert isinstance(d, MountainCarContinuous)
    assert "mountain_car_continuous" in domains.available()
    assert d.actions.tolist() == [-0.5, 0.5]
    assert d.state_low.tolist() == [-1.2, -0.07] and d.state_high.tolist() == [0.45, 0.07]
    five = domains.make("mountain_car_continuous", levels=5, action_max=1.0)
    assert five.actions.tolist() == [-1.0, -0.5, 0.0, 0.5, 1.0]
    # the penalty is on the force asked for, the push on the clipped one (as gymnasium)
    s = torch.tensor([[-0.5, 0.0]], dtype=torch.float64)
    big, r_big, _ = d.transition(s, torch.tensor([3.0], dtype=torch.float64))
    one, _, _ = d.transition(s, torch.tensor([1.0], dtype=torch.float64))
    assert torch.equal(big, one) and float(r_big[0]) == pytest.approx(-0.9)
    for bad, message in [
        ({"levels": 1}, "levels"),
        ({"action_max": 1.5}, "action_max"),
        ({"goal": 0.7}, "goal"),
        ({"initial_low": -1.3}, "initial_low"),
    ]:
        with pytest.raises(ValueError, match=message):
            domains.make("mountain_car_continuous", **bad)


def test_agent_returns_gymnasiums_box_action_and_evaluate_scores_the_reward():
    domain = domains.make("mountain_car_continuous")
    policy = RandomGridPolicy(domain, seed=1)
    env = gym.make("MountainCarContinuous-v0")
    act = tgym.agent(policy, env)
    assert_agent_sends_box_actions(env, act, policy, [-0.5, 0.5], np.asarray, steps=20, seed=0)
    ev = tgym.evaluate(policy, gym.make("MountainCarContinuous-v0"), episodes=2)
    totals = episode_rewards_by_hand(env, act, 2)
    np.testing.assert_allclose(ev.episode_rewards, totals, rtol=1e-12)


def test_agent_refuses_other_dynamics():
    policy = RandomGridPolicy(domains.make("mountain_car_continuous"), seed=0)
    with pytest.raises(ValueError, match=r"goal_velocity: environment 0\.01"):
        tgym.agent(policy, gym.make("MountainCarContinuous-v0", goal_velocity=0.01))
    with pytest.raises(ValueError, match="simulates 'mountain_car_continuous'"):
        tgym.agent(
            RandomGridPolicy(domains.make("mountain_car"), seed=0),
            gym.make("MountainCarContinuous-v0"),
        )
