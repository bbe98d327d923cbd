"""The plan of a sweep (``plan``, ``table --dry-run``) refuses what the sweep refuses."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from torchdrcpi import experiments
from torchdrcpi.cli import main

JOBS = [experiments.Job("pendulum", "rbf", "rcpi", 0)]


def test_plan_refuses_an_empty_records_path():
    with pytest.raises(ValueError, match="records file must be a non-empty path"):
        experiments.plan(JOBS, records_path="")


def test_plan_refuses_a_records_path_in_a_missing_folder(tmp_path):
    path = tmp_path / "missing" / "runs.jsonl"
    with pytest.raises(ValueError, match=r"folder .* does not exist"):
        experiments.plan(JOBS, records_path=path)


def test_plan_refuses_an_address_for_the_local_executor():
    with pytest.raises(ValueError, match="address is for executor='ray' only"):
        experiments.plan(JOBS, address="auto")


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--address", "auto"], "address is for executor='ray' only"),
        (["--records", ""], "must be a non-empty path"),
        (["--records", "{tmp}/missing/runs.jsonl"], "does not exist"),
    ],
)
def test_table_dry_run_refuses_what_the_run_refuses(tmp_path, capsys, extra, message):
    extra = [x.format(tmp=tmp_path) for x in extra]
    argv = ["table", "--domain", "pendulum", "--kernel", "rbf", "--runs", "1", "--dry-run"]
    assert main([*argv, *extra]) == 2
    assert message in capsys.readouterr().err


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_the_cli_with_stdout_closed_exits_with_a_message_on_stderr():
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    code = "import sys; from torchdrcpi.cli import main; sys.exit(main(['params']))"
    done = subprocess.run(
        [sys.executable, "-c", code], stdout=subprocess.DEVNULL, env=env, timeout=120
    )
    assert done.returncode == 0  # (stdout open: the baseline)
    done = subprocess.run(
        f'exec {sys.executable} -c "{code}" >&-',
        shell=True,
        capture_output=False,
        stderr=subprocess.PIPE,
        env=env,
        timeout=120,
    )
    err = done.stderr.decode()
    assert done.returncode == 2, err
    assert "Traceback" not in err
    assert err.strip() == "torchdrcpi: error: standard output is closed; nothing can be printed"
