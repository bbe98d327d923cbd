"""Result files loaded onto another dtype or device, FIFOs, NaN fields and platforms the loader
would refuse."""

import math
import os

import pytest
import torch

import torchdrcpi
from tests.result_files import tampered as _tampered
from tests.sizes import TINY_SWEEP
from torchdrcpi import domains

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


@pytest.fixture(scope="module")
def saved32(tmp_path_factory):
    result = torchdrcpi.fit("pendulum", dtype="float32", progress=False, **TINY_SWEEP)
    path = tmp_path_factory.mktemp("r") / "fit.pt"
    result.save(path)
    return result, path


def test_a_result_loaded_onto_a_domain_of_another_dtype_computes_in_it(saved32, tmp_path):
    result, path = saved32
    f64 = domains.make("pendulum")
    back = torchdrcpi.load_result(path, domain=f64)
    states = f64.sample_uniform(200, torch.Generator().manual_seed(0))
    assert back.domain.dtype == torch.float64
    assert back.policy.decision_function(states).dtype == torch.float64
    assert all(h.probe_states.dtype == torch.float64 for h in back.history)
    # the same decisions as the float32 policy, whose numbers convert exactly
    assert torch.equal(back.policy(states), result.policy(states.float()))
    again = tmp_path / "again.pt"
    back.save(again)  # a float64 file now, consistently
    assert torchdrcpi.load_result(again).policy.decision_function(states).dtype == torch.float64
    policy_file = tmp_path / "p.pt"
    result.policy.save(policy_file)
    p = torchdrcpi.load_policy(policy_file, domain=f64)
    assert p.decision_function(states).dtype == torch.float64


def test_result_files_that_are_fifos_or_hold_nan_are_refused(saved32, tmp_path):
    _, path = saved32
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is a FIFO; give a regular file"):
        torchdrcpi.load_result(fifo)

    def nan_wall(meta):
        meta["wall_time_s"] = math.nan

    with pytest.raises(ValueError, match="wall_time_s must be a finite number, got nan"):
        torchdrcpi.load_result(_tampered(path, tmp_path / "nan.pt", nan_wall))


def test_a_platform_the_loader_would_refuse_is_not_saved(saved32, tmp_path):
    result, _ = saved32
    import copy

    bad = copy.copy(result)
    bad.platform = {**result.platform, "threads": 1}
    out = tmp_path / "bad.pt"
    with pytest.raises(TypeError, match="platform must map str to str; 'threads': 1 is not"):
        bad.save(out)
    assert not out.exists()


def test_load_result_rebuilds_on_the_device_asked_for_and_refuses_two_answers(saved32):
    _, path = saved32
    back = torchdrcpi.load_result(path, device="cpu")
    assert back.domain.device == torch.device("cpu")
    assert all(h.probe_states.device == torch.device("cpu") for h in back.history)
    with pytest.raises(ValueError, match="device is for a domain rebuilt from the file"):
        torchdrcpi.load_result(path, domain=domains.make("pendulum"), device="cpu")
    with pytest.raises(ValueError, match="unknown device 'bogus'"):
        torchdrcpi.load_result(path, device="bogus")
    if torch.cuda.is_available():
        on_gpu = torchdrcpi.load_result(path, device="cuda")
        assert on_gpu.policy.decision_function(on_gpu.history[0].probe_states).is_cuda
