import os
import shutil
import subprocess
import sys

import pytest
import torch

from torchdrcpi import load_policy
from torchdrcpi.cli import main


@pytest.mark.slow  # 5-20 s
def test_console_script_help_lists_the_domains():
    exe = shutil.which("torchdrcpi")
    cmd = [exe, "--help"] if exe else [sys.executable, "-m", "torchdrcpi.cli", "--help"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    for name in ("pendulum", "mountain_car", "acrobot"):
        assert name in out
    assert "fit" in out


def test_domains_command(capsys):
    assert main(["domains"]) == 0
    out = capsys.readouterr().out
    for name in ("pendulum", "mountain_car", "acrobot"):
        assert f"{name}: state (" in out
    assert "noise_std" in out


def test_fit_prints_summary_and_saves_a_loadable_policy(tmp_path, capsys):
    path = tmp_path / "pendulum.pt"
    argv = ["fit", "pendulum", "--algorithm", "rcpi", "--seed", "0", "--save", str(path)]
    for item in ("K=8", "U=60", "L=2", "evaluation_episodes=10", "evaluation_steps=300"):
        argv += ["--set", item]
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "RCPI on pendulum" in captured.out
    assert "iteration 1 of at most" in captured.err  # progress lines
    policy = load_policy(path)
    s = policy.domain.sample_uniform(10, torch.Generator().manual_seed(0))
    assert policy(s).shape == (10,)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["fit", "pendulum", "--set", "K=0"], "K (n_rollouts) must be"),
        (["fit", "pendulum", "--set", "K"], "NAME=VALUE"),
        (["fit", "pendulum", "--set", "frobs=2"], "unknown parameter"),
    ],
)
def test_fit_bad_parameters_exit_with_a_message(argv, message, capsys):
    assert main(argv) == 2
    assert message in capsys.readouterr().err


def test_unknown_domain_is_an_argparse_error(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "hopper"])
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv, hint",
    [
        (["fit", "mountian_car"], "; did you mean 'mountain_car'"),
        (["params", "Mountaincar-v0"], "; did you mean 'MountainCar-v0'"),
        (["table", "--domain", "acrobt"], "; did you mean 'acrobot'"),
        (["table", "--kernel", "rfb"], "; did you mean 'rbf'"),
        (["fti"], "; did you mean 'fit'"),
    ],
)
def test_a_misspelt_choice_is_refused_with_the_closest_one(argv, hint, capsys):
    with pytest.raises(SystemExit) as exit_:
        main(argv)
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and "invalid choice" in err and hint in err


def test_a_choice_far_from_every_one_gets_no_suggestion(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "hopper"])
    assert "did you mean" not in capsys.readouterr().err


def test_set_parses_booleans_numbers_and_strings():
    from torchdrcpi.cli import _parse_set

    got = _parse_set(["crn=false", "batch_attempts=True", "K=7", "C=0.5", "rollouts=adaptive"])
    assert got == {"crn": False, "batch_attempts": True, "K": 7, "C": 0.5, "rollouts": "adaptive"}


@pytest.mark.slow  # 5-20 s
def test_a_closed_stdout_pipe_ends_quietly():
    """``torchdrcpi params | head -1``: no traceback, no error line, exit 141 (128 + SIGPIPE)."""
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first write: every write fails
    try:
        out = subprocess.run(
            [sys.executable, "-m", "torchdrcpi", "params"],
            stdout=write,
            stderr=subprocess.PIPE,
            timeout=300,
        )
    finally:
        os.close(write)
    assert out.stderr == b""
    assert out.returncode == 141


@pytest.mark.parametrize("dry_run", [True, False])
def test_table_checks_its_parameters_once(dry_run, monkeypatch, tmp_path, capsys):
    from torchdrcpi import experiments

    calls = []
    check = experiments.check_params

    def counted(*args, **kwargs):
        calls.append(args)
        return check(*args, **kwargs)

    monkeypatch.setattr(experiments, "check_params", counted)
    argv = ["table", "--domain", "pendulum", "--kernel", "rbf", "--runs", "1"]
    argv += ["--records", str(tmp_path / "r.jsonl"), "--set", "K=abc"]
    assert main(argv + (["--dry-run"] if dry_run else [])) == 2
    assert "K (n_rollouts) must be an integer >= 1, got 'abc'" in capsys.readouterr().err
    assert len(calls) == 1
    assert not (tmp_path / "r.jsonl").exists()  # refused before the sweep took its records


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_fit_by_id_judges_the_policy_in_gymnasium_s_own_environment(tmp_path, capsys):
    import re

    gym = pytest.importorskip("gymnasium")
    path = tmp_path / "cartpole.pt"
    small = ["--set", "attempts=2", "--set", "max_iterations=1"]
    argv = ["fit", "CartPole-v1", "--quiet", "--gym-evaluate", "--save", str(path), *small]
    assert main(argv) == 0
    out = capsys.readouterr().out
    found = re.search(
        r"in gymnasium's CartPole-v1: mean reward (\S+) ± (\S+) over 100 episodes "
        r"\(reset seeds 0-99\), success (\d+)%; reward threshold 475: (solved|not solved)",
        out,
    )
    assert found, out
    # the same 100 episodes by hand, in gymnasium, with the saved policy
    policy, env, totals = load_policy(path), gym.make("CartPole-v1"), []
    for k in range(100):
        obs, _ = env.reset(seed=k)
        total, done = 0.0, False
        while not done:
            state = torch.tensor(obs, dtype=torch.float64)[None]
            obs, reward, terminated, truncated, _ = env.step(int(policy(state)[0]))
            total, done = total + reward, terminated or truncated
        totals.append(total)
    mean = sum(totals) / 100
    assert float(found.group(1)) == pytest.approx(mean, abs=0.05)
    assert found.group(4) == ("solved" if mean >= 475 else "not solved")
    assert int(found.group(3)) == round(100 * sum(t == 500 for t in totals) / 100)


def test_gym_evaluate_is_refused_before_the_fit(capsys, monkeypatch):
    pytest.importorskip("gymnasium")
    assert main(["fit", "pendulum", "--gym-evaluate"]) == 2
    err = capsys.readouterr()
    assert (
        "--gym-evaluate needs a gymnasium id (MountainCar-v0, Acrobot-v1, CartPole-v1, "
        "Pendulum-v1, MountainCarContinuous-v0)"
    ) in err.err
    assert err.out == ""  # nothing ran
    # a simulator changed away from the environment: the mismatch, named, before the fit
    assert main(["fit", "Acrobot-v1", "--gym-evaluate", "--domain-param", "dt=0.1"]) == 2
    err = capsys.readouterr()
    assert "dt: environment 0.2, domain 0.1" in err.err and "iteration" not in err.err
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "gymnasium" else real(name)
    )
    assert main(["fit", "CartPole-v1", "--gym-evaluate"]) == 2
    err = capsys.readouterr().err
    assert "needs gymnasium: install the gym extra: python -m pip install" in err
    assert 'python -m pip install "torchdrcpi[gym]"' in err  # the release's command too


def test_domain_param_errors_name_the_option_and_the_domain_s_names(capsys):
    assert main(["fit", "acrobot", "--domain-param", "dt"]) == 2
    assert "--domain-param expects NAME=VALUE, got 'dt'" in capsys.readouterr().err
    # seed is fit's option, not a simulator parameter: the domain lists its own names
    assert main(["fit", "acrobot", "--domain-param", "seed=3"]) == 2
    err = capsys.readouterr().err
    assert "unknown parameter(s) ['seed'] for domain 'acrobot'" in err and "'dt'" in err
    assert "--set" not in err
