"""Sweeps whose processes are killed (kill -9 of the driver and its workers, or of the driver
alone) and a second sweep on records another one holds."""

from __future__ import annotations

import fcntl
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.paths import ENV, ROOT
from tests.sizes import TINY_SET, set_options
from torchdrcpi import _records_file, experiments
from torchdrcpi.cli import main


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_kill_9_of_a_two_worker_sweep_loses_and_duplicates_nothing(tmp_path):
    records = tmp_path / "runs.jsonl"
    argv = [
        sys.executable, "-m", "torchdrcpi.cli", "table", "--domain", "pendulum",
        "--kernel", "rbf", "--runs", "6", "--workers", "2", "--quiet",
        "--records", str(records), *set_options(),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    while proc.poll() is None:  # bounded by the test's timeout
        if records.exists() and records.read_text().count("\n") >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and both workers
    proc.wait()
    partial = [json.loads(line) for line in records.read_text().splitlines() if line.strip()]
    assert 2 <= len(partial) < 12
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    from torchdrcpi.experiments import read_records

    final = read_records(records)
    keys = [(r["algorithm"], r["seed"]) for r in final if r["status"] == "ok"]
    assert len(keys) == len(set(keys)) == 12  # nothing lost, nothing run twice
    assert final[: len(partial)] == partial  # the records written before the kill stand


def _children(pid: int) -> list[int]:
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.slow  # three interpreters that import torch
@pytest.mark.timeout(900)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_exit_when_the_table_driver_is_killed(tmp_path):
    argv = [
        sys.executable, "-m", "torchdrcpi.cli", "table", "--domain", "pendulum",
        "--kernel", "rbf", "--runs", "20", "--workers", "2", "--quiet",
        "--records", str(tmp_path / "runs.jsonl"), *TINY_SET,
    ]  # fmt: skip
    driver = subprocess.Popen(argv, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        records = tmp_path / "runs.jsonl"
        workers: list[int] = []
        # bounded by the test's timeout (spawned workers import torch: slow on a busy machine)
        while driver.poll() is None:
            # a finished run: the workers are up and past their start-up
            if records.exists() and records.read_text().count("\n") >= 1:
                workers = [p for p in _children(driver.pid) if "spawn" in _cmdline(p)]
                break
            time.sleep(0.1)
        assert driver.poll() is None, f"the driver ended early (exit code {driver.returncode})"
        assert len(workers) >= 2, "no run finished within the bound, or fewer than 2 workers"
        everything = _children(driver.pid)  # the workers and the resource tracker
        os.kill(driver.pid, signal.SIGKILL)  # the driver only: no cleanup code runs
        driver.wait()
        # a liveness bound (the test's timeout), not a speed requirement
        while any(_alive(p) for p in everything):
            time.sleep(0.2)
        left = [p for p in everything if _alive(p)]
        assert not left, f"processes of the killed driver still run: {left}"
    finally:
        for p in [*_children(driver.pid), driver.pid]:
            with _suppress():
                os.kill(p, signal.SIGKILL)


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


class _suppress:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return exc[0] is not None and issubclass(exc[0], ProcessLookupError)


def test_a_second_table_on_the_same_records_is_refused(tmp_path):
    records = tmp_path / "runs.jsonl"
    holder = subprocess.Popen(
        [
            sys.executable, "-c",
            "import fcntl, os, sys, time\n"
            "fd = os.open(sys.argv[1], os.O_WRONLY | os.O_APPEND | os.O_CREAT)\n"
            "fcntl.flock(fd, fcntl.LOCK_EX)\n"
            "print('locked', flush=True)\n"
            "time.sleep(600)\n",
            str(records),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )  # fmt: skip
    try:
        assert holder.stdout.readline().strip() == "locked"
        code = main(["table", "--domain", "pendulum", "--kernel", "rbf", "--runs", "1",
                     "--quiet", "--records", str(records), *TINY_SET])  # fmt: skip
        assert code == 2
        assert records.read_text() == ""  # the second sweep wrote nothing
    finally:
        holder.kill()
        holder.wait()
        holder.stdout.close()
    # once the lock is free, a sweep takes it and releases it at the end
    with _records_file.records_lock(records):
        with pytest.raises(ValueError, match="in use by another sweep"):
            experiments.sweep(experiments.make_jobs(["pendulum"], ["rbf"], 1), records_path=records)
    fd = os.open(records, os.O_WRONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # nothing holds it any more
    finally:
        os.close(fd)
