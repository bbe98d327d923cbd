"""gymnasium ids that :func:`torchdrcpi.fit` accepts as a domain: the one table.

Each id names a built-in domain configured exactly as that gymnasium environment (so
that :func:`torchdrcpi.gym.agent` accepts ``gymnasium.make(id)`` unchanged), gymnasium's
episode limit (the success horizon and the evaluation length) and its reward threshold.
The fit settings chosen for each task are in :data:`torchdrcpi.presets.GYM_SETTINGS`:
explicit overrides that do not follow the library's per-domain defaults; any keyword given
to ``fit`` replaces them.

>>> from torchdrcpi.domains import gym_ids
>>> gym_ids.get("Acrobot-v1").domain
'acrobot'
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from torchdrcpi import _names, presets

__all__ = ["GYM_TASKS", "GymTask", "get", "ids"]


@dataclass(frozen=True)
class GymTask:
    """How one gymnasium id maps onto a built-in domain.

    Attributes
    ----------
    gym_id : str
        The gymnasium id, e.g. ``"Acrobot-v1"``.
    domain : str
        The built-in domain that simulates it.
    domain_params : tuple of (str, object)
        Fields of the domain's parameter dataclass that make it the environment.
    max_episode_steps : int
        gymnasium's episode limit (``TimeLimit``): the success horizon and the length of
        every evaluation episode.
    reward_threshold : float
        gymnasium's ``reward_threshold``: the mean episode reward at which the task counts
        as solved.
    step_reward, terminal_reward : float or None
        gymnasium's reward for a step, and for the step that terminates the episode, where
        they are constants: an episode's reward (what gymnasium sums, and SB3's
        ``evaluate_policy`` reports) is ``step_reward * (n - 1) + terminal_reward`` for one
        that terminates at step ``n``, ``step_reward * max_episode_steps`` for one the time
        limit cuts. None (the Box-action ids, whose rewards depend on the state and the
        action): the domain's own reward is gymnasium's, and an episode's reward is its
        undiscounted sum.
    """

    gym_id: str
    domain: str
    domain_params: tuple[tuple[str, Any], ...]
    max_episode_steps: int
    reward_threshold: float
    step_reward: float | None = None
    terminal_reward: float | None = None

    @property
    def settings(self) -> tuple[tuple[str, Any], ...]:
        """tuple of (str, object): :class:`~torchdrcpi.config.Config` fields for this task
        (besides the episode limit, which sets ``evaluation_steps``), from
        :data:`torchdrcpi.presets.GYM_SETTINGS`."""
        return tuple(presets.GYM_SETTINGS[self.gym_id].items())

    def defaults(self) -> dict[str, Any]:
        """The fit settings of this task: ``evaluation_steps`` (the episode limit) and
        :attr:`settings`.

        Returns
        -------
        dict
            :class:`~torchdrcpi.config.Config` field values.
        """
        return presets.task_defaults(self, {})

    def defaults_besides(self, given: dict[str, Any]) -> dict[str, Any]:
        """The task's settings that a call does not set itself
        (:func:`torchdrcpi.presets.task_defaults`).

        Parameters
        ----------
        given : dict
            The caller's settings, by :class:`~torchdrcpi.config.Config` field name.

        Returns
        -------
        dict
            :class:`~torchdrcpi.config.Config` field values, none of them in ``given``.
        """
        return presets.task_defaults(self, given)


# The fit settings of each id, and why: torchdrcpi.presets.GYM_SETTINGS.
GYM_TASKS: dict[str, GymTask] = {
    task.gym_id: task
    for task in (
        GymTask(
            gym_id="MountainCar-v0",
            domain="mountain_car",
            domain_params=(("noise_std", math.sqrt(0.2)),),
            max_episode_steps=200,
            reward_threshold=-110.0,
            step_reward=-1.0,  # -1 every step, the one reaching the goal too
            terminal_reward=-1.0,
        ),
        GymTask(
            gym_id="Acrobot-v1",
            domain="acrobot",
            domain_params=(("dt", 0.2), ("variant", "book"), ("noise_std", math.sqrt(0.2))),
            max_episode_steps=500,
            reward_threshold=-100.0,
            step_reward=-1.0,  # -1 every step, 0 on reaching the goal
            terminal_reward=0.0,
        ),
        GymTask(
            gym_id="CartPole-v1",
            domain="cartpole",
            domain_params=(("noise_std", 1.0),),
            max_episode_steps=500,
            reward_threshold=475.0,
            step_reward=1.0,  # 1 every step, the one where the pole falls too
            terminal_reward=1.0,
        ),
        # gymnasium gives Pendulum-v1 no reward_threshold: -160 is the mean reward this
        # library's fits are held to (docs/gymnasium.md)
        GymTask(
            gym_id="Pendulum-v1",
            domain="pendulum_swingup",
            domain_params=(("noise_std", 0.5),),
            max_episode_steps=200,
            reward_threshold=-160.0,
        ),
        GymTask(
            gym_id="MountainCarContinuous-v0",
            domain="mountain_car_continuous",
            domain_params=(("noise_std", 0.1), ("levels", 2), ("action_max", 0.5)),
            max_episode_steps=999,
            reward_threshold=90.0,
        ),
    )
}


def ids() -> list[str]:
    """The gymnasium ids :func:`torchdrcpi.fit` accepts.

    Returns
    -------
    list of str
    """
    return list(GYM_TASKS)


def get(name: Any) -> GymTask | None:
    """The task for a gymnasium id, or None if ``name`` is not one.

    Parameters
    ----------
    name : object
        A candidate id (anything; only the strings of :func:`ids` match).

    Returns
    -------
    GymTask or None
    """
    return GYM_TASKS.get(name) if isinstance(name, str) else None


# every id has its fit settings, and every settings entry an id (checked at import)
if set(presets.GYM_SETTINGS) != set(GYM_TASKS):
    raise ValueError(
        f"presets.GYM_SETTINGS names {sorted(presets.GYM_SETTINGS)}, GYM_TASKS {sorted(GYM_TASKS)}"
    )

# the ids an unknown domain name is told about (torchdrcpi._names, a leaf)
_names.GYM_IDS[:] = list(GYM_TASKS)
