"""What one RCPI/DRCPI run is told: :class:`Config`, its checks and its groups.

``Config``'s defaults are the paper's; the library's own defaults per domain come from
:func:`torchdrcpi.api.domain_defaults`. A leaf: it imports no part of the algorithm.
"""

from __future__ import annotations

import dataclasses
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

from torchdrcpi import _validate as v
from torchdrcpi._choices import (
    ACCEPTANCE_RULES,
    ALGORITHMS,
    CRITIC_TARGETS,
    DEFAULT_EPSILON,
    DEFAULT_Z,
    DOMINANCE_RULES,
    KERNELS,
    OUT_OF_BOX_RULES,
    ROLLOUT_RULES,
)
from torchdrcpi._config_groups import (
    CriticSettings,
    EvaluationSettings,
    LabelSettings,
    LoopSettings,
    ProbeSettings,
    RolloutSettings,
    SVMSettings,
)

__all__ = [
    "ACCEPTANCE_RULES",
    "ALGORITHMS",
    "KERNELS",
    "ROLLOUT_RULES",
    "RULES",
    "Config",
    "CriticSettings",
    "EvaluationSettings",
    "LabelSettings",
    "LoopSettings",
    "ProbeSettings",
    "RolloutSettings",
    "SVMSettings",
    "config_fields",
    "field_letters",
    "field_meaning",
]


def _view(group: type) -> property:
    """A read-only view of a :class:`Config`: its fields of ``group``, as a ``group``."""
    names = [f.name for f in dataclasses.fields(group)]

    def get(config: Config) -> Any:
        return group(**{n: getattr(config, n) for n in names})

    return property(get, doc=group.__doc__)


def _field(default: Any, *, meaning: str = "", letter: str | None = None, kind: str = "") -> Any:
    """A :class:`Config` field: its default, its meaning, the paper's letter and the type
    as the docs write it (default: the annotation), in the field's metadata."""
    metadata = {"meaning": meaning, "kind": kind}
    if letter is not None:
        metadata["letter"] = letter
    return dataclasses.field(default=default, metadata=metadata)


@dataclass(frozen=True)
class Config:
    """Parameters of one RCPI/DRCPI run; defaults are the paper's.

    Flat keywords (``Config(kernel="poly", n_rollouts=20)``) are the whole interface;
    every value is checked once, here, by the rules of :data:`RULES` (an invalid one
    raises a ``ValueError`` naming it), and NumPy integers become ``int``. The fields
    also fall into groups, each a read-only view returning a small frozen dataclass:
    ``config.loop`` (:class:`LoopSettings`: the algorithm, its attempts and stopping),
    ``config.svm`` (:class:`SVMSettings`), ``config.rollout`` (:class:`RolloutSettings`:
    how Q̂ is estimated), ``config.labels`` (:class:`LabelSettings`: the dominance
    rule), ``config.probes`` (:class:`ProbeSettings`) and ``config.evaluation``
    (:class:`EvaluationSettings`: perf(π)).
    """

    # Every field says its meaning (and the paper's letter, where it has one) in its
    # metadata: the docstring's Attributes section and the command line's listing are both
    # made from it (see _attributes_section below the class).

    algorithm: str = _field("drcpi", kind='{"rcpi", "drcpi"}')
    kernel: str = _field("rbf", kind='{"rbf", "poly"}')
    attempts: int = _field(
        4,
        letter="L",
        meaning="L, improvement attempts per iteration.",
    )
    n_rollouts: int = _field(
        50,
        letter="K",
        meaning=(
            'K, rollouts per (state, action) (with ``rollouts="adaptive"``, the most; see '
            "``rollouts``)."
        ),
    )
    horizon: int = _field(
        100,
        letter="H",
        meaning="H, transitions per rollout.",
    )
    epsilon: float = _field(
        DEFAULT_EPSILON,
        meaning=(
            "ε of the relative dominance rule: an action is dominated when its Q̂ is more "
            "than ε·abs(Q̂*) below the best one's; a fraction, in [0, 1]."
        ),
    )
    dominance: str = _field(
        "relative",
        kind='{"relative", "statistical"}',
        meaning='See :mod:`torchdrcpi.dominance`; ``"relative"`` is the paper\'s.',
    )
    dominance_z: float = _field(
        DEFAULT_Z,
        meaning="Standard errors of the statistical rule.",
    )
    acceptance: str = _field(
        "return",
        kind='{"return", "success", "robust"}',
        meaning=(
            'perf(π): ``"return"`` compares the mean discounted return from D (the paper); '
            '``"success"`` compares the success rate first, then (goal domains) fewer steps '
            'to the goal, then the return. ``"robust"`` runs every acceptance episode '
            "twice, with the domain's noise and without it (the same initial states), and "
            "compares the worse of the two success rates first, then the mean return over "
            "both: a candidate is accepted only if it does not lose success where nothing "
            "shakes the system."
        ),
    )
    C: float = _field(
        10.0,
        meaning="SVM cost.",
    )
    kernel_gamma: float = _field(
        1.0,
        letter="beta",
        meaning="Kernel γ: the paper's β for RBF; 1 for POLY.",
    )
    degree: int = _field(
        4,
        letter="d",
        meaning="d, the POLY kernel's degree.",
    )
    coef0: float = _field(
        1.0,
        letter="r",
        meaning="r, the POLY kernel's constant term.",
    )
    n_uniform: int = _field(
        200,
        letter="U",
        meaning="U, uniform probe states.",
    )
    n_directed: int = _field(
        50,
        letter="M",
        meaning="M, directed probe states (DRCPI after the first iteration).",
    )
    max_iterations: int = _field(
        50,
        meaning="Guard on the number of policy improvements.",
    )
    evaluation_episodes: int = _field(
        100,
        meaning="Episodes from D for perf(π) and success.",
    )
    evaluation_steps: int = _field(
        3000,
        meaning="Their length (3000 steps): the success criterion.",
    )
    svm_tol: float = _field(
        0.001,
        meaning="Stopping tolerance of the dual solver.",
    )
    initial_resolution: int = _field(
        10,
        meaning="Grid cells per dimension of the random initial policy π0.",
    )
    out_of_box: str = _field(
        "clip",
        kind='{"clip", "redraw"}',
        meaning="What happens to directed samples outside the state box.",
    )
    batch_attempts: bool | str = _field(
        "auto",
        kind='bool or "auto"',
        meaning=(
            "``True`` runs the L attempts of an iteration as one batch (their rollouts, "
            "then all their candidates evaluated together) and accepts the first improving "
            "one in attempt order; ``False`` runs them one by one and stops at the accepted "
            "one. Both give the same policies, histories and counts; the batch spends extra "
            "work on the attempts after the accepted one (reported as speculative work) to "
            'save sequential evaluation loops. ``"auto"`` (default) batches the directed '
            "attempts of an iteration when their probe sets together are no larger than one "
            "uniform set (L·M ≤ U), and runs uniform and recovery attempts one by one."
        ),
    )
    rollouts: str = _field(
        "fixed",
        kind='{"fixed", "adaptive"}',
        meaning=(
            '``"fixed"`` (the paper\'s): K rollouts per (state, action). ``"adaptive"``: '
            "rollouts in rounds of ``round_size``; a state leaves the pool once its labels "
            "are decided at confidence 1 − ``confidence_delta`` (one action better than the "
            "others by the dominance margin, or all within it) or its K (``n_rollouts``) "
            "are spent; undecided states give no data (see "
            ":func:`torchdrcpi.dominance.sequential_decision`). K is rounded up to whole "
            "rounds: with the default ``round_size`` of 10, ``n_rollouts=5`` spends up to "
            "10 rollouts per (state, action), as 10 does."
        ),
    )
    crn: bool = _field(
        False,
        meaning=(
            "Common random numbers across actions: rollout k of every action from a state "
            "shares its noise sequence (and adaptive allocation then uses paired bounds)."
        ),
    )
    round_size: int = _field(
        10,
        meaning="Rollouts per (state, action) in one adaptive round.",
    )
    confidence_delta: float = _field(
        0.05,
        meaning="δ of adaptive allocation, per state, union bound over rounds and actions.",
    )
    tie_resolution: float = _field(
        0.01,
        meaning=(
            "Adaptive allocation counts gaps below ``tie_resolution·|Q*|`` as ties; a "
            "fraction, in [0, 1]."
        ),
    )
    recovery_attempts: int = _field(
        0,
        meaning=(
            "DRCPI after π0: the last ``recovery_attempts`` of the L attempts of an "
            "iteration probe U uniform states instead of M directed ones. They only run "
            "once the directed attempts before them failed, so they cost nothing while "
            "directed probes keep improving the policy; 0 is the paper's DRCPI."
        ),
    )
    restarts: int = _field(
        0,
        meaning=(
            "A budget of extra attempts for the whole run: when all attempts of an "
            "iteration failed while π_k is still poor (its success, the worse of noisy and "
            'noise-free under ``acceptance="robust"``, below ``restart_below``), further '
            "attempts with U uniform probes run one by one, until one improves or the "
            "budget is spent, instead of stopping there. 0 is the paper's stopping rule."
        ),
    )
    restart_below: float = _field(
        0.9,
        meaning="The success rate under which a failed iteration may spend the restart budget.",
    )
    noise_free_fraction: float = _field(
        0.0,
        meaning=(
            "In [0, 1): of the K rollouts of every (state, action) (of every round of "
            "``round_size``, with adaptive allocation), the first ⌊fraction · K⌋ run "
            "without control noise, so the estimates also see the noise-free dynamics; 0 is "
            "the paper's."
        ),
    )
    preserve_policy: bool = _field(
        False,
        meaning=(
            "After π0, probe states where no action dominates become examples of π_k's own "
            "action (see :func:`torchdrcpi.dominance.preserve_policy`): a candidate departs "
            "from π_k only where the rollouts showed a better action. False is the paper's."
        ),
    )
    keep_improving: bool = _field(
        False,
        meaning=(
            "Also spend the restart budget on failed iterations while π_k already succeeds "
            "(at or above ``restart_below``), so that a policy that reaches the goal keeps "
            "improving its return (its time to the goal) instead of stopping at its first "
            "success. False is the paper's."
        ),
    )
    success_steps: int | None = _field(
        None,
        kind="int or None",
        meaning=(
            "A stricter success criterion than ``evaluation_steps`` (at most it): a goal "
            "domain's episode succeeds if it reaches the goal within ``success_steps`` "
            "steps (the last one included, as gymnasium's time limit counts it); a survival "
            "domain's if it does not fail during them. The episodes still run "
            "``evaluation_steps`` steps, so the return keeps ranking policies that are "
            "late. None (the paper's): success is reaching the goal in fewer than "
            "``evaluation_steps`` steps."
        ),
    )
    visited_fraction: float = _field(
        0.0,
        meaning=(
            "In [0, 1]: after π0, this fraction of every set of U uniform probes (the "
            "uniform attempts of RCPI, and DRCPI's recovery and restart attempts) is drawn "
            "instead from the states π_k visits in ``evaluation_episodes`` episodes from D "
            "(under the domain's noise, at most ``evaluation_steps`` long; see "
            ":func:`torchdrcpi.episodes.visited_states`), so that the rollouts improve the "
            "policy where it acts from D rather than anywhere in the state box. 0 is the "
            "paper's."
        ),
    )
    first_action_steps: int = _field(
        1,
        meaning=(
            "In [1, ``horizon``]: every rollout from a probe state takes the action under "
            "test for this many transitions, then follows π_k, so Q̂ compares holding each "
            "action for a while. 1 is the paper's (the action for one step); more lets a "
            "label see a change that one step cannot make, e.g. swinging the other way "
            "first."
        ),
    )
    best_of: int = _field(
        1,
        meaning=(
            "Independent runs of the whole loop, each from its own π0. Run 0 is the seed's "
            "own run (the run of ``best_of=1``); run r > 0 runs from a seed derived from "
            "the seed and r. The fit keeps the run whose final policy scores best under "
            "``acceptance`` on one shared set of ``evaluation_episodes`` episodes from D (a "
            "stream of their own), and counts the other runs' work too. A run can end in a "
            "local optimum (e.g. a mountain-car policy that swings once more than it needs "
            "to from part of the starts); that every run does is less likely. Progress "
            "reports every run's attempts in turn (printed lines start with ``run r/n``). 1 "
            "is the paper's."
        ),
    )

    critic: bool = _field(
        False,
        meaning=(
            "A critic for the rollouts (DPI-Critic): every iteration fits V̂ of π_k by ridge "
            "regression (:func:`torchdrcpi.critic.fit_value`) on the returns of "
            "``critic_starts`` episodes of π_k (``critic_horizon`` steps long, from the "
            "states ``critic_targets`` says), and every rollout runs ``critic_steps`` "
            "transitions and adds γ^m V̂(s_m) (0 at a terminal). Their transitions count in "
            "the first attempt's ``simulation_steps``. False is the paper's."
        ),
    )
    critic_steps: int = _field(
        20,
        meaning="m, in [1, ``horizon``]: the rollouts' length when ``critic`` is on.",
    )
    critic_targets: str = _field(
        "box",
        meaning=(
            'Where the critic\'s targets come from: ``"box"``, the returns of '
            "``critic_starts`` episodes of π_k from states uniform in the box; "
            '``"visited"``, the states ``critic_starts`` episodes of π_k from D are in '
            "every ``critic_steps`` steps (in the first half of ``critic_horizon``), with "
            "their returns to go (:func:`torchdrcpi.critic.visited_targets`): the states "
            'the rollouts from visited probes end in; ``"both"``, the two sets together '
            "(twice the episodes) in one fit."
        ),
    )
    critic_starts: int = _field(
        1000, meaning="The episodes of π_k whose returns train the critic, per iteration."
    )
    critic_horizon: int | None = _field(
        None,
        meaning=(
            "Their length; None: ``evaluation_steps``. A state's target is its return "
            "within this many steps."
        ),
    )
    critic_landmarks: int = _field(
        500, meaning="The landmarks of the critic's kernel features (at most the targets)."
    )
    critic_gamma: float = _field(
        2.0, meaning="The width γ of the critic's RBF features, on the states scaled to [−1, 1]."
    )
    critic_ridge: float = _field(1e-3, meaning="The critic's ridge regularisation.")

    loop = _view(LoopSettings)
    svm = _view(SVMSettings)
    rollout = _view(RolloutSettings)
    labels = _view(LabelSettings)
    probes = _view(ProbeSettings)
    evaluation = _view(EvaluationSettings)
    critic_settings = _view(CriticSettings)

    def __post_init__(self) -> None:
        # an invalid value raises v.InvalidArgument (a ValueError) naming its field
        for name, rule in RULES.items():
            # kept as the rule gives it (a Python int, float or bool for numpy's): one
            # type downstream, and JSON in records and result files
            object.__setattr__(self, name, rule(getattr(self, name), name))
        v.integer(self.recovery_attempts, "recovery_attempts", low=0, high=self.attempts)
        v.integer(self.first_action_steps, "first_action_steps", low=1, high=self.horizon)
        if self.success_steps is not None:
            v.integer(self.success_steps, "success_steps", low=1, high=self.evaluation_steps)
        if self.critic:  # the rollouts' length then: within the horizon
            v.integer(self.critic_steps, "critic_steps", low=1, high=self.horizon)
        if self.dominance == "statistical" and self.n_rollouts < 2:
            raise v.InvalidArgument("dominance='statistical' needs n_rollouts >= 2", "n_rollouts")


def _attributes_section() -> str:
    """``Config``'s numpydoc Attributes section, made from the fields' metadata."""
    lines = ["", "", "    Attributes", "    ----------"]
    for f in dataclasses.fields(Config):
        lines.append(f"    {f.name} : {f.metadata['kind'] or f.type}")
        if f.metadata["meaning"]:
            lines += textwrap.wrap(
                f.metadata["meaning"],
                88,
                initial_indent=" " * 8,
                subsequent_indent=" " * 8,
                break_on_hyphens=False,
                break_long_words=False,
            )
    return "\n".join(lines) + "\n"


Config.__doc__ = (Config.__doc__ or "").rstrip() + _attributes_section()


def _choice(allowed: tuple) -> Callable[[Any, str], Any]:
    return partial(v.one_of, allowed=allowed)


def _number(**bounds: Any) -> Callable[[Any, str], float]:
    return partial(v.real, **bounds)


def _optional(rule: Callable[[Any, str], Any]) -> Callable[[Any, str], Any]:
    def check(value: Any, name: str) -> Any:
        return None if value is None else rule(value, name)

    return check


_POSITIVE = _number(low=0.0, low_open=True)
_NON_NEGATIVE = _number(low=0.0)

#: The rule each :class:`Config` field must pass, in the ``_validate`` vocabulary:
#: ``rule(value, name)`` raises a ``ValueError`` ("<name> must be <rule>, got <value>").
#: ``recovery_attempts`` must also be at most ``attempts``, ``success_steps`` (when not
#: None) at most ``evaluation_steps``, ``first_action_steps`` at most ``horizon``, and the
#: statistical dominance rule needs ``n_rollouts >= 2``.
#:
#: :meta hide-value:
RULES: dict[str, Callable[[Any, str], Any]] = {
    "algorithm": _choice(ALGORITHMS),
    "kernel": _choice(KERNELS),
    "attempts": v.positive_int,
    "n_rollouts": v.positive_int,
    "horizon": v.positive_int,
    "epsilon": v.probability,  # a fraction of |Q*|
    "dominance": _choice(DOMINANCE_RULES),
    "dominance_z": _NON_NEGATIVE,
    "acceptance": _choice(ACCEPTANCE_RULES),
    "C": _POSITIVE,
    "kernel_gamma": _POSITIVE,
    "degree": v.positive_int,
    "coef0": v.real,
    "n_uniform": v.positive_int,
    "n_directed": v.positive_int,
    "max_iterations": v.positive_int,
    "evaluation_episodes": v.positive_int,
    "evaluation_steps": v.positive_int,
    "svm_tol": _POSITIVE,
    "initial_resolution": v.positive_int,
    "out_of_box": _choice(OUT_OF_BOX_RULES),
    "batch_attempts": _choice((True, False, "auto")),
    "rollouts": _choice(ROLLOUT_RULES),
    "crn": v.boolean,
    "round_size": v.positive_int,
    "confidence_delta": partial(v.probability, open_ends=True),
    "tie_resolution": v.probability,  # a fraction of |Q*|
    "recovery_attempts": v.non_negative_int,
    "restarts": partial(v.non_negative_int, high=None),
    "restart_below": v.probability,
    "noise_free_fraction": _number(low=0.0, high=1.0, high_open=True),
    "preserve_policy": v.boolean,
    "keep_improving": v.boolean,
    "success_steps": _optional(v.positive_int),
    "visited_fraction": v.probability,
    "first_action_steps": v.positive_int,
    "best_of": v.positive_int,
    "critic": v.boolean,
    "critic_steps": v.positive_int,
    "critic_targets": _choice(CRITIC_TARGETS),
    "critic_starts": v.positive_int,
    "critic_horizon": _optional(v.positive_int),
    "critic_landmarks": v.positive_int,
    "critic_gamma": _POSITIVE,
    "critic_ridge": _POSITIVE,
}


def config_fields() -> tuple[str, ...]:
    """Names of the :class:`Config` fields.

    Returns
    -------
    tuple of str
    """
    return tuple(f.name for f in dataclasses.fields(Config))


def field_letters() -> dict[str, str]:
    """The paper's letters of the :class:`Config` fields that have one.

    Returns
    -------
    dict of str to str
        Letter -> field name, e.g. ``"K"`` -> ``"n_rollouts"``.
    """
    return {
        f.metadata["letter"]: f.name for f in dataclasses.fields(Config) if "letter" in f.metadata
    }


def field_meaning(name: str) -> str:
    """The meaning of the :class:`Config` field ``name`` (its docstring text).

    Parameters
    ----------
    name : str
        A field name.

    Returns
    -------
    str
        One paragraph, in reStructuredText markup; empty for ``algorithm`` and ``kernel``.
    """
    return {f.name: f.metadata["meaning"] for f in dataclasses.fields(Config)}[name]
