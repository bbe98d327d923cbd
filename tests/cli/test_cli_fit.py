"""``torchdrcpi fit``: domain parameters, --version, the warning for a poor policy, python -m."""

import subprocess
import sys
from pathlib import Path

import pytest

import torchdrcpi
from torchdrcpi import load_policy
from torchdrcpi.cli import main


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


def test_package_is_typed_and_runs_as_a_module():
    assert (Path(torchdrcpi.__file__).parent / "py.typed").exists()
    out = subprocess.run(
        [sys.executable, "-m", "torchdrcpi", "--version"], capture_output=True, text=True
    )
    assert out.returncode == 0 and out.stdout.startswith("torchdrcpi ")
