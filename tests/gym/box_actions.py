"""Checks shared by the tests of gymnasium ids with Box actions (``Pendulum-v1``,
``MountainCarContinuous-v0``): what the agent hands gymnasium, and episodes played by hand
as the reference for ``torchdrcpi.gym.evaluate``."""

from __future__ import annotations

import numpy as np
import torch


def assert_agent_sends_box_actions(env, act, policy, forces, state_of, *, steps, seed):
    """Play ``steps`` steps from reset seed ``seed``: every action ``act`` returns is a
    float32 array of shape (1,) inside the Box, equal to the force of the policy's action
    at the state ``state_of(obs)``."""
    obs, _ = env.reset(seed=seed)
    for _ in range(steps):
        state = state_of(obs)
        a = act(obs)
        assert isinstance(a, np.ndarray) and a.dtype == np.float32 and a.shape == (1,)
        assert env.action_space.contains(a)
        index = int(policy(torch.as_tensor(state, dtype=torch.float64)[None])[0])
        assert float(a[0]) == np.float32(forces[index])
        obs, *_ = env.step(a)


def episode_rewards_by_hand(env, act, episodes):
    """Each episode's summed reward, one ``env.step`` at a time, from reset seeds
    ``0 .. episodes - 1``."""
    totals = []
    for k in range(episodes):
        obs, _ = env.reset(seed=k)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += r
            done = term or trunc
        totals.append(total)
    return totals
