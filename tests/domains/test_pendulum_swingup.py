"""The pendulum swing-up domain against gymnasium's PendulumEnv (Pendulum-v1), step for
step, and torchdrcpi.gym's Box actions on it."""

import math

import numpy as np
import pytest
import torch

from tests.gym.box_actions import assert_agent_sends_box_actions, episode_rewards_by_hand
from torchdrcpi import domains
from torchdrcpi.domains import PendulumSwingUp
from torchdrcpi.policies import RandomGridPolicy

gym = pytest.importorskip("gymnasium")
tgym = pytest.importorskip("torchdrcpi.gym")


def _normalize(theta):
    # gymnasium's angle_normalize, written out here as an independent reference
    return ((theta + np.pi) % (2 * np.pi)) - np.pi


def _gym_step(env, state, u):
    env.state = np.array(state, dtype=np.float64)
    _, reward, terminated, truncated, _ = env.step(np.array([u], dtype=np.float64))
    return env.state.copy(), reward, terminated, truncated


def test_one_step_matches_gymnasium_on_random_states_and_torques():
    domain = domains.make("pendulum_swingup")
    env = gym.make("Pendulum-v1").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    n = 3000
    # gymnasium's own angle is unbounded: from several turns either way; speeds at and
    # beyond the clip; torques inside and beyond the clip, and the domain's three levels
    theta = rng.uniform(-4 * np.pi, 4 * np.pi, n)
    theta_dot = rng.uniform(-9.0, 9.0, n)
    u = np.where(rng.random(n) < 0.5, rng.uniform(-3.0, 3.0, n), rng.choice([-2.0, 0.0, 2.0], n))
    states = torch.tensor(np.stack([_normalize(theta), theta_dot], axis=1))
    nxt, rewards, done = domain.transition(states, torch.tensor(u))
    clipped = 0
    for i in range(n):
        s2, r, term, trunc = _gym_step(env, (theta[i], theta_dot[i]), u[i])
        assert abs(float(nxt[i, 0]) - _normalize(s2[0])) < 1e-12 or (
            abs(abs(float(nxt[i, 0])) - np.pi) < 1e-12  # -π and π are one angle
        )
        np.testing.assert_allclose(float(nxt[i, 1]), s2[1], rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(float(rewards[i]), r, rtol=1e-12, atol=1e-12)
        assert not term and not trunc and not bool(done[i])  # it never terminates
        clipped += abs(s2[1]) == 8.0
    assert clipped > 50  # the speed clip was exercised
    assert bool(((nxt[:, 0] >= -math.pi) & (nxt[:, 0] < math.pi)).all())


def test_episodes_match_gymnasium_for_the_whole_200_steps():
    domain = domains.make("pendulum_swingup")
    env = gym.make("Pendulum-v1")
    rng = np.random.default_rng(1)
    for episode in range(10):
        env.reset(seed=episode)
        th, thdot = env.unwrapped.state
        # gymnasium's reset: θ ~ U(-π, π), θ̇ ~ U(-1, 1), the domain's D
        assert abs(th) <= domain.params.initial_theta and abs(thdot) <= 1.0
        state = torch.tensor([[th, thdot]], dtype=torch.float64)
        total, steps = 0.0, 0
        while True:
            a = int(rng.integers(0, 3))
            _, reward, terminated, truncated, _ = env.step(np.array([[-2.0, 0.0, 2.0][a]]))
            state, r, done = domain.step(state, torch.tensor([a]))
            steps += 1
            total += reward
            ref = env.unwrapped.state
            assert abs(float(state[0, 0]) - _normalize(ref[0])) < 1e-9
            assert abs(float(state[0, 1]) - ref[1]) < 1e-9
            np.testing.assert_allclose(float(r[0]), reward, rtol=1e-9, atol=1e-9)
            assert not bool(done[0]) and not terminated
            if truncated:
                break
        assert steps == 200  # Pendulum-v1's limit, never an earlier end


def test_spaces_levels_and_bad_parameters():
    d = domains.make("pendulum_swingup")
    assert isinstance(d, PendulumSwingUp) and "pendulum_swingup" in domains.available()
    assert d.actions.tolist() == [-2.0, 0.0, 2.0]
    assert d.state_low.tolist() == [-math.pi, -8.0] and d.state_high.tolist() == [math.pi, 8.0]
    assert domains.make("pendulum_swingup", levels=5).actions.tolist() == [-2, -1, 0, 1, 2]
    assert domains.make("pendulum_swingup", levels=2, action_max=1.0).actions.tolist() == [-1, 1]
    r_min, r_max = d.reward_range
    assert r_max == 0.0 and r_min == pytest.approx(-(math.pi**2 + 6.4 + 0.004))
    s = d.sample_initial(4000, torch.Generator().manual_seed(0))
    assert s[:, 0].abs().max() <= math.pi and s[:, 1].abs().max() <= 1.0
    assert s[:, 0].abs().max() > 3.0 and s[:, 1].abs().max() > 0.95
    for bad, message in [
        ({"levels": 1}, "levels"),
        ({"action_max": 3.0}, "action_max"),
        ({"initial_theta": 4.0}, "initial_theta"),
        ({"max_speed": 0.0}, "max_speed"),
    ]:
        with pytest.raises(ValueError, match=message):
            domains.make("pendulum_swingup", **bad)


def test_agent_returns_gymnasiums_box_action_and_evaluate_runs_the_episodes():
    domain = domains.make("pendulum_swingup")
    policy = RandomGridPolicy(domain, seed=2)
    env = gym.make("Pendulum-v1")
    act = tgym.agent(policy, env)

    def state_of(obs):  # the state the agent reads from the observation is gymnasium's
        s = tgym.observation_to_state(env, domain, obs)
        ref = env.unwrapped.state
        assert abs(s[0] - _normalize(ref[0])) < 1e-6 and abs(s[1] - ref[1]) < 1e-5
        return s

    assert_agent_sends_box_actions(env, act, policy, [-2.0, 0.0, 2.0], state_of, steps=30, seed=4)
    ev = tgym.evaluate(policy, gym.make("Pendulum-v1"), episodes=3)
    assert ev.steps == 600 and ev.success_rate == 1.0
    totals = episode_rewards_by_hand(env, act, 3)  # the same episodes: reset seeds 0, 1, 2
    np.testing.assert_allclose(ev.episode_rewards, totals, rtol=1e-12)


def test_agent_refuses_a_pendulum_with_other_dynamics():
    policy = RandomGridPolicy(domains.make("pendulum_swingup"), seed=0)
    with pytest.raises(ValueError, match=r"g: environment 9\.81"):
        tgym.agent(policy, gym.make("Pendulum-v1", g=9.81))
    with pytest.raises(ValueError, match="simulates 'pendulum_swingup'"):
        tgym.agent(RandomGridPolicy(domains.make("cartpole"), seed=0), gym.make("Pendulum-v1"))


@pytest.mark.slow  # about a minute: two 100-episode evaluations, one policy call a step
def test_fit_by_id_and_the_command_line_judge_it_in_gymnasium(tmp_path, capsys):
    import re

    import torchdrcpi
    from torchdrcpi.cli import main

    tiny = {
        "attempts": 1,
        "max_iterations": 1,
        "n_rollouts": 2,
        "horizon": 20,
        "n_uniform": 30,
        "evaluation_episodes": 5,
    }
    path = tmp_path / "pendulum.pt"
    sets = [x for k, v in tiny.items() for x in ("--set", f"{k}={v}")]
    argv = ["fit", "Pendulum-v1", "--quiet", "--gym-evaluate", "--save", str(path), *sets]
    assert main(argv) == 0
    found = re.search(
        r"in gymnasium's Pendulum-v1: mean reward (\S+) ± \S+ over 100 episodes "
        r"\(reset seeds 0-99\), success 100%; reward threshold -160: (solved|not solved)",
        capsys.readouterr().out,
    )
    assert found
    policy = torchdrcpi.load_policy(path)
    assert isinstance(policy.domain, PendulumSwingUp)
    ev = tgym.evaluate(policy, gym.make("Pendulum-v1"), episodes=100, batch=50)
    assert float(found.group(1)) == pytest.approx(ev.mean_reward, abs=0.05)
    assert found.group(2) == ("solved" if ev.mean_reward >= -160 else "not solved")
