"""What a new user meets first: summary once, saving any policy, domain parameters from fit and
the CLI, custom domains by name, --version, py.typed."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch

import torchdrcpi
from torchdrcpi import domains, load_policy
from torchdrcpi.cli import main
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy

from .walk import Walk

SMALL = dict(K=4, U=20, H=20, attempts=1, evaluation_episodes=5, evaluation_steps=50)


def test_fit_prints_the_summary_once(capsys):
    result = torchdrcpi.fit("mountain_car", **SMALL)
    out = capsys.readouterr().out
    assert out.count(result.summary()) == 1
    assert out.count("iterations ") == 1


def test_random_grid_policy_round_trips(tmp_path):
    domain = domains.make("acrobot", noise_std=0.1, dtype=torch.float32)
    policy = RandomGridPolicy(domain, seed=5, resolution=4)
    path = tmp_path / "pi0.pt"
    policy.save(path)
    loaded = load_policy(path)
    assert isinstance(loaded, RandomGridPolicy)
    assert loaded.domain.params == domain.params and loaded.domain.dtype == torch.float32
    states = domain.sample_uniform(2000, torch.Generator().manual_seed(0))
    assert torch.equal(loaded(states), policy(states))
    with pytest.raises(ValueError, match=r"not on the given|not for the given"):
        load_policy(path, domain=domains.make("pendulum"))


def test_every_policy_fit_returns_can_be_saved(tmp_path):
    # one attempt with no rollouts' worth of data: nothing improves on π0
    result = torchdrcpi.fit("mountain_car", progress=False, **SMALL)
    path = tmp_path / "p.pt"
    result.policy.save(path)
    loaded = load_policy(path)
    assert type(loaded) is type(result.policy)
    assert isinstance(loaded, (SVMPolicy, RandomGridPolicy))
    states = result.domain.sample_uniform(500, torch.Generator().manual_seed(1))
    assert torch.equal(loaded(states), result.policy(states))


def test_domain_params_reach_the_simulator():
    result = torchdrcpi.fit(
        "pendulum", progress=False, domain_params={"noise_std": 0.0, "dt": 0.05}, **SMALL
    )
    assert result.domain.params.noise_std == 0.0 and result.domain.params.dt == 0.05
    with pytest.raises(ValueError, match="unknown parameter"):
        torchdrcpi.fit("pendulum", progress=False, domain_params={"nosie_std": 0.0}, **SMALL)
    with pytest.raises(ValueError, match="domain_params apply to a domain given by name"):
        torchdrcpi.fit(Walk(), progress=False, domain_params={"step": 0.5}, **SMALL)


def test_cli_domain_param_and_version(tmp_path, capsys):
    path = tmp_path / "mc.pt"
    args = ["fit", "mountain_car", "--quiet", "--save", str(path), "--domain-param"]
    args += ["noise_std=0.0", "--set", "K=4", "--set", "U=20", "--set", "H=20"]
    args += ["--set", "attempts=1", "--set", "evaluation_episodes=5"]
    assert main(args) == 0
    assert load_policy(path).domain.params.noise_std == 0.0
    assert main(["fit", "mountain_car", "--domain-param", "bogus=1"]) == 2
    assert "unknown parameter" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"torchdrcpi {torchdrcpi.__version__}"


def test_cli_warns_when_the_final_policy_mostly_fails(capsys):
    args = ["fit", "mountain_car", "--quiet", "--set", "K=2", "--set", "U=10"]
    args += ["--set", "H=5", "--set", "attempts=1", "--set", "evaluation_episodes=5"]
    args += ["--set", "evaluation_steps=20"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "warning:" in err and "succeeds in only 0%" in err


def test_register_makes_a_custom_domain_usable_by_name(tmp_path):
    domains.register("walk", Walk)
    try:
        assert "walk" in domains.available()
        assert domains.make("walk", step=0.5).params.step == 0.5
        result = torchdrcpi.fit("walk", algorithm="rcpi", progress=False, **SMALL)
        assert result.domain.name == "walk"
        path = tmp_path / "walk.pt"
        result.policy.save(path)
        assert load_policy(path).domain.name == "walk"
        domains.register("walk", Walk)  # the same class again is fine
        with pytest.raises(ValueError, match="built-in"):
            domains.register("mountain_car", domains.MountainCar)
        with pytest.raises(ValueError, match="its own name"):
            domains.register("walker", Walk)
        with pytest.raises(TypeError, match="subclass"):
            domains.register("walk", object)
        assert main(["fit", "walk", "--quiet", "--set", "K=2", "--set", "U=10"]) == 0
    finally:
        domains._REGISTRY.pop("walk", None)
    assert "walk" not in domains.available()


def test_package_is_typed_and_runs_as_a_module():
    assert (Path(torchdrcpi.__file__).parent / "py.typed").exists()
    out = subprocess.run(
        [sys.executable, "-m", "torchdrcpi", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.startswith("torchdrcpi ")


def test_noise_free_batch_of_policies_whose_episodes_end_at_different_times():
    # Regression: with noise_std = 0 the engine dropped finished blocks by indexing an empty
    # noise tensor (IndexError); evaluate_many must match evaluate policy by policy.
    from torchdrcpi.evaluation import evaluate, evaluate_many

    domain = Walk(noise_std=0.0)
    right = lambda s: torch.ones(s.shape[0], dtype=torch.long)  # noqa: E731
    left = lambda s: torch.zeros(s.shape[0], dtype=torch.long)  # noqa: E731
    g = torch.Generator().manual_seed(0)
    both = evaluate_many(domain, [right, left], 4, 30, [g, g])
    assert both[0] == evaluate(domain, right, 4, 30, torch.Generator().manual_seed(0))
    assert both[1] == evaluate(domain, left, 4, 30, torch.Generator().manual_seed(0))
    assert both[0].success_rate == 1.0 and both[1].success_rate == 0.0
