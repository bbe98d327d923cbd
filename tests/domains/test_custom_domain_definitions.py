"""A user's domain definition checked when it is built: its actions, its initial box against
its state box, and its parameters' ``gamma`` and ``noise_std``; each refusal names what is
wrong."""

from dataclasses import dataclass

import pytest
import torch

import torchdrcpi
from tests.walk import Walk, WalkParams
from torchdrcpi.domains import Domain


def _walk(**spaces):
    """A Walk whose ``__init__`` then sets the given spaces (tensors or lists)."""

    class Custom(Walk):
        def __init__(self, **kw):
            super().__init__(**kw)
            for key, value in spaces.items():
                setattr(self, key, None if value is None else self.tensor(value))

    return Custom


def test_the_walk_itself_is_accepted():
    env = Walk()
    assert env.initial_low.tolist() == [0.0] and env.n_actions == 2


@pytest.mark.parametrize(
    ("low", "high", "match"),
    [
        ([5.0], [6.0], r"initial box .* inside the state box .* x has initial \[5.0, 6.0\]"),
        ([-2.0], [0.0], r"inside the state box .* x has initial \[-2.0, 0.0\]"),
        ([0.5], [-0.5], r"initial_low <= initial_high .* x has initial \[0.5, -0.5\]"),
        ([0.0, 0.0], [0.0, 0.0], r"initial_low and initial_high must both have shape \[1\]"),
        ([float("nan")], [0.0], "finite"),
    ],
)
def test_an_initial_box_outside_or_inverted_is_refused(low, high, match):
    with pytest.raises(ValueError, match=match):
        _walk(initial_low=low, initial_high=high)()


def test_an_initial_box_given_by_one_bound_only_is_refused():
    with pytest.raises(ValueError, match="initial_low and initial_high must be set together"):
        _walk(initial_low=None)()


def test_a_fit_on_an_initial_box_outside_the_state_box_is_refused_before_any_work():
    with pytest.raises(ValueError, match="inside the state box"):
        torchdrcpi.fit(_walk(initial_low=[5.0], initial_high=[6.0])(), progress=False)


@pytest.mark.parametrize(
    ("actions", "match"),
    [
        ([], r"actions must be a 1-D tensor of at least one control value, got shape \[0\]"),
        ([[-1.0, 1.0]], r"actions must be a 1-D tensor .* got shape \[1, 2\]"),
        ([-1.0, float("inf")], "actions must be finite"),
    ],
)
def test_empty_two_dimensional_or_infinite_actions_are_refused(actions, match):
    with pytest.raises(ValueError, match=match):
        _walk(actions=actions)()


def test_a_domain_that_sets_no_actions_is_refused_naming_them():
    class NoActions(Domain):
        name = "no_actions"
        state_names = ("x",)
        params_class = WalkParams

        def __init__(self, **kw):
            super().__init__(**kw)
            self.state_low, self.state_high = self.tensor([-1.0]), self.tensor([1.0])

    with pytest.raises(ValueError, match=r"domain 'no_actions' sets no actions"):
        NoActions()


def test_integer_actions_are_refused_naming_the_dtype():
    class IntActions(Walk):
        def __init__(self, **kw):
            super().__init__(**kw)
            self.actions = torch.tensor([-1, 1])

    with pytest.raises(TypeError, match=r"actions must be .*float64.* got torch.int64"):
        IntActions()


@dataclass(frozen=True)
class _NoGamma:
    step: float = 0.25
    noise_std: float = 0.0


@dataclass(frozen=True)
class _BadGamma:
    noise_std: float = 0.0
    gamma: float = 2.0


@pytest.mark.parametrize(
    ("params_class", "match"),
    [
        (_NoGamma, r"_NoGamma has no field 'gamma'"),
        (_BadGamma, r"_BadGamma.gamma must be a finite number in \(0, 1\]"),
    ],
)
def test_parameters_without_a_valid_gamma_are_refused_at_construction(params_class, match):
    class Custom(Walk):
        pass

    Custom.params_class = params_class
    with pytest.raises(ValueError, match=match):
        Custom()


def test_parameters_that_are_not_a_dataclass_are_refused():
    class Plain:
        gamma = 0.9
        noise_std = 0.0

    class Custom(Walk):
        params_class = Plain

    with pytest.raises(TypeError, match="params_class must be a dataclass"):
        Custom()
