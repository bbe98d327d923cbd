"""Run torchdrcpi policies in gymnasium environments.

:func:`agent` turns a policy into a callable ``observation -> action`` for an environment
whose dynamics are the policy's domain's with the noise off; :func:`evaluate` runs it for a
number of episodes and returns an :class:`~torchdrcpi.evaluation.Evaluation`.

================  =====================================================================
domain            gymnasium environment
================  =====================================================================
``mountain_car``  ``MountainCar-v0`` (``MountainCarEnv``): observation ``(x, ẋ)``
``acrobot``       ``Acrobot-v1`` (``AcrobotEnv``) with ``dt`` and ``book_or_nips`` equal to
                  the domain's (``fit("Acrobot-v1")`` builds ``dt = 0.2``, ``"book"``; the
                  paper's domain is ``dt = 0.05``, ``"nips"``): the observation
                  ``(cos θ1, sin θ1, cos θ2, sin θ2, θ̇1, θ̇2)`` is mapped to ``(θ, θ̇, ψ, ψ̇)``
``cartpole``      ``CartPole-v1`` / ``CartPole-v0`` (``CartPoleEnv``): observation
                  ``(x, ẋ, θ, θ̇)``
================  =====================================================================

Two environments with ``Box`` actions match too: ``Pendulum-v1`` (``PendulumEnv``) the
``pendulum_swingup`` domain, its observation ``(cos θ, sin θ, θ̇)`` mapped to ``(θ, θ̇)``;
``MountainCarContinuous-v0`` (``Continuous_MountainCarEnv``) the
``mountain_car_continuous`` domain, observation ``(x, ẋ)``. There the agent returns the
chosen action's control value in gymnasium's form: a float32 array of shape ``(1,)``
(:func:`gym_action`).

Anything else is refused with a ``ValueError`` that names the difference, and so is a
wrapper that changes observations or actions (any ``ObservationWrapper`` or
``ActionWrapper``, frame stacking, action repeats, ...): only the wrappers of
:data:`ALLOWED_WRAPPERS`, and reward wrappers that override nothing but ``reward``, may
sit between the policy and the environment. gymnasium is imported only when these
functions are called (install it with the ``gym`` extra).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from torchdrcpi import _validate as v
from torchdrcpi._install import install_hint
from torchdrcpi.domains import Domain
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.threads import thread_policy

__all__ = [
    "ALLOWED_WRAPPERS",
    "GymAgent",
    "GymEvaluation",
    "agent",
    "evaluate",
    "gym_action",
    "observation_to_state",
]

#: Wrappers that leave observations, actions and dynamics alone (episode limits, checks,
#: statistics, rendering); reward wrappers are allowed too. Any other wrapper is refused.
ALLOWED_WRAPPERS = (
    "TimeLimit",
    "OrderEnforcing",
    "PassiveEnvChecker",
    "RecordEpisodeStatistics",
    "RecordVideo",
    "HumanRendering",
    "RenderCollection",
    "AddWhiteNoise",
    "ObstructView",
    "NormalizeReward",
)

GYM_INSTALL_HINT = f"install the gym extra: {install_hint('gym')}"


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
    noise = float(getattr(env, "torque_noise_max", 0.0))
    if noise != 0.0:  # a noisy environment: no longer the deterministic task
        diffs.append(f"torque_noise_max: environment {noise!r}, domain 0 (noise-free)")
    return diffs


def _cartpole_differences(env: Any, domain: Domain) -> list[str]:
    p = domain.params
    kinematics = "euler" if env.kinematics_integrator == "euler" else "semi-implicit"
    diffs = _differences(
        [
            ("gravity", env.gravity, p.gravity),
            ("masscart", env.masscart, p.masscart),
            ("masspole", env.masspole, p.masspole),
            ("length", env.length, p.length),
            ("force_mag", env.force_mag, p.force),
            ("tau", env.tau, p.tau),
            ("kinematics_integrator", kinematics, p.kinematics),
            ("x_threshold", env.x_threshold, p.x_max),
            ("theta_threshold_radians", env.theta_threshold_radians, p.theta_max),
            # CartPoleEnv derives these once in __init__: a mass changed later leaves them
            ("total_mass", env.total_mass, p.masscart + p.masspole),
            ("polemass_length", env.polemass_length, p.masspole * p.length),
        ]
    )
    if getattr(env, "_sutton_barto_reward", False):
        diffs.append("sutton_barto_reward: environment True, domain False (1 per step)")
    return diffs


def _pendulum_differences(env: Any, domain: Domain) -> list[str]:
    p = domain.params
    return _differences(
        [
            ("g", env.g, p.g),
            ("m", env.m, p.m),
            ("l", env.l, p.l),
            ("dt", env.dt, p.dt),
            ("max_speed", env.max_speed, p.max_speed),
            ("max_torque", env.max_torque, p.max_torque),
        ]
    )


def _mountain_car_continuous_differences(env: Any, domain: Domain) -> list[str]:
    p = domain.params
    return _differences(
        [
            ("power", env.power, p.power),
            ("gravity (0.0025 in Continuous_MountainCarEnv)", 0.0025, p.gravity),
            ("min_position", env.min_position, p.x_min),
            ("max_position", env.max_position, p.x_max),
            ("max_speed", env.max_speed, p.v_max),
            ("goal_position", env.goal_position, p.goal),
            ("goal_velocity", env.goal_velocity, p.goal_velocity),
            ("min_action", env.min_action, -p.max_action),
            ("max_action", env.max_action, p.max_action),
        ]
    )


def _observation(observation: Any, size: int) -> np.ndarray:
    o = np.asarray(observation)
    if o.dtype.kind not in "fiu":  # complex, bool, strings, objects: not a state
        raise TypeError(f"observation must be real numbers, got dtype {o.dtype}")
    if o.size != size:
        raise ValueError(f"observation must have {size} values, got shape {list(o.shape)}")
    o = o.astype(np.float64)
    return o if o.ndim == 1 else o.reshape(size)


def _mountain_car_state(observation: np.ndarray) -> np.ndarray:
    return _observation(observation, 2)


def _cartpole_state(observation: np.ndarray) -> np.ndarray:
    return _observation(observation, 4)


def _pendulum_state(observation: np.ndarray) -> np.ndarray:
    o = _observation(observation, 3)
    return np.array([math.atan2(o[1], o[0]), o[2]], dtype=np.float64)


def _acrobot_state(observation: np.ndarray) -> np.ndarray:
    o = _observation(observation, 6)
    return np.array([math.atan2(o[1], o[0]), o[4], math.atan2(o[3], o[2]), o[5]], dtype=np.float64)


def _wrappers(env: Any) -> Iterator[Any]:
    """The wrappers around ``env``'s base environment, outermost first."""
    gymnasium = _gymnasium()
    e = env
    while isinstance(e, gymnasium.Wrapper):
        yield e
        e = e.env


# What a reward wrapper may define of gymnasium.Wrapper's own attributes: the reward map,
# its set-up and its description. Anything else it overrides (step, reset, the spaces,
# attribute access) may change what the policy sees or does.
_REWARD_WRAPPER_MAY_DEFINE = frozenset(
    {"reward", "__init__", "__repr__", "__str__", "__dict__", "__weakref__", "__doc__"}
)


def _reward_wrapper_overrides(e: Any) -> list[str]:
    """What a reward wrapper overrides beyond its reward: the gymnasium ``Wrapper``
    methods and properties its own (non-gymnasium) classes define, and the methods or
    spaces its instance sets."""
    gymnasium = _gymnasium()
    found = []
    for cls in type(e).__mro__:
        if cls is gymnasium.RewardWrapper:
            break
        if cls.__module__.startswith("gymnasium."):  # gymnasium's own reward wrappers
            continue
        for name, value in vars(cls).items():
            behaves = callable(value) or hasattr(value, "__get__")
            overrides = hasattr(gymnasium.Wrapper, name) and name not in _REWARD_WRAPPER_MAY_DEFINE
            if behaves and overrides and name not in found:
                found.append(name)
    own = vars(e)
    found += [n for n in ("step", "reset", "render", "close") if n in own and n not in found]
    found += [n[1:] for n in ("_action_space", "_observation_space") if own.get(n) is not None]
    return found


def _check_wrappers(env: Any, env_id: str) -> None:
    """Refuse any wrapper that may change what the policy sees or does."""
    gymnasium = _gymnasium()
    for e in _wrappers(env):
        name = type(e).__name__
        changes = isinstance(e, gymnasium.ObservationWrapper | gymnasium.ActionWrapper)
        # gymnasium's own bookkeeping wrappers by name (a subclass may override step)
        known = name in ALLOWED_WRAPPERS and type(e).__module__.startswith("gymnasium.")
        reward_only = isinstance(e, gymnasium.RewardWrapper)
        if reward_only and not changes:
            extra = _reward_wrapper_overrides(e)
            if extra:
                raise ValueError(
                    f"environment {env_id!r} is wrapped in {name}, a reward wrapper that also "
                    f"overrides {', '.join(extra)}, which may change its observations or "
                    "actions: a reward wrapper may define only reward (and __init__); move "
                    "the rest out of the wrapper"
                )
        if changes or not (known or reward_only):
            raise ValueError(
                f"environment {env_id!r} is wrapped in {name}, which may change its "
                "observations or actions: the policy must see the simulator's own state and "
                f"act on it; allowed wrappers: {', '.join(ALLOWED_WRAPPERS)} and reward "
                "wrappers (that define only reward)"
            )


def _env_id(env: Any) -> str:
    base = getattr(env, "unwrapped", env)
    return getattr(getattr(env, "spec", None), "id", None) or type(base).__name__


def _match(env: Any, domain: Domain) -> Callable[[np.ndarray], np.ndarray]:
    """The observation → state map for ``env``, or ``ValueError`` naming the difference."""
    from gymnasium.envs.classic_control.acrobot import AcrobotEnv
    from gymnasium.envs.classic_control.cartpole import CartPoleEnv
    from gymnasium.envs.classic_control.continuous_mountain_car import (
        Continuous_MountainCarEnv,
    )
    from gymnasium.envs.classic_control.mountain_car import MountainCarEnv
    from gymnasium.envs.classic_control.pendulum import PendulumEnv

    base = getattr(env, "unwrapped", env)
    env_id = _env_id(env)
    gymnasium = _gymnasium()
    if isinstance(env, gymnasium.vector.VectorEnv) or isinstance(base, gymnasium.vector.VectorEnv):
        raise ValueError(
            f"environment {env_id!r} is a vector environment ({type(env).__name__}): "
            "vector environments are not supported; pass a single environment made with "
            f"gymnasium.make({env_id!r}) (evaluate(..., batch=n) runs n episodes side by side)"
        )
    supported = {
        MountainCarEnv: "mountain_car",
        AcrobotEnv: "acrobot",
        CartPoleEnv: "cartpole",
        PendulumEnv: "pendulum_swingup",
        Continuous_MountainCarEnv: "mountain_car_continuous",
    }
    env_domain = next((name for cls, name in supported.items() if isinstance(base, cls)), None)
    if env_domain is None:
        raise ValueError(
            f"environment {env_id!r} matches no torchdrcpi domain; supported: "
            "MountainCar-v0 (mountain_car), Acrobot-v1-style AcrobotEnv (acrobot), "
            "CartPole-v1 (cartpole), Pendulum-v1 (pendulum_swingup) and "
            "MountainCarContinuous-v0 (mountain_car_continuous)"
        )
    if env_domain != domain.name:
        raise ValueError(
            f"environment {env_id!r} simulates {env_domain!r}, the policy's domain is "
            f"{domain.name!r}"
        )
    _check_wrappers(env, env_id)
    checks = {
        "mountain_car": (_mountain_car_differences, _mountain_car_state),
        "acrobot": (_acrobot_differences, _acrobot_state),
        "cartpole": (_cartpole_differences, _cartpole_state),
        "pendulum_swingup": (_pendulum_differences, _pendulum_state),
        "mountain_car_continuous": (
            _mountain_car_continuous_differences,
            _mountain_car_state,
        ),
    }
    differences, to_state = checks[env_domain]
    diffs = differences(base, domain)
    n = getattr(getattr(env, "action_space", None), "n", None)
    if n is not None and int(n) != domain.n_actions:
        diffs.append(f"actions: environment {int(n)}, domain {domain.n_actions}")
    if diffs:
        raise ValueError(
            f"environment {env_id!r} has other dynamics than the policy's domain "
            f"{domain.name!r}: " + "; ".join(diffs)
        )
    return to_state


def gym_action(env: Any, domain: Domain) -> Callable[[int], Any]:
    """The map from an action index of ``domain`` to an action of ``env``.

    Parameters
    ----------
    env : gymnasium.Env
        The environment.
    domain : Domain
        The policy's domain.

    Returns
    -------
    callable
        For ``Discrete`` actions the index itself (an ``int``); for ``Box`` actions the
        index's control value ``domain.actions[a]`` as a float32 array of shape ``(1,)``,
        gymnasium's own form.
    """
    space = getattr(env, "action_space", None)
    if getattr(space, "n", None) is not None or getattr(space, "shape", None) is None:
        return int
    values = domain.actions.detach().cpu().tolist()

    def box_action(a: int) -> np.ndarray:
        return np.array([values[int(a)]], dtype=np.float32)

    return box_action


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

    Build it with :func:`agent`, which checks that the environment matches. An
    :class:`~torchdrcpi.policies.SVMPolicy` or
    :class:`~torchdrcpi.policies.RandomGridPolicy` decides in NumPy, from its constants
    taken once here (:mod:`torchdrcpi.policies._numpy`): a call costs about one
    environment step, and takes the torch path's action wherever the two best decision
    values differ by more than float64 rounding. Any other policy (a planner, a subclass
    with its own ``__call__``) acts through torch (``policy.act``).

    Parameters
    ----------
    policy : SVMPolicy, RandomGridPolicy or LookaheadPolicy
        The policy; its ``domain`` gives the state order.
    to_state : callable
        Observation → domain state ``[d]``.
    env_id : str
        The environment's id, for ``repr``.
    to_action : callable, optional
        Action index → gymnasium action (:func:`gym_action`); default the index.
    """

    def __init__(
        self,
        policy: Any,
        to_state: Callable[[np.ndarray], np.ndarray],
        env_id: str,
        to_action: Callable[[int], Any] = int,
    ) -> None:
        self.policy = policy
        self.domain = _domain_of(policy)
        self.to_state = to_state
        self.env_id = env_id
        # The policy's NumPy actor, built once (SVM and grid policies): a call then costs
        # about what an environment step does, not torch's per-call overhead. None: the
        # policy acts through torch (a planner, a user's subclass).
        numpy_actor = getattr(policy, "_numpy_actor", None)
        self._numpy = numpy_actor() if callable(numpy_actor) else None
        self.to_action = to_action

    def __call__(self, observation: Any) -> Any:
        """The gymnasium action for one observation.

        Parameters
        ----------
        observation : array-like
            One observation of the environment.

        Returns
        -------
        int or numpy.ndarray
            A ``Discrete`` index, or for ``Box`` actions a float32 array of shape ``(1,)``.
        """
        return self.to_action(self.index(observation))

    def index(self, observation: Any) -> int:
        """The index of the domain's action for one observation (what :meth:`__call__`
        maps to the environment's action).

        Parameters
        ----------
        observation : array-like

        Returns
        -------
        int
        """
        state = self.to_state(observation)
        if self._numpy is None:
            return self.policy.act(state)
        # a sum of a few Python floats: NaN and ±inf carry through it, at a tenth of the
        # cost of np.isfinite(state).all()
        if not math.isfinite(sum(state.tolist())):
            raise ValueError(f"the observation contains NaN or infinite values: {observation!r}")
        return self._numpy.one(state)

    def actions(self, states: np.ndarray) -> list[int]:
        """The actions in domain states ``[n, d]`` (:attr:`to_state` of observations), in
        one call of the policy.

        Parameters
        ----------
        states : numpy.ndarray
            float64 ``[n, d]``, finite.

        Returns
        -------
        list of int
        """
        if not np.isfinite(states).all():
            raise ValueError("the observations contain NaN or infinite values")
        if self._numpy is not None:
            return self._numpy(states).tolist()
        domain = self.domain
        with torch.no_grad():
            return self.policy(
                torch.as_tensor(states, dtype=domain.dtype, device=domain.device)
            ).tolist()

    def __repr__(self) -> str:
        return (
            f"GymAgent({type(self.policy).__name__} on {self.domain.name!r}, env {self.env_id!r})"
        )


def agent(policy: Any, env: Any) -> GymAgent:
    """A callable ``observation -> gymnasium action`` that runs ``policy`` in ``env``.

    Parameters
    ----------
    policy : SVMPolicy, RandomGridPolicy or LookaheadPolicy
        A policy that :func:`torchdrcpi.fit` returned or :func:`torchdrcpi.load_policy`
        read, or a :class:`~torchdrcpi.policies.LookaheadPolicy` planner on top of one.
    env : gymnasium.Env
        ``MountainCar-v0`` for a mountain-car policy; an ``AcrobotEnv`` (``Acrobot-v1``)
        whose ``dt`` and ``book_or_nips`` match the acrobot domain's for an acrobot policy
        (``gymnasium.make("Acrobot-v1")`` unchanged for a policy of
        ``fit("Acrobot-v1")``); ``CartPole-v1`` for a cart-pole policy. Wrapped only in
        :data:`ALLOWED_WRAPPERS` or reward wrappers.

    Returns
    -------
    GymAgent
        Call it on an observation to get the action for ``env.step``; it raises
        ``TypeError`` for a complex, boolean or non-numeric observation and ``ValueError``
        for one of the wrong size.

    Raises
    ------
    ValueError
        If ``env`` is not the policy's domain, its dynamics differ (the message names
        each difference), or a wrapper may change its observations or actions.
    TypeError
        If ``policy`` does not carry a domain.
    """
    domain = _domain_of(policy)
    to_state = _match(env, domain)
    return GymAgent(policy, to_state, _env_id(env), gym_action(env, domain))


@dataclass(frozen=True, kw_only=True)  # after Evaluation's defaulted noise_free
class GymEvaluation(Evaluation):
    """An :class:`~torchdrcpi.evaluation.Evaluation` in gymnasium's terms too.

    Attributes
    ----------
    mean_reward, std_reward : float
        Undiscounted episode reward, the sum of the environment's rewards per episode:
        mean and standard deviation (``ddof=0``), as stable-baselines3's
        ``evaluate_policy`` reports them and gymnasium's ``reward_threshold`` is read.
    episode_rewards : tuple of float
        Each episode's reward, in order (left out of ``repr``; the field keeps them all).
    env_id : str
        The environment's id (``"CartPole-v1"``).

    Notes
    -----
    ``mean, std = evaluate(...)`` unpacks :attr:`mean_reward` and :attr:`std_reward`, as
    stable-baselines3's ``evaluate_policy`` returns them; ``repr`` is one line.
    """

    mean_reward: float
    std_reward: float
    episode_rewards: tuple[float, ...] = field(repr=False)
    env_id: str = ""

    def __iter__(self) -> Iterator[float]:
        """Yield :attr:`mean_reward`, then :attr:`std_reward` (``mean, std = ...``)."""
        yield self.mean_reward
        yield self.std_reward

    def __repr__(self) -> str:
        where = f"{self.env_id}: " if self.env_id else ""
        return (
            f"GymEvaluation({where}reward {self.mean_reward:.6g} ± {self.std_reward:.6g} over "
            f"{self.episodes} episodes, success {self.success_rate:.0%}, "
            f"{self.mean_steps:.6g} steps per episode)"
        )

    __str__ = __repr__


# wrappers that record or show the episodes they see: with batch > 1 most episodes run in
# copies of the environment, so these would miss them
_RECORDING_WRAPPERS = (
    "RecordEpisodeStatistics",
    "RecordVideo",
    "RenderCollection",
    "HumanRendering",
)


def _recording_wrappers(env: Any) -> list[str]:
    return [type(e).__name__ for e in _wrappers(env) if type(e).__name__ in _RECORDING_WRAPPERS]


def _has_time_limit(env: Any) -> bool:
    gymnasium = _gymnasium()
    return any(isinstance(e, gymnasium.wrappers.TimeLimit) for e in _wrappers(env))


@dataclass
class _Group:
    """What a group of episodes run side by side gave, episode by episode."""

    returns: list[float]
    rewards: list[float]
    lengths: list[int]
    successes: list[bool]


def _run_group(
    act: GymAgent, envs: list[Any], group: range, seed: int, max_steps: int | None
) -> _Group:
    """Run episodes ``group`` (reset seeds ``seed + k``) side by side, episode ``k`` in
    ``envs[k - group.start]``, with one policy call per step for all of them."""
    first, domain = group.start, act.domain
    obs = {k: envs[k - first].reset(seed=seed + k)[0] for k in group}
    total = dict.fromkeys(group, 0.0)
    reward_sum = dict.fromkeys(group, 0.0)
    steps = dict.fromkeys(group, 0)
    success = dict.fromkeys(group, False)
    discount = 1.0
    while obs:
        live = list(obs)
        if len(live) == 1:  # one episode: the agent's own single-observation call
            actions = [act.index(obs[live[0]])]
        else:
            actions = act.actions(np.stack([act.to_state(obs[k]) for k in live]))
        for k, a in zip(live, actions, strict=True):
            obs[k], reward, terminated, truncated, _ = envs[k - first].step(act.to_action(int(a)))
            total[k] += discount * float(reward)
            reward_sum[k] += float(reward)
            steps[k] += 1
            if terminated:
                success[k] = domain.termination_is_success
            elif truncated or (max_steps is not None and steps[k] >= max_steps):
                success[k] = not domain.termination_is_success
            else:
                continue
            del obs[k]
        discount *= domain.gamma  # every live episode is at the same step
    return _Group(
        [total[k] for k in group],
        [reward_sum[k] for k in group],
        [steps[k] for k in group],
        [success[k] for k in group],
    )


def evaluate(
    policy: Any,
    env: Any,
    episodes: int = 100,
    seed: int = 0,
    max_steps: int | None = None,
    batch: int = 1,
) -> GymEvaluation:
    """Run ``policy`` in ``env`` for ``episodes`` episodes and summarise them.

    Episode ``k`` starts from ``env.reset(seed=seed + k)``: with the default ``seed=0``,
    100 episodes use reset seeds 0–99, and each episode is reproducible on its own.
    gymnasium's classic-control environments are deterministic, so this measures the
    policy's noise-free performance.

    Parameters
    ----------
    policy : SVMPolicy, RandomGridPolicy or LookaheadPolicy
        The policy.
    env : gymnasium.Env
        A matching environment (see :func:`agent`). Its time limit (``TimeLimit``
        wrapper: 200 steps for ``MountainCar-v0``, 500 for ``Acrobot-v1`` and
        ``CartPole-v1``) applies; build it with ``gymnasium.make(id,
        max_episode_steps=3000)`` to match the paper's evaluations. Without a time
        limit, ``max_steps`` is required.
    episodes : int
        Number of episodes (≥ 1).
    seed : int
        Reset seed of the first episode (≥ 0); episode ``k`` uses ``seed + k``.
    max_steps : int, optional
        Stop an episode after this many steps even if the environment has not; default
        no limit beyond the environment's own.
    batch : int
        Episodes run side by side (≥ 1), each in its own copy of ``env``
        (``copy.deepcopy``), with one policy call per step for all of them: the same
        episodes and rewards, faster for a policy whose calls cost more than the
        environment's steps (a :class:`~torchdrcpi.policies.LookaheadPolicy`), and for an
        SVM policy no slower than one at a time (torch runs on one thread meanwhile). Default 1:
        one episode at a time in ``env`` itself. Wrappers that record or show
        episodes (``RecordEpisodeStatistics``, ``RecordVideo``, ``RenderCollection``,
        ``HumanRendering``) need ``batch=1``: the copies' episodes would bypass them.

    Returns
    -------
    GymEvaluation
        ``mean_reward`` / ``std_reward``: the undiscounted episode reward (gymnasium's
        yardstick); ``mean_return`` / ``std_return``: the environment's rewards discounted
        with the domain's γ (gymnasium's mountain car pays −1 per step, not the paper's 1
        at the goal); ``success_rate``: for goal domains the fraction of episodes that
        terminated (reached the goal) before being truncated, for the cart-pole the
        fraction that did not terminate (fall) before the limit; ``mean_steps`` and
        ``steps``: steps taken.

    Raises
    ------
    ValueError
        For a bad ``episodes``, ``seed``, ``max_steps`` or ``batch``, an environment without a time
        limit and no ``max_steps``, ``batch > 1`` with a wrapper that records episodes, or
        an environment that does not match (see :func:`agent`).
    """
    episodes = v.positive_int(episodes, "episodes", high=None)
    seed = v.seed(seed)
    if max_steps is not None:
        max_steps = v.positive_int(max_steps, "max_steps", high=None)
    batch = v.positive_int(batch, "batch", high=None)
    act = agent(policy, env)
    if max_steps is None and not _has_time_limit(env):
        raise ValueError(
            "the environment has no time limit: wrap it in gymnasium.wrappers.TimeLimit "
            "(gymnasium.make adds one) or pass max_steps"
        )
    recording = _recording_wrappers(env) if batch > 1 else []
    if recording:
        raise ValueError(
            f"batch={batch} runs most episodes in copies of the environment, so its "
            f"{', '.join(recording)} wrapper would not see them; use batch=1 with it"
        )
    batch = min(batch, episodes)
    envs = [env] + [copy.deepcopy(env) for _ in range(batch - 1)]
    returns, rewards, lengths, successes = [], [], [], []
    # One torch thread for a policy that acts through torch: the states of a few dozen
    # episodes are far too few to share, and on a busy CPU the threads' hand-offs made
    # batch=20 1.6x slower than one episode at a time (benchmarks/agent_speed.py).
    with thread_policy(act.domain.device):
        for first in range(0, episodes, batch):
            group = _run_group(
                act, envs, range(first, min(first + batch, episodes)), seed, max_steps
            )
            returns += group.returns
            rewards += group.rewards
            lengths += group.lengths
            successes += group.successes
    r = np.asarray(returns, dtype=np.float64)
    episode_rewards = np.asarray(rewards, dtype=np.float64)
    return GymEvaluation(
        mean_return=float(r.mean()),
        std_return=float(r.std(ddof=1)) if episodes > 1 else 0.0,
        success_rate=float(np.mean(successes)),
        mean_steps=float(np.mean(lengths)),
        episodes=episodes,
        steps=int(np.sum(lengths)),
        mean_reward=float(episode_rewards.mean()),
        std_reward=float(episode_rewards.std()),
        episode_rewards=tuple(float(x) for x in rewards),
        env_id=act.env_id,
    )
