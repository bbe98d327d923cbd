"""Ctrl-C of ``torchdrcpi fit``: exit code 130 and one line, no traceback."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

import torchdrcpi
from tests.paths import ENV
from torchdrcpi.cli import main


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
@pytest.mark.timeout(600)
def test_ctrl_c_of_cli_fit_is_one_line_and_exit_130():
    argv = [sys.executable, "-m", "torchdrcpi", "fit", "pendulum"]
    proc = subprocess.Popen(
        argv, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        first = proc.stderr.readline()  # the first progress line: training has started
        assert first and "Traceback" not in first, first + proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate()  # bounded by the test's timeout
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.splitlines()[-1] == "torchdrcpi: interrupted", err


def test_ctrl_c_in_main_is_reported_without_traceback(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(torchdrcpi.api, "fit_resolved", interrupted)  # the CLI's entry
    assert main(["fit", "pendulum", "--quiet"]) == 130
    assert capsys.readouterr().err == "torchdrcpi: interrupted\n"
