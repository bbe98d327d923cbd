"""Run torchdrcpi policies in gymnasium environments.

:func:`agent` turns a policy into a callable ``observation -> action`` for an environment
whose dynamics are the policy's domain's with the noise off; :func:`evaluate` runs it for a
number of episodes and returns an :class:`~torchdrcpi.evaluation.Evaluation`.

================  =====================================================================
domain            gymnasium environment
================  =====================================================================
``mountain_car``  ``MountainCar-v0`` (``MountainCarEnv``): observation ``(x, ẋ)``
``acrobot``       ``Acrobot-v1`` (``AcrobotEnv``) with ``dt`` and ``book_or_nips`` set to
                  the domain's (``dt = 0.05``; ``"nips"`` for ``variant="paper"``,
                  ``"book"`` for ``variant="book"``): the observation ``(cos θ1, sin θ1,
                  cos θ2, sin θ2, θ̇1, θ̇2)`` is mapped to ``(θ, θ̇, ψ, ψ̇)``
================  =====================================================================

Anything else is refused with a ``ValueError`` that names the difference. gymnasium is
imported only when these functions are called (install it with the ``gym`` extra).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation

__all__ = ["GymAgent", "agent", "evaluate", "observation_to_state"]

GYM_INSTALL_HINT = 'install the gym extra: python -m pip install "torchdrcpi[gym]"'


def _gymnasium():
    try:
        import gymnasium
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(f"torchdrcpi.gym needs gymnasium: {GYM_INSTALL_HINT}") from exc
    return gymnasium


def _close(a: float, b: float) -> bool:
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def _differences(pairs: list[tuple[str, Any, Any]]) -> list[str]:
    out = []
    for name, env_value, domain_value in pairs:
        if isinstance(domain_value, str) or isinstance(env_value, str):
            same = env_value == domain_value
        else:
            same = _close(env_value, domain_value)
        if not same:
            out.append(f"{name}: environment {env_value!r}, domain {domain_value!r}")
    return out


def _mountain_car_differences(env: Any, domain: Domain) -> list[str]:
    p = domain.params
    diffs = _differences(
        [
            ("force", env.force, p.force),
            ("gravity", env.gravity, p.gravity),
            ("min_position", env.min_position, p.x_min),
            ("max_position", env.max_position, p.x_max),
            ("max_speed", env.max_speed, p.v_max),
            ("goal_position", env.goal_position, p.goal),
        ]
    )
    if float(env.goal_velocity) > 0.0:
        diffs.append(f"goal_velocity: environment {env.goal_velocity!r}, domain 0 (any velocity)")
    return diffs


def _acrobot_differences(env: Any, domain: Domain) -> list[str]:
    p = domain.params
    book_or_nips = {"paper": "nips", "book": "book"}[p.variant]
    diffs = _differences(
        [
            ("dt", env.dt, p.dt),
            ("book_or_nips", env.book_or_nips, book_or_nips),
            ("LINK_LENGTH_1", env.LINK_LENGTH_1, p.l1),
            ("LINK_LENGTH_2", env.LINK_LENGTH_2, p.l2),
            ("LINK_MASS_1", env.LINK_MASS_1, p.m1),
            ("LINK_MASS_2", env.LINK_MASS_2, p.m2),
            ("LINK_COM_POS_1", env.LINK_COM_POS_1, p.lc1),
            ("LINK_COM_POS_2", env.LINK_COM_POS_2, p.lc2),
            ("LINK_MOI (I1)", env.LINK_MOI, p.I1),
            ("LINK_MOI (I2)", env.LINK_MOI, p.I2),
            ("MAX_VEL_1", env.MAX_VEL_1, p.max_vel1),
            ("MAX_VEL_2", env.MAX_VEL_2, p.max_vel2),
            ("gravity (9.8 in AcrobotEnv)", 9.8, p.g),
        ]
    )
    torques = [float(t) for t in env.AVAIL_TORQUE]
    if len(torques) != 3 or not all(
        _close(t, u) for t, u in zip(torques, (-p.torque, 0.0, p.torque), strict=True)
    ):
        diffs.append(f"AVAIL_TORQUE: environment {torques}, domain [-{p.torque}, 0, {p.torque}]")
    if p.substeps != 1:
        diffs.append(f"substeps: environment 1 (one RK4 step), domain {p.substeps}")
    return diffs


def _mountain_car_state(observation: np.ndarray) -> np.ndarray:
    return np.asarray(observation, dtype=np.float64).reshape(2)


def _acrobot_state(observation: np.ndarray) -> np.ndarray:
    o = np.asarray(observation, dtype=np.float64).reshape(6)
    return np.array([math.atan2(o[1], o[0]), o[4], math.atan2(o[3], o[2]), o[5]], dtype=np.float64)


def _match(env: Any, domain: Domain) -> Callable[[np.ndarray], np.ndarray]:
    """The observation → state map for ``env``, or ``ValueError`` naming the difference."""
    _gymnasium()
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv
    from gymnasium.envs.classic_control.mountain_car import MountainCarEnv

    base = getattr(env, "unwrapped", env)
    env_id = getattr(getattr(env, "spec", None), "id", None) or type(base).__name__
    supported = {MountainCarEnv: "mountain_car", AcrobotEnv: "acrobot"}
    env_domain = next((name for cls, name in supported.items() if isinstance(base, cls)), None)
    if env_domain is None:
        raise ValueError(
            f"environment {env_id!r} matches no torchdrcpi domain; supported: "
            "MountainCar-v0 (mountain_car) and Acrobot-v1-style AcrobotEnv (acrobot)"
        )
    if env_domain != domain.name:
        raise ValueError(
            f"environment {env_id!r} simulates {env_domain!r}, the policy's domain is "
            f"{domain.name!r}"
        )
    if env_domain == "mountain_car":
        diffs, to_state = _mountain_car_differences(base, domain), _mountain_car_state
    else:
        diffs, to_state = _acrobot_differences(base, domain), _acrobot_state
    n = getattr(getattr(env, "action_space", None), "n", None)
    if n is not None and int(n) != domain.n_actions:
        diffs.append(f"actions: environment {int(n)}, domain {domain.n_actions}")
    if diffs:
        raise ValueError(
            f"environment {env_id!r} has other dynamics than the policy's domain "
            f"{domain.name!r}: " + "; ".join(diffs)
        )
    return to_state


def _domain_of(policy: Any) -> Domain:
    domain = getattr(policy, "domain", None)
    if not isinstance(domain, Domain):
        raise TypeError(
            "the policy must carry its domain (an SVMPolicy or RandomGridPolicy, as "
            f"torchdrcpi.fit returns), got {type(policy).__name__}"
        )
    return domain


def observation_to_state(env: Any, domain: Domain, observation: Any) -> np.ndarray:
    """The domain state ``[d]`` (domain order) that a gymnasium observation stands for.

    Parameters
    ----------
    env : gymnasium.Env
        An environment that matches ``domain`` (see the module docstring).
    domain : Domain
        The domain whose state order to use.
    observation : array-like
        One observation of ``env``.

    Returns
    -------
    numpy.ndarray
        float64 ``[domain.state_dim]``.

    Raises
    ------
    ValueError
        If ``env`` does not match ``domain``.
    """
    return _match(env, domain)(observation)


class GymAgent:
    """A policy acting in a gymnasium environment: ``agent(observation) -> action``.

    Build it with :func:`agent`, which checks that the environment matches.

    Parameters
    ----------
    policy : SVMPolicy or RandomGridPolicy
        The policy; its ``domain`` gives the state order.
    to_state : callable
        Observation → domain state ``[d]``.
    env_id : str
        The environment's id, for ``repr``.
    """

    def __init__(
        self, policy: Any, to_state: Callable[[np.ndarray], np.ndarray], env_id: str
    ) -> None:
        self.policy = policy
        self.domain = _domain_of(policy)
        self.to_state = to_state
        self.env_id = env_id

    def __call__(self, observation: Any) -> int:
        """The gymnasium action (a ``Discrete`` index) for one observation.

        Parameters
        ----------
        observation : array-like
            One observation of the environment.

        Returns
        -------
        int
        """
        return self.policy.act(self.to_state(observation))

    def __repr__(self) -> str:
        return (
            f"GymAgent({type(self.policy).__name__} on {self.domain.name!r}, env {self.env_id!r})"
        )


def agent(policy: Any, env: Any) -> GymAgent:
    """A callable ``observation -> gymnasium action`` that runs ``policy`` in ``env``.

    Parameters
    ----------
    policy : SVMPolicy or RandomGridPolicy
        A policy that :func:`torchdrcpi.fit` returned or :func:`torchdrcpi.load_policy`
        read.
    env : gymnasium.Env
        ``MountainCar-v0`` for a mountain-car policy; an ``AcrobotEnv`` (``Acrobot-v1``)
        whose ``dt`` and ``book_or_nips`` match the acrobot domain's for an acrobot policy.

    Returns
    -------
    GymAgent
        Call it on an observation to get the action for ``env.step``.

    Raises
    ------
    ValueError
        If ``env`` is not the policy's domain, or its dynamics differ (the message names
        each difference).
    TypeError
        If ``policy`` does not carry a domain.
    """
    domain = _domain_of(policy)
    to_state = _match(env, domain)
    env_id = getattr(getattr(env, "spec", None), "id", None) or type(env.unwrapped).__name__
    return GymAgent(policy, to_state, env_id)


def evaluate(
    policy: Any, env: Any, episodes: int = 100, seed: int = 0, max_steps: int | None = None
) -> Evaluation:
    """Run ``policy`` in ``env`` for ``episodes`` episodes and summarise them.

    Episodes start from ``env.reset(seed=seed)``, then ``env.reset()`` (gymnasium's own
    stream). gymnasium's classic-control environments are deterministic, so this measures
    the policy's noise-free performance.

    Parameters
    ----------
    policy : SVMPolicy or RandomGridPolicy
        The policy.
    env : gymnasium.Env
        A matching environment (see :func:`agent`). Its time limit (``TimeLimit``
        wrapper, e.g. 200 steps for ``MountainCar-v0``) applies; build it with
        ``gymnasium.make(id, max_episode_steps=3000)`` to match the library's
        evaluations.
    episodes : int
        Number of episodes (≥ 1).
    seed : int
        Seed of the first reset.
    max_steps : int, optional
        Stop an episode after this many steps even if the environment has not; default
        no limit beyond the environment's own.

    Returns
    -------
    Evaluation
        ``mean_return`` / ``std_return``: the environment's rewards discounted with the
        domain's γ (gymnasium's mountain car pays −1 per step, not the paper's 1 at the
        goal); ``success_rate``: fraction of episodes that terminated (reached the goal)
        before being truncated; ``mean_steps`` and ``steps``: steps taken.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be an integer >= 1, got {episodes!r}")
    if max_steps is not None and (isinstance(max_steps, bool) or int(max_steps) < 1):
        raise ValueError(f"max_steps must be an integer >= 1, got {max_steps!r}")
    act = agent(policy, env)
    gamma = act.domain.gamma
    returns, lengths, successes = [], [], []
    for k in range(episodes):
        obs, _ = env.reset(seed=int(seed)) if k == 0 else env.reset()
        total, discount, steps, success = 0.0, 1.0, 0, False
        while True:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += discount * float(reward)
            discount *= gamma
            steps += 1
            if terminated:
                success = act.domain.termination_is_success
                break
            if truncated or (max_steps is not None and steps >= max_steps):
                success = not act.domain.termination_is_success
                break
        returns.append(total)
        lengths.append(steps)
        successes.append(success)
    r = np.asarray(returns, dtype=np.float64)
    return Evaluation(
        mean_return=float(r.mean()),
        std_return=float(r.std(ddof=1)) if episodes > 1 else 0.0,
        success_rate=float(np.mean(successes)),
        mean_steps=float(np.mean(lengths)),
        episodes=episodes,
        steps=int(np.sum(lengths)),
    )
