"""Config's numbers: NumPy values kept as Python ones, integers bounded by int64, horizons
bounded by what can be simulated."""

from __future__ import annotations

import numpy as np
import pytest

import torchdrcpi
from tests.sizes import TINY, TINY_SWEEP
from torchdrcpi import domains
from torchdrcpi.config import Config
from torchdrcpi.policies import RandomGridPolicy

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_numpy_integers_in_config_become_ints():
    c = Config(round_size=np.int64(3), n_rollouts=np.int32(6), rollouts="adaptive")
    assert type(c.round_size) is int and type(c.n_rollouts) is int and c.round_size == 3


def test_a_numpy_round_size_runs_and_a_bad_one_is_named():
    r = torchdrcpi.fit("pendulum", rollouts="adaptive", round_size=np.int64(2), **TINY)
    assert r.config.round_size == 2
    from torchdrcpi.rollouts import estimate_q_adaptive_many

    dom = domains.make("pendulum")
    with pytest.raises(ValueError, match="round_size must be"):
        estimate_q_adaptive_many(
            dom,
            RandomGridPolicy(dom, 0),
            [dom.sample_uniform(2)],
            4,
            10,
            lambda j, r: None,
            round_size=1.5,
        )


@pytest.mark.parametrize("name", ["horizon", "max_iterations", "n_rollouts", "round_size"])
def test_integers_beyond_int64_are_refused_by_name(name):
    with pytest.raises(ValueError, match=rf"^{name} must be an integer in \[1, 2\*\*63 - 1\]"):
        Config(**{name: 2**63})


def test_a_horizon_too_long_to_simulate_is_refused_before_training(no_work):
    with pytest.raises(ValueError, match="discount table"):
        torchdrcpi.fit("pendulum", **{**TINY, "H": 2**62})


def test_numpy_numbers_and_booleans_are_kept_as_python_ones_and_saved(tmp_path):
    from torchdrcpi.config import Config

    c = Config(crn=np.True_, C=np.float32(10.0), n_rollouts=np.int64(4), kernel_gamma=3)
    assert (type(c.crn), type(c.C), type(c.n_rollouts), type(c.kernel_gamma)) == (
        bool,
        float,
        int,
        float,
    )
    result = torchdrcpi.fit("pendulum", progress=False, **{**TINY_SWEEP, "C": np.float32(10.0)})
    result.save(tmp_path / "r.pt")  # was: "Object of type float32 is not JSON serializable"
    assert torchdrcpi.load_result(tmp_path / "r.pt").config == result.config
