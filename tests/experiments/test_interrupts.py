"""Ctrl-C of a ``table --workers 2`` sweep: running runs abandoned within seconds, the
records file left readable, and one line of output."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from torchdrcpi._records_file import read_records


def _start(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    records = tmp_path / "runs.jsonl"
    argv = [sys.executable, "-m", "torchdrcpi", "table", "--domain", "pendulum"]
    argv += ["--kernel", "rbf", "--runs", "1", "--workers", "2", "--quiet"]
    argv += ["--records", str(records)]
    proc = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, start_new_session=True
    )
    time.sleep(15)  # the workers started and are running their runs (each takes ~45 s)
    assert proc.poll() is None, proc.communicate()
    return proc, records


@pytest.mark.xdist_group("timing")  # times itself: kept apart from the other timed tests
@pytest.mark.slow
@pytest.mark.parametrize("group", [False, True], ids=["driver-alone", "whole-group"])
def test_ctrl_c_abandons_running_runs_within_seconds_with_one_line(tmp_path, group):
    proc, records = _start(tmp_path)
    t0 = time.monotonic()
    if group:
        os.killpg(proc.pid, signal.SIGINT)  # as the terminal sends it
    else:
        os.kill(proc.pid, signal.SIGINT)
    try:
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert time.monotonic() - t0 < 10
    assert proc.returncode == 130
    assert err.decode() == "torchdrcpi: interrupted\n"
    read_records(records)  # readable: nothing torn, nothing poisoned
