"""Config's choice and boolean fields: numpy values stored as Python ones, and choices that
cannot be hashed (a list where a name belongs) refused naming the parameter."""

import json

import numpy as np
import pytest
import torch

import torchdrcpi
import torchdrcpi.presets
from torchdrcpi import _validate as v
from torchdrcpi import experiments
from torchdrcpi.config import RULES, Config

# the fields whose rule is a choice or a boolean, with a numpy value of an allowed choice
NUMPY_CHOICES = {
    "algorithm": np.str_("rcpi"),
    "kernel": np.str_("poly"),
    "dominance": np.str_("statistical"),
    "batch_attempts": np.bool_(True),
    "crn": np.bool_(False),
    "preserve_policy": np.bool_(True),
    "keep_improving": np.bool_(False),
}


@pytest.mark.parametrize("name", sorted(NUMPY_CHOICES))
def test_a_numpy_choice_or_boolean_is_stored_as_a_python_value(name):
    config = Config(**{name: NUMPY_CHOICES[name]})
    stored = getattr(config, name)
    assert type(stored) in (bool, str), (name, type(stored))
    assert stored == NUMPY_CHOICES[name]


def test_every_field_of_a_numpy_config_is_a_python_value_and_json():
    config = Config(
        batch_attempts=np.bool_(False),
        out_of_box=np.str_(Config().out_of_box),
        rollouts=np.str_(Config().rollouts),
        acceptance=np.str_(Config().acceptance),
        attempts=np.int64(3),
        C=np.float32(2.0),
    )
    for name in RULES:
        value = getattr(config, name)
        assert value is None or type(value) in (bool, int, float, str), (name, type(value))
    json.dumps(vars(config))


def test_one_of_returns_the_allowed_value_not_the_numpy_one():
    assert type(v.one_of(np.bool_(True), "flag", (True, False, "auto"))) is bool
    assert type(v.one_of(np.str_("auto"), "flag", (True, False, "auto"))) is str
    with pytest.raises(v.InvalidArgument, match="flag must be one of"):
        v.one_of(1, "flag", (True, False, "auto"))  # an int is not a bool here


def test_a_fit_with_a_numpy_bool_saves_its_result(tmp_path):
    result = torchdrcpi.fit(
        "pendulum",
        progress=False,
        batch_attempts=np.bool_(True),
        K=2,
        U=20,
        L=1,
        max_iterations=1,
        evaluation_episodes=5,
        evaluation_steps=50,
    )
    result.save(tmp_path / "result.json")
    assert torchdrcpi.load_result(tmp_path / "result.json").config.batch_attempts is True


UNHASHABLE = ["rcpi"]


def test_an_unhashable_algorithm_is_refused_naming_it():
    with pytest.raises(v.InvalidArgument, match=r"algorithm must be one of \('rcpi', 'drcpi'\)"):
        torchdrcpi.fit("pendulum", algorithm=UNHASHABLE, progress=False)
    with pytest.raises(v.InvalidArgument, match="algorithm must be one of"):
        torchdrcpi.presets.domain_defaults("pendulum", UNHASHABLE)


def test_an_unhashable_dtype_name_is_unknown_not_a_hashing_error():
    assert ["float32"] not in v.FLOAT_DTYPES
    assert "float32" in v.FLOAT_DTYPES and v.FLOAT_DTYPES["float64"] is torch.float64


def test_an_unhashable_sweep_dtype_is_refused_naming_it():
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    with pytest.raises(ValueError, match=r"dtype must be one of \('float32', 'float64'\)"):
        experiments.sweep(jobs, params={"dtype": ["float32"]}, progress=False)
