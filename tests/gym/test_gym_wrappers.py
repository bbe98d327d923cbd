"""The gymnasium wrapper check looks at what a reward wrapper overrides: one that also
changes the actions or observations is refused."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from torchdrcpi import domains  # noqa: E402
from torchdrcpi import gym as tgym  # noqa: E402
from torchdrcpi.policies import RandomGridPolicy  # noqa: E402


def _policy():
    return RandomGridPolicy(domains.make("mountain_car"), seed=0, resolution=3)


class Scaled(gymnasium.RewardWrapper):
    def reward(self, reward):
        return 2.0 * reward


class FlipsToo(gymnasium.RewardWrapper):
    """A reward wrapper whose step also flips actions and reverses observations."""

    def reward(self, reward):
        return reward

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(2 - action)
        return np.asarray(obs)[::-1].copy(), self.reward(r), term, trunc, info


class ResetsOther(gymnasium.RewardWrapper):
    def reward(self, reward):
        return reward

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return -obs, info


class PatchedInInit(gymnasium.RewardWrapper):
    def __init__(self, env):
        super().__init__(env)
        self.step = lambda action: env.step(0)

    def reward(self, reward):
        return reward


class SpacesChanged(gymnasium.RewardWrapper):
    def __init__(self, env):
        super().__init__(env)
        self.action_space = gymnasium.spaces.Discrete(2)

    def reward(self, reward):
        return reward


def _env(wrapper):
    return wrapper(gymnasium.make("MountainCar-v0"))


@pytest.mark.parametrize("wrapper", [FlipsToo, ResetsOther, PatchedInInit, SpacesChanged])
def test_a_reward_wrapper_that_changes_more_is_refused(wrapper):
    with pytest.raises(ValueError, match=wrapper.__name__):
        tgym.agent(_policy(), _env(wrapper))


def test_reward_only_wrappers_are_accepted():
    tgym.agent(_policy(), _env(Scaled))
    tgym.agent(_policy(), gymnasium.wrappers.TransformReward(_env(Scaled), lambda r: r + 1))
    tgym.agent(_policy(), gymnasium.wrappers.ClipReward(gymnasium.make("MountainCar-v0"), -1, 1))
