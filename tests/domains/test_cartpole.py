"""The cart-pole domain against gymnasium's CartPoleEnv, step for step."""

import math

import numpy as np
import pytest
import torch

from torchdrcpi import domains
from torchdrcpi.domains import CartPole
from torchdrcpi.evaluation import evaluate_many
from torchdrcpi.policies import RandomGridPolicy

gym = pytest.importorskip("gymnasium")

# states inside and around the failure box, velocities beyond the probe box
SPREAD = np.array([2.7, 4.0, 0.26, 4.0])


def _gym_step(env, state, action):
    env.state = np.array(state, dtype=np.float64)
    env.steps_beyond_terminated = None
    _, reward, terminated, _truncated, _ = env.step(int(action))
    return env.state.copy(), reward, terminated


@pytest.mark.parametrize("kinematics", ["euler", "semi-implicit"])
def test_one_step_matches_gymnasium_on_random_states_and_actions(kinematics):
    domain = domains.make("cartpole", kinematics=kinematics)
    env = gym.make("CartPole-v1").unwrapped
    env.reset(seed=0)
    env.kinematics_integrator = "euler" if kinematics == "euler" else "semi-implicit euler"
    rng = np.random.default_rng(7)
    states = rng.uniform(-1.0, 1.0, (3000, 4)) * SPREAD
    actions = rng.integers(0, 2, 3000)
    nxt, rewards, done = domain.step(torch.tensor(states), torch.tensor(actions))
    ends = 0
    for i in range(len(states)):
        s2, r, term = _gym_step(env, states[i], actions[i])
        np.testing.assert_allclose(nxt[i].numpy(), s2, rtol=1e-13, atol=1e-15)
        assert float(rewards[i]) == r == 1.0
        assert bool(done[i]) == term
        ends += term
    assert 300 < ends < 2700  # both outcomes well represented


def test_episodes_match_gymnasium_until_the_pole_falls():
    domain = domains.make("cartpole")
    env = gym.make("CartPole-v1")
    rng = np.random.default_rng(1)
    for episode in range(20):
        obs, _ = env.reset(seed=episode)
        state = torch.tensor(env.unwrapped.state, dtype=torch.float64)[None]
        # gymnasium's reset draws from D: U[-0.05, 0.05]^4
        assert bool((state.abs() <= domain.params.initial_range).all())
        for t in range(600):
            a = int(rng.integers(0, 2)) if t % 3 else int(obs[2] > 0)  # sometimes balance
            obs, reward, terminated, truncated, _ = env.step(a)
            state, r, done = domain.step(state, torch.tensor([a]))
            np.testing.assert_allclose(state[0].numpy(), env.unwrapped.state, rtol=1e-12)
            assert float(r[0]) == reward
            assert bool(done[0]) == terminated
            if terminated or truncated:
                break
        assert terminated  # random pushes drop the pole well before 500 steps


def test_spaces_boxes_and_defaults():
    d = domains.make("cartpole")
    assert isinstance(d, CartPole) and "cartpole" in domains.available()
    assert d.n_actions == 2 and d.actions.tolist() == [-10.0, 10.0]
    assert d.termination_is_success is False and d.noise_std == 0.0
    p = d.params
    assert (p.masscart, p.masspole, p.length, p.tau, p.x_max) == (1.0, 0.1, 0.5, 0.02, 2.4)
    assert p.theta_max == pytest.approx(12 * math.pi / 180)
    assert d.state_low.tolist() == [-2.4, -p.x_dot_max, -p.theta_max, -p.theta_dot_max]
    s = d.sample_initial(1000, torch.Generator().manual_seed(0))
    assert float(s.abs().max()) <= 0.05


@pytest.mark.parametrize(
    "override, message",
    [
        ({"kinematics": "rk4"}, "kinematics must be one of"),
        ({"initial_range": 0.3}, "initial_range"),
        ({"theta_dot_max": 0.0}, "theta_dot_max must be > 0"),
        ({"noise_std": -1.0}, "noise_std"),
        ({"force": float("nan")}, "finite"),
    ],
)
def test_bad_parameters_are_refused(override, message):
    with pytest.raises(ValueError, match=message):
        domains.make("cartpole", **override)


def test_noise_perturbs_the_push():
    d = domains.make("cartpole", noise_std=1.0)
    s = torch.zeros(2, 4, dtype=torch.float64)
    a = torch.tensor([1, 1])
    g = torch.Generator().manual_seed(0)
    nxt, _, _ = d.step(s, a, g)
    assert float(nxt[0, 3]) != float(nxt[1, 3])  # different noise per row


def test_early_stop_bounds_hold_when_every_reward_is_one():
    """Regression: with reward_range (1, 1) the engine assumed an alive episode keeps
    earning 1 to the end, although a fall ends its rewards: the "sure" bounds excluded the
    true result and the batched acceptance raised an internal error."""
    domain = domains.make("cartpole", noise_std=1.0)
    policies = [RandomGridPolicy(domain, seed=s) for s in range(3)]
    seen = []

    def record(bounds):
        seen.append(bounds)
        return []

    gen = torch.Generator().manual_seed(0)
    out = evaluate_many(domain, policies, 20, 200, [gen] * 3, stop_when=record)
    assert seen
    for j, ev in enumerate(out):
        for bounds in seen:
            b = bounds[j]
            assert b.return_low - 1e-9 <= ev.mean_return <= b.return_high + 1e-9
