"""Domain parameters refused before any work, naming the parameter and what is allowed:
``substeps`` beyond its maximum, integers beyond float range and magnitudes whose physics or
box widths overflow."""

import dataclasses
import time

import pytest
import torch

import torchdrcpi
from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi.domains import base

CONTINUOUS = ["pendulum", "acrobot"]


def _float_fields(name):
    params = domains.domain_class(name).params_class
    return [f.name for f in dataclasses.fields(params) if f.type in (float, "float")]


FLOAT_PARAMS = [(name, field) for name in domains.available() for field in _float_fields(name)]


@pytest.mark.xdist_group("timing")  # times itself: kept apart from the other timed tests
@pytest.mark.parametrize("name", CONTINUOUS)
@pytest.mark.parametrize("substeps", [2**63 - 1, 10**6, base.MAX_SUBSTEPS + 1])
def test_substeps_beyond_the_maximum_are_refused_at_once(name, substeps):
    t0 = time.perf_counter()
    with pytest.raises(v.InvalidArgument, match=r"substeps must be an integer in \[1, 1000\]"):
        domains.make(name, substeps=substeps)
    assert time.perf_counter() - t0 < 1.0


def test_substeps_up_to_the_maximum_are_accepted():
    assert base.MAX_SUBSTEPS == 1000
    assert domains.make("acrobot", substeps=base.MAX_SUBSTEPS).params.substeps == 1000


def test_a_gym_id_with_endless_substeps_is_refused_before_the_fit():
    with pytest.raises(ValueError, match=r"substeps must be an integer in \[1, 1000\]"):
        torchdrcpi.fit("Acrobot-v1", domain_params={"substeps": 2**63 - 1}, progress=False)


@pytest.mark.parametrize(("name", "field"), FLOAT_PARAMS)
@pytest.mark.parametrize("value", [10**30, 10**400, 1e308, -1e308, 1e200])
def test_a_float_parameter_beyond_the_maximum_magnitude_is_refused_naming_it(name, field, value):
    cls = domains.domain_class(name).params_class.__name__
    with pytest.raises(v.InvalidArgument, match=rf"{cls}\.{field} must be a finite number in"):
        domains.make(name, **{field: value})


def test_the_message_of_a_huge_integer_does_not_print_it():
    with pytest.raises(v.InvalidArgument, match="about 5001 digits") as caught:
        domains.make("pendulum", force=10**5000)
    assert caught.value.name == "PendulumParams.force" and len(str(caught.value)) < 300
    with pytest.raises(v.InvalidArgument, match="about 5001 digits"):
        v.integer(10**5000, "n")


@pytest.mark.parametrize(("name", "field"), FLOAT_PARAMS)
def test_every_float_parameter_at_the_maximum_magnitude_steps_finitely_or_is_refused(name, field):
    """The bound keeps the built-in physics finite from any state of the box: each float
    parameter at ±MAX_PARAMETER either builds a domain whose steps stay finite or is refused
    by its domain's own rule (a range it must lie in)."""
    g = torch.Generator().manual_seed(0)
    for value in (base.MAX_PARAMETER, -base.MAX_PARAMETER):
        try:
            env = domains.make(name, **{field: value})
        except ValueError:
            continue
        states = torch.cat([env.sample_uniform(200, g), env.sample_initial(50, g)])
        assert bool(torch.isfinite(env.scale(states)).all())
        for a in range(env.n_actions):
            env.step(states, torch.full((250,), a), g)  # raises if the physics overflowed


class _Wide(domains.Pendulum):
    """A pendulum whose θ̇ box is finite but as wide as the dtype allows."""

    def __init__(self, **kw):
        super().__init__(**kw)
        big = torch.finfo(self.dtype).max
        self.state_low, self.state_high = self.tensor([-1.0, -big]), self.tensor([1.0, big])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_a_state_box_whose_width_overflows_is_refused_naming_the_variable(dtype):
    with pytest.raises(ValueError, match=r"finite width.*theta_dot"):
        _Wide(dtype=dtype)
