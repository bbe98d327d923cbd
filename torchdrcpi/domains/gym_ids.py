"""gymnasium ids that :func:`torchdrcpi.fit` accepts as a domain: the one table.

Each id names a built-in domain configured exactly as that gymnasium environment (so
that :func:`torchdrcpi.gym.agent` accepts ``gymnasium.make(id)`` unchanged), gymnasium's
episode limit (the success horizon and the evaluation length), its reward threshold, and
the fit settings chosen for the task. The settings are explicit overrides: they do not
follow the library's per-domain defaults, and any keyword given to ``fit`` replaces them.

>>> from torchdrcpi.domains import gym_ids
>>> gym_ids.get("Acrobot-v1").domain
'acrobot'
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import Any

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
    settings : tuple of (str, object)
        :class:`~torchdrcpi.algorithms.Config` fields for this task (besides the episode
        limit, which sets ``evaluation_steps``).
    max_episode_steps : int
        gymnasium's episode limit (``TimeLimit``): the success horizon and the length of
        every evaluation episode.
    reward_threshold : float
        gymnasium's ``reward_threshold``: the mean episode reward at which the task counts
        as solved.
    """

    gym_id: str
    domain: str
    domain_params: tuple[tuple[str, Any], ...]
    settings: tuple[tuple[str, Any], ...]
    max_episode_steps: int
    reward_threshold: float

    def defaults(self) -> dict[str, Any]:
        """The fit settings of this task: ``evaluation_steps`` (the episode limit) and
        :attr:`settings`.

        Returns
        -------
        dict
            :class:`~torchdrcpi.algorithms.Config` field values.
        """
        return {"evaluation_steps": self.max_episode_steps, **dict(self.settings)}

    def defaults_besides(self, given: dict[str, Any]) -> dict[str, Any]:
        """The task's settings that a call does not set itself.

        A caller who shortens ``evaluation_steps`` below the task's ``success_steps`` (and
        gives none) gets the plain criterion of its shorter episodes, not a refusal.

        Parameters
        ----------
        given : dict
            The caller's settings, by :class:`~torchdrcpi.algorithms.Config` field name.

        Returns
        -------
        dict
            :class:`~torchdrcpi.algorithms.Config` field values, none of them in ``given``.
        """
        out = {k: v for k, v in self.defaults().items() if k not in given}
        steps = given.get("evaluation_steps")
        integral = isinstance(steps, numbers.Integral) and not isinstance(steps, bool)
        if integral and steps < out.get("success_steps", steps):
            del out["success_steps"]
        return out


# gymnasium's environments are deterministic; the fits train with control noise (it makes
# the rollouts informative; noise-free fits stall at their first iterations) and the
# policies are judged noise-free in gymnasium. Beyond the library's per-domain defaults:
# - MountainCar-v0 evaluates over 3000 steps during the fit (its random initial policy never
#   reaches the goal within 200, so a 200-step evaluation would never see a first
#   improvement) but counts a success only within gymnasium's 200 (success_steps), and
#   keeps improving once it succeeds (keep_improving, with 16 restarts of 500 probes); the
#   statistical rule and a narrower RBF (kernel_gamma 10) let the policy follow the
#   switching curve of the time-optimal one. A run can still end in a local optimum (a
#   policy that swings once more than it needs to from part of the starts), so the fit keeps
#   the better of two independent runs (best_of). Measured in docs/gymnasium.md.
# - Acrobot-v1 keeps improving too (16 restarts), and every uniform probe set comes from the
#   states the policy visits from D (visited_fraction 1): gymnasium only scores the swing-up
#   from rest, a thin part of the 4-D box. With half of them visited, a run could stall at a
#   policy that needs the noise to swing up (it kept the better of two runs then); with all
#   of them, one run did better on the tuning and the held-out seeds, for less work.
GYM_TASKS: dict[str, GymTask] = {
    task.gym_id: task
    for task in (
        GymTask(
            gym_id="MountainCar-v0",
            domain="mountain_car",
            domain_params=(("noise_std", math.sqrt(0.2)),),
            settings=(
                ("n_rollouts", 20),
                ("evaluation_steps", 3000),
                ("success_steps", 200),
                ("dominance", "statistical"),
                ("kernel_gamma", 10.0),
                ("n_uniform", 500),
                ("keep_improving", True),
                ("restarts", 16),
                ("best_of", 2),
            ),
            max_episode_steps=200,
            reward_threshold=-110.0,
        ),
        GymTask(
            gym_id="Acrobot-v1",
            domain="acrobot",
            domain_params=(("dt", 0.2), ("variant", "book"), ("noise_std", math.sqrt(0.2))),
            settings=(
                ("keep_improving", True),
                ("restarts", 16),
                ("visited_fraction", 1.0),
            ),
            max_episode_steps=500,
            reward_threshold=-100.0,
        ),
        GymTask(
            gym_id="CartPole-v1",
            domain="cartpole",
            domain_params=(("noise_std", 1.0),),
            settings=(
                ("horizon", 300),
                ("attempts", 10),
                ("n_uniform", 500),
                ("n_rollouts", 5),
            ),
            max_episode_steps=500,
            reward_threshold=475.0,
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
