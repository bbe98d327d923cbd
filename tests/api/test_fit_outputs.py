"""What fit gives: its summary printed once, a policy that can be saved, domain parameters
that reach the simulator."""

import pytest
import torch

import torchdrcpi
from tests.sizes import ONE_ATTEMPT
from tests.walk import Walk
from torchdrcpi import load_policy
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy


def test_fit_prints_the_summary_once(capsys):
    result = torchdrcpi.fit("mountain_car", **ONE_ATTEMPT)
    out = capsys.readouterr().out
    assert out.count(result.summary()) == 1
    assert out.count("iterations ") == 1


def test_every_policy_fit_returns_can_be_saved(tmp_path):
    # one attempt with no rollouts' worth of data: nothing improves on π0
    result = torchdrcpi.fit("mountain_car", progress=False, **ONE_ATTEMPT)
    path = tmp_path / "p.pt"
    result.policy.save(path)
    loaded = load_policy(path)
    assert type(loaded) is type(result.policy)
    assert isinstance(loaded, (SVMPolicy, RandomGridPolicy))
    states = result.domain.sample_uniform(500, torch.Generator().manual_seed(1))
    assert torch.equal(loaded(states), result.policy(states))


def test_domain_params_reach_the_simulator():
    result = torchdrcpi.fit(
        "pendulum", progress=False, domain_params={"noise_std": 0.0, "dt": 0.05}, **ONE_ATTEMPT
    )
    assert result.domain.params.noise_std == 0.0 and result.domain.params.dt == 0.05
    with pytest.raises(ValueError, match="unknown parameter"):
        torchdrcpi.fit("pendulum", progress=False, domain_params={"nosie_std": 0.0}, **ONE_ATTEMPT)
    with pytest.raises(ValueError, match="domain_params apply to a domain given by name"):
        torchdrcpi.fit(Walk(), progress=False, domain_params={"step": 0.5}, **ONE_ATTEMPT)
