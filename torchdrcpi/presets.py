"""Every default a fit starts from, in one registry, and how a call's settings resolve.

Three recipes sit on top of :class:`~torchdrcpi.config.Config`'s field defaults (the
paper's common ones):

- the paper's recipe per domain (:data:`PAPER`): what ``recipe="paper"`` uses;
- the library's recipe: :data:`LIBRARY_DEFAULTS` on every domain, then the measured
  per-domain, per-algorithm departures of :data:`RECOMMENDED`;
- the settings of each gymnasium id (:data:`GYM_SETTINGS`), explicit overrides on top
  of the library's recipe for the id's domain.

Every key is checked against ``Config``'s fields (and every value against its rule) when
this module is imported: a misspelt one raises then, not in a fit.
A user's domain class brings its own ``paper_settings`` and ``recommended_settings``
(see :class:`~torchdrcpi.domains.Domain`); the built-in ones have theirs here.

>>> from torchdrcpi import presets
>>> presets.domain_defaults("pendulum", "rcpi", "paper")
{'degree': 2}
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._choices import ALGORITHMS
from torchdrcpi._names import did_you_mean, unknown_domain_message
from torchdrcpi.config import RULES, Config, config_fields, field_letters

if TYPE_CHECKING:
    from torchdrcpi.domains import Domain
    from torchdrcpi.domains.gym_ids import GymTask

__all__ = [
    "GYM_SETTINGS",
    "LIBRARY_DEFAULTS",
    "PAPER",
    "PAPER_ALIASES",
    "RECIPES",
    "RECOMMENDED",
    "did_you_mean",
    "domain_defaults",
    "field_name",
    "resolve_config",
    "unknown_domain_message",
    "with_task_settings",
]

RECIPES = ("library", "paper")

#: The paper's settings per built-in domain, by field name, on top of ``Config``'s.
PAPER: dict[str, dict[str, Any]] = {
    "mountain_car": {"degree": 4},
    "pendulum": {"degree": 2},
    "acrobot": {"degree": 4, "n_uniform": 800, "n_directed": 100},
    "cartpole": {},
    "pendulum_swingup": {},
    "mountain_car_continuous": {},
}

# Where the library's defaults depart from the paper on every domain (each measured:
# docs/beyond_the_paper.md, docs/results.md); ``recipe="paper"`` drops them.
# - acceptance "robust": a candidate is judged with and without the control noise on the
#   same episodes, and must not lose success on the worse of the two;
# - restarts: a failed iteration of a still-poor policy (success under 95%, the worse of
#   the two) tries further uniform attempts, up to 8 in a run, instead of stopping.
LIBRARY_DEFAULTS: dict[str, Any] = {"acceptance": "robust", "restarts": 8, "restart_below": 0.95}

#: The library's measured departures per built-in domain: ``{"all": {...}, "drcpi": {...},
#: "rcpi": {...}}`` (each optional), on top of the paper's and :data:`LIBRARY_DEFAULTS`.
RECOMMENDED: dict[str, dict[str, dict[str, Any]]] = {
    # DRCPI: adaptive allocation with common random numbers and one recovery attempt per
    # directed iteration (no stuck seeds, 0.4–0.6× the rollout transitions); 2 of every
    # 10 rollouts noise-free, so Q̂ sees where the car would orbit without the noise
    "mountain_car": {
        "drcpi": {
            "rollouts": "adaptive",
            "crn": True,
            "recovery_attempts": 1,
            "noise_free_fraction": 0.2,
        },
    },
    # the relative rule gets a few dozen examples from 800 probes (every Q̂ ≈ −43): the
    # statistical rule; DRCPI as on mountain car, with 1 of every 10 rollouts noise-free
    "acrobot": {
        "all": {"dominance": "statistical"},
        "drcpi": {
            "rollouts": "adaptive",
            "crn": True,
            "recovery_attempts": 1,
            "noise_free_fraction": 0.1,
        },
    },
}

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
# - Pendulum-v1 never terminates: every episode "succeeds" and the return decides. The
#   relative rule labels almost no probe (every Q̂ is near the same large negative value):
#   the statistical rule and improving on after success did better on the tuning seeds.
#   The swing-up policy is a few thin bands of the (θ, θ̇) box: an SVM trained on exact
#   labels needs about 1000 states to score -140 in gymnasium (-190 from 200), hence
#   1000 uniform probes and a narrower RBF (kernel_gamma 30). A run can still settle on a
#   policy that leaves some starts hanging, so the fit keeps the better of two (best_of).
# - MountainCarContinuous-v0: two forces ±0.5 (gym_ids; the penalty 0.1 u² a step makes a
#   weaker push that takes more steps pay less) and MountainCar-v0's recipe, success
#   counted within gymnasium's 999 steps: with 10 rollouts per pair and no more, 6 of 10
#   held-out seeds never left a first policy that does not reach the goal. 500-step
#   rollouts: a policy that swings once more than it needs takes ~440 steps from the
#   bottom, where every 300-step rollout ties, and a fit could stop there.
#   Measured in docs/gymnasium.md.
#: The fit settings of each gymnasium id of :mod:`torchdrcpi.domains.gym_ids` (besides the
#: episode limit, which sets ``evaluation_steps``).
_MOUNTAIN_CAR_V0: dict[str, Any] = {
    "n_rollouts": 20,
    "evaluation_steps": 3000,
    "success_steps": 200,
    "dominance": "statistical",
    "kernel_gamma": 10.0,
    "n_uniform": 500,
    "keep_improving": True,
    "restarts": 16,
    "best_of": 2,
}
GYM_SETTINGS: dict[str, dict[str, Any]] = {
    "MountainCar-v0": _MOUNTAIN_CAR_V0,
    "Acrobot-v1": {"keep_improving": True, "restarts": 16, "visited_fraction": 1.0},
    "CartPole-v1": {"horizon": 300, "attempts": 10, "n_uniform": 500, "n_rollouts": 5},
    "Pendulum-v1": {
        "n_rollouts": 10,
        "dominance": "statistical",
        "kernel_gamma": 30.0,
        "n_uniform": 1000,
        "keep_improving": True,
        "restarts": 16,
        "best_of": 2,
    },
    # MountainCar-v0's recipe, success counted within gymnasium's 999 steps
    "MountainCarContinuous-v0": {"horizon": 500, **_MOUNTAIN_CAR_V0, "success_steps": 999},
}

#: The paper's letters, accepted as aliases of the field names (from ``Config``'s metadata).
PAPER_ALIASES: dict[str, str] = field_letters()


def _check(settings: Mapping[str, Any], where: str) -> None:
    """Raise ``ValueError`` unless every key of ``settings`` is a ``Config`` field (other
    than the algorithm and kernel) and its value passes the field's rule."""
    fields = set(config_fields()) - {"algorithm", "kernel"}
    for key, value in settings.items():
        if key not in fields:
            raise ValueError(f"{where}: {key!r} is not a Config field")
        RULES[key](value, f"{where}[{key!r}]")


# The built-in domain classes, whose settings this registry holds.
_BUILTIN_NAMES: dict[type, str] = {
    cls: cls.name
    for cls in (
        domains.MountainCar,
        domains.Pendulum,
        domains.Acrobot,
        domains.CartPole,
        domains.PendulumSwingUp,
        domains.MountainCarContinuous,
    )
}


def _check_registry() -> None:
    builtin = set(_BUILTIN_NAMES.values())
    for table in (PAPER, RECOMMENDED):
        for name in set(table) - builtin:
            raise ValueError(f"{name!r} is not a built-in domain")
    _check(LIBRARY_DEFAULTS, "LIBRARY_DEFAULTS")
    for name, settings in PAPER.items():
        _check(settings, f"PAPER[{name!r}]")
    for name, by_algorithm in RECOMMENDED.items():
        for algorithm, settings in by_algorithm.items():
            if algorithm not in ("all", "rcpi", "drcpi"):
                raise ValueError(f"RECOMMENDED[{name!r}]: unknown algorithm {algorithm!r}")
            _check(settings, f"RECOMMENDED[{name!r}][{algorithm!r}]")
    for gym_id, settings in GYM_SETTINGS.items():
        _check(settings, f"GYM_SETTINGS[{gym_id!r}]")


_check_registry()


def field_name(key: str) -> str:
    """The ``Config`` field a setting's key names: the field of a paper letter, else the key.

    Parameters
    ----------
    key : str
        A field name or the paper's letter (``"K"``).

    Returns
    -------
    str
        The field name (``"n_rollouts"``); any other key unchanged.
    """
    return PAPER_ALIASES.get(key, key)


def _declared(cls: type, attribute: str) -> Mapping[str, Any]:
    """A domain class's ``paper_settings`` or ``recommended_settings``: the nearest in its
    bases of a class's own attribute (a user's domain) or a built-in's registry entry."""
    table: Mapping[str, Any] = PAPER if attribute == "paper_settings" else RECOMMENDED
    for klass in cls.__mro__:
        if attribute in vars(klass):
            return vars(klass)[attribute]
        # the registry's entry is the built-in class's, not that of any class of its name
        if klass in _BUILTIN_NAMES:
            return table.get(_BUILTIN_NAMES[klass], {})
    return {}


def domain_defaults(
    domain: str | Domain | type[Domain], algorithm: str, recipe: str = "library"
) -> dict:
    """The defaults ``fit`` uses for a domain: the paper's, plus the library's departures.

    Parameters
    ----------
    domain : str, Domain or Domain subclass
        A registered name, or the domain: a built-in's settings are in this registry, a
        user's domain class may declare ``paper_settings`` and ``recommended_settings``.
    algorithm : {"rcpi", "drcpi"}
    recipe : {"library", "paper"}
        ``"paper"`` gives the paper's parameters only.

    Returns
    -------
    dict
        :class:`~torchdrcpi.config.Config` field values.
    """
    if recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; allowed: {RECIPES}")
    # checked before it keys the recommended settings (a list there is "unhashable")
    algorithm = v.one_of(algorithm, "algorithm", ALGORITHMS)
    cls = domains.domain_class(domain) if isinstance(domain, str) else domain
    if not isinstance(cls, type):
        cls = type(cls)
    out = dict(_declared(cls, "paper_settings"))
    if recipe == "library":
        recommended = _declared(cls, "recommended_settings")
        out.update(LIBRARY_DEFAULTS)
        out.update(recommended.get("all", {}))
        out.update(recommended.get(algorithm, {}))
    return out


def resolve_config(
    domain: str | Domain | type[Domain], algorithm: str, kernel: str, params: dict
) -> Config:
    """The defaults for ``domain`` (:func:`domain_defaults`), overridden by ``params``.

    Parameters
    ----------
    domain : str, Domain or Domain subclass
        Selects the per-domain defaults (a registered name, or the domain itself).
    algorithm : {"drcpi", "rcpi"}
        The algorithm.
    kernel : {"rbf", "poly"}
        The SVM kernel.
    params : dict
        :class:`~torchdrcpi.config.Config` fields or the paper's letters, and
        optionally ``recipe`` (``"library"`` or ``"paper"``).

    Returns
    -------
    Config

    Raises
    ------
    ValueError
        For an unknown parameter or one given twice (by name and by alias).
    """
    params = dict(params)
    recipe = params.pop("recipe", "library")
    fields = set(config_fields()) - {"algorithm", "kernel"}
    given: dict[str, Any] = {}
    for key, value in params.items():
        name = field_name(key)
        if name not in fields:
            names = sorted(fields | set(PAPER_ALIASES) | {"recipe"})
            raise ValueError(
                f"unknown parameter {key!r}{did_you_mean(key, names)} (allowed: "
                f"{', '.join(names)}; each one's meaning: torchdrcpi params)"
            )
        if name in given:
            raise ValueError(f"parameter {name!r} given twice (as {key!r} and its alias)")
        given[name] = value
    merged = {**domain_defaults(domain, algorithm, recipe), **given}
    return Config(algorithm=algorithm, kernel=kernel, **merged)


def task_defaults(task: GymTask, given: Mapping[str, Any]) -> dict[str, Any]:
    """A gymnasium id's settings that a call does not set itself.

    A caller who shortens ``evaluation_steps`` below the task's ``success_steps`` (and
    gives none) gets the plain criterion of its shorter episodes, not a refusal.

    Parameters
    ----------
    task : GymTask
        The id's entry of :mod:`torchdrcpi.domains.gym_ids`.
    given : dict
        The caller's settings, by :class:`~torchdrcpi.config.Config` field name.

    Returns
    -------
    dict
        ``evaluation_steps`` (the episode limit) and :data:`GYM_SETTINGS` of the id, less
        the names in ``given``.
    """
    settings = {"evaluation_steps": task.max_episode_steps, **GYM_SETTINGS[task.gym_id]}
    out = {k: v for k, v in settings.items() if k not in given}
    steps = _integer(given.get("evaluation_steps"))
    if steps is not None and steps < out.get("success_steps", steps):
        del out["success_steps"]
    return out


def _integer(value: Any) -> int | None:
    """``value`` as an int if it is any integer, else None (Config refuses it later, in its
    own words)."""
    try:
        return v.integer(value, "evaluation_steps", high=None)
    except v.InvalidArgument:
        return None


def with_task_settings(task: GymTask, params: dict[str, Any]) -> dict[str, Any]:
    """A call's settings on top of a gymnasium id's (the call's win, by name or letter).

    Parameters
    ----------
    task : GymTask
        The id's entry of :mod:`torchdrcpi.domains.gym_ids`.
    params : dict
        The caller's settings, as given (field names or the paper's letters).

    Returns
    -------
    dict
        ``params`` plus the task's settings the caller did not give.

    Raises
    ------
    ValueError
        ``recipe="paper"`` in ``params``: the task's settings are departures from it.
    """
    given = {field_name(k): v for k, v in params.items()}
    if given.get("recipe") == "paper":  # the id's settings are departures themselves
        dynamics = ", ".join(f"{k!r}: {v!r}" for k, v in task.domain_params if k != "noise_std")
        raise ValueError(
            f"recipe='paper' does not apply to the gymnasium id {task.gym_id!r}: its settings "
            "depart from the paper's recipe (see the gymnasium page); for the paper's recipe "
            f"on its dynamics fit the domain by name: fit({task.domain!r}, recipe='paper'"
            + (f", domain_params={{{dynamics}}})" if dynamics else ")")
        )
    return {**task_defaults(task, given), **params}
