"""Third reliability pass: each test reproduces one cause a red-team run found.

Threads, figure writes, non-finite physics, the records file (its last line, its lock, the
workers of a killed driver), integer bounds, errors that name their argument, bad values,
Ctrl-C, non-regular files, symbolic links and the temporaries of killed writes.
"""

from __future__ import annotations

import errno
import fcntl
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi import _plot_base, _records_file, domains, experiments, plotting
from torchdrcpi.cli import main
from torchdrcpi.config import Config
from torchdrcpi.episodes import simulate
from torchdrcpi.evaluation import evaluate
from torchdrcpi.policies import RandomGridPolicy, load_policy
from torchdrcpi.threads import max_threads, thread_policy

from .walk import Walk

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(
    K=4, U=20, L=1, evaluation_episodes=5, evaluation_steps=50, max_iterations=1, progress=False
)
TINY_SET = [x for k, v in TINY.items() if k != "progress" for x in ("--set", f"{k}={v}")]
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}


@pytest.fixture
def no_training(monkeypatch):
    """Make any training fail loudly: a refusal must come before it."""

    def refuse(*args, **kwargs):
        raise AssertionError("training started; the bad input should have been refused first")

    monkeypatch.setattr(torchdrcpi.api, "policy_iteration", refuse)


@pytest.fixture(scope="module")
def pend():
    return domains.make("pendulum")


@pytest.fixture(scope="module")
def grid_policy(pend):
    return RandomGridPolicy(pend, 0)


@pytest.fixture(scope="module")
def tiny_result():
    return torchdrcpi.fit("pendulum", seed=0, **TINY)


# ---------------------------------------------------------------------- 1. threads
def test_more_threads_than_cpus_are_refused_before_training(no_training):
    for threads in (10**6, max_threads() + 1):
        with pytest.raises(ValueError, match=rf"threads={threads}.*logical CPUs"):
            torchdrcpi.fit("pendulum", threads=threads, **TINY)
    with pytest.raises(ValueError, match="logical CPUs"), thread_policy("cpu", 10**6):
        pass


def test_cli_threads_beyond_the_cpus_is_one_line_exit_2(no_training, capsys):
    code = main(["fit", "pendulum", "--quiet", "--threads", "1000000", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "threads=1000000" in err and len(err.strip().splitlines()) == 1
    # threads has its own option: --set threads=... is refused, pointing to it
    code = main(["fit", "pendulum", "--quiet", "--set", "threads=1000000", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "--threads" in err and len(err.strip().splitlines()) == 1


def test_thread_counts_up_to_the_cpus_still_run():
    with thread_policy("cpu", max_threads()) as n:
        assert n == max_threads() == torch.get_num_threads()


# ---------------------------------------------------------------------- 2. figures
def _half_then_fail(self, fname, *args, **kwargs):
    """A savefig that writes part of a file, then fails as on a full disk."""
    if hasattr(fname, "write"):
        fname.write(b"\x89PNG half a figure")
    else:
        Path(fname).write_bytes(b"\x89PNG half a figure")
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_failing_figure_write_keeps_the_old_figure(grid_policy, pend, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    path = tmp_path / "traj.png"
    plotting.plot_trajectory(grid_policy, pend, path, episodes=1, max_steps=5)
    before = path.read_bytes()
    assert before.startswith(b"\x89PNG") and len(before) > 1000
    monkeypatch.setattr(Figure, "savefig", _half_then_fail)
    with pytest.raises(OSError, match="No space"):
        plotting.plot_trajectory(grid_policy, pend, path, episodes=1, max_steps=5)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.png"]  # no temporary left


def test_every_figure_entry_point_writes_atomically(tiny_result, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    writers = {
        "plot": tiny_result.plot,
        "curve": tiny_result.plot_learning_curve,
        "trajectory": lambda p: tiny_result.plot_trajectory(p, episodes=1, max_steps=5),
    }
    for name in writers:
        (tmp_path / f"{name}.png").write_bytes(b"old figure")
    monkeypatch.setattr(Figure, "savefig", _half_then_fail)
    for name, write in writers.items():
        with pytest.raises(OSError):
            write(tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").read_bytes() == b"old figure", name
    assert len(list(tmp_path.iterdir())) == len(writers)


def test_figure_format_and_target_are_checked_before_drawing(tiny_result, tmp_path, monkeypatch):
    def no_drawing(*args, **kwargs):
        raise AssertionError("drawing started")

    monkeypatch.setattr(_plot_base, "pyplot", no_drawing)
    with pytest.raises(ValueError, match=r"extension 'xyz'.*png"):
        tiny_result.plot(tmp_path / "f.xyz")
    with pytest.raises(ValueError, match="no extension"):
        tiny_result.plot_learning_curve(tmp_path / "figure")
    folder = tmp_path / "figures"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        tiny_result.plot(folder)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures"]  # no figures.png


def test_cli_plot_with_an_unknown_format_is_refused_before_training(no_training, tmp_path, capsys):
    code = main(["fit", "pendulum", "--quiet", "--plot", str(tmp_path / "f.xyz"), *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "--plot" in err and "'xyz'" in err and "Traceback" not in err


def test_figure_format_follows_the_extension(grid_policy, pend, tmp_path):
    plotting.plot_trajectory(grid_policy, pend, tmp_path / "t.PDF", episodes=1, max_steps=3)
    assert (tmp_path / "t.PDF").read_bytes().startswith(b"%PDF")


# ------------------------------------------------------------- 4. non-finite states
def test_an_overflowing_time_step_is_an_error_not_a_success():
    # refused before any work now (every float parameter is bounded); a state that turns
    # NaN or infinite during a run is still an error (the NaN walk below)
    with pytest.raises(ValueError, match=r"dt must be a finite number in \[-1e\+06, 1e\+06\]"):
        torchdrcpi.fit("pendulum", domain_params={"dt": 1e300}, **TINY)


class _NaNWalk(Walk):
    """The walk, except that its transition returns NaN once x passes 0.4."""

    name = "nan_walk"

    def _transition(self, states, controls):
        x, r, term = super()._transition(states, controls)
        return torch.where(x > 0.4, math.nan, x), r, term


def _right(states):
    return torch.ones(states.shape[0], dtype=torch.long)


@pytest.mark.parametrize("max_steps", [3, 10, 200])
def test_a_custom_domain_returning_nan_is_reported(max_steps):
    dom = _NaNWalk()
    states = torch.zeros(4, 1, dtype=torch.float64)
    # Step 2 reaches x = 0.5 -> NaN; the check runs every few steps and at the end.
    with pytest.raises(ValueError, match=r"'nan_walk'.*\(state: x\)"):
        simulate(dom, _right, states, max_steps=max_steps)


def test_finite_episodes_are_untouched_by_the_check():
    dom = Walk()
    ep = simulate(dom, _right, torch.zeros(3, 1, dtype=torch.float64), max_steps=200)
    # x: 0 -> 0.25 -> 0.5 -> 0.75 -> 1.0 terminates at the 4th step with reward 1
    assert ep.lengths.tolist() == [4, 4, 4] and bool(ep.terminated.all())
    assert torch.allclose(ep.returns, torch.full((3,), 0.9**3, dtype=torch.float64))


# ------------------------------------------------------------------ 6. last record
def _ok_record(job, **extra):
    return {
        "version": experiments.RECORD_FORMAT_VERSION,
        "domain": job.domain,
        "kernel": job.kernel,
        "algorithm": job.algorithm,
        "seed": job.seed,
        "params": {},
        "status": "ok",
        **{m: 1.0 for m in experiments.METRICS},
        **extra,
    }


def test_a_whole_last_record_without_newline_is_kept(tmp_path):
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], 2)
    path = tmp_path / "runs.jsonl"
    path.write_text("\n".join(json.dumps(_ok_record(j)) for j in jobs))  # no final newline
    assert len(experiments.read_records(path)) == 4
    ran = []
    records = experiments.sweep(jobs, records_path=path, progress=lambda *a: ran.append(a))
    assert ran == [] and len(records) == 4  # nothing reruns
    text = path.read_text()
    assert text.endswith("\n") and len(text.splitlines()) == 4
    assert len(experiments.read_records(path)) == 4


def test_a_torn_last_record_is_still_cut(tmp_path):
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], 1)
    path = tmp_path / "runs.jsonl"
    whole = json.dumps(_ok_record(jobs[0])) + "\n"
    path.write_text(whole + json.dumps(_ok_record(jobs[1]))[:40])
    assert len(experiments.read_records(path)) == 1
    _records_file.drop_torn_tail(path)
    assert path.read_text() == whole


# ---------------------------------------------------------- 7. workers of a dead driver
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
        deadline = time.monotonic() + 600  # spawned workers import torch: slow on a busy machine
        while time.monotonic() < deadline and driver.poll() is None:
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
        deadline = time.monotonic() + 120  # a liveness bound, not a speed requirement
        while time.monotonic() < deadline and any(_alive(p) for p in everything):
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


# ---------------------------------------------------------------- 10. integers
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


def test_a_horizon_too_long_to_simulate_is_refused_before_training(no_training):
    with pytest.raises(ValueError, match="discount table"):
        torchdrcpi.fit("pendulum", **{**TINY, "H": 2**62})


def test_a_runs_count_beyond_the_bound_is_refused_by_name():
    with pytest.raises(
        ValueError, match=rf"runs must be an integer in \[1, {experiments.MAX_RUNS}\]"
    ):
        experiments.make_jobs(["pendulum"], ["rbf"], 10**9)


# ------------------------------------------------------ 11. errors name the argument
def test_errors_name_the_argument(grid_policy, pend, saved_grid):
    with pytest.raises(TypeError, match="observation must be 2 numbers"):
        grid_policy.act("ab")
    with pytest.raises(TypeError, match="observation must be 2 numbers"):
        grid_policy.act(["a", "b"])
    with pytest.raises(TypeError, match=r"domain must be a Domain.*make\('mountain_car'\)"):
        evaluate("mountain_car", grid_policy)
    with pytest.raises(TypeError, match="policy must be a policy"):
        evaluate(pend, "not a policy")
    with pytest.raises(TypeError, match="jobs must be a sequence of Job"):
        experiments.sweep("abc")
    with pytest.raises(TypeError, match="got an item 'abc'"):
        experiments.sweep(["abc"])
    # a bytes path is a path: it loads, and a missing one is FileNotFoundError
    assert torch.equal(load_policy(os.fsencode(saved_grid)).table, load_policy(saved_grid).table)
    with pytest.raises(FileNotFoundError):
        load_policy(os.fsencode(saved_grid.with_name("missing.pt")))


@pytest.fixture
def saved_grid(grid_policy, tmp_path):
    path = tmp_path / "grid.pt"
    grid_policy.save(path)
    return path


@pytest.mark.parametrize(
    ("field", "value"), [("algorithm", "xyz"), ("kernel", "linear"), ("status", "done")]
)
def test_a_record_with_an_unknown_value_names_its_line(tmp_path, field, value):
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], 1)
    path = tmp_path / "runs.jsonl"
    lines = [_ok_record(jobs[0]), {**_ok_record(jobs[1]), field: value}]
    path.write_text("".join(json.dumps(r) + "\n" for r in lines))
    with pytest.raises(ValueError, match=rf"line 2: field '{field}' must be one of .*'{value}'"):
        experiments.read_records(path)


# ------------------------------------------------------------- 12. bad values
@pytest.mark.parametrize("option", ["--save", "--plot"])
def test_cli_fit_refuses_an_empty_output_path(no_training, option, capsys):
    code = main(["fit", "pendulum", "--quiet", option, "", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and f"{option} must be a non-empty path" in err


@pytest.mark.parametrize("option", ["--records", "--json", "--markdown"])
def test_cli_table_refuses_an_empty_output_path(option, capsys, monkeypatch):
    def no_sweep(*args, **kwargs):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(experiments, "table", no_sweep)
    code = main(["table", "--domain", "pendulum", "--runs", "1", option, ""])
    assert code == 2 and f"{option} must be a non-empty path" in capsys.readouterr().err


def test_sweep_refuses_a_progress_that_is_neither_bool_nor_callable():
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], 1)
    with pytest.raises(TypeError, match="progress must be True, False or a callable"):
        experiments.sweep(jobs, progress="yes")


def test_a_zero_width_state_box_is_refused_when_the_domain_is_built():
    class Flat(Walk):
        name = "flat"

        def __init__(self, **kw):
            super().__init__(**kw)
            self.state_high = self.tensor([-1.0])

    with pytest.raises(ValueError, match=r"'flat'.*state_high > state_low.*x has low -1.0"):
        Flat()

    class FlatChild(Flat):  # a subclass without its own __init__ is checked too
        pass

    with pytest.raises(ValueError, match="state_high > state_low"):
        FlatChild()
    Walk()  # a proper box (and a zero-width initial box) is fine


# ---------------------------------------------------------------------- 14. faults
def test_ctrl_c_of_cli_fit_is_one_line_and_exit_130():
    argv = [sys.executable, "-m", "torchdrcpi", "fit", "pendulum"]
    proc = subprocess.Popen(
        argv, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )
    try:
        first = proc.stderr.readline()  # the first progress line: training has started
        assert first and "Traceback" not in first, first + proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.splitlines()[-1] == "torchdrcpi: interrupted", err


def test_ctrl_c_in_main_is_reported_without_traceback(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(torchdrcpi.api, "fit", interrupted)
    assert main(["fit", "pendulum", "--quiet"]) == 130
    assert capsys.readouterr().err == "torchdrcpi: interrupted\n"


def test_fifos_are_refused_as_policy_and_records_files(grid_policy, tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        load_policy(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        experiments.read_records(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        experiments.sweep(experiments.make_jobs(["pendulum"], ["rbf"], 1), records_path=fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        grid_policy.save(fifo)  # not replaced by a regular file either
    assert fifo.is_fifo()


def test_saving_through_a_symlink_keeps_the_link(grid_policy, tmp_path):
    real = tmp_path / "store" / "policy.pt"
    real.parent.mkdir()
    real.write_bytes(b"old")
    link = tmp_path / "current.pt"
    link.symlink_to(real)
    grid_policy.save(link)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert torch.equal(load_policy(real).table, grid_policy.table)
    assert sorted(p.name for p in real.parent.iterdir()) == ["policy.pt"]


def test_stale_temporaries_of_killed_saves_are_removed(grid_policy, tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".policy.pt.{dead.pid}.abcd_123.tmp"
    live = tmp_path / f".policy.pt.{os.getpid()}.zzzzzzzz.tmp"  # a save in progress here
    other = tmp_path / f".other.pt.{dead.pid}.abcd_123.tmp"  # another file's
    mine = tmp_path / "notes.tmp"
    for p in (stale, live, other, mine):
        p.write_bytes(b"partial")
    grid_policy.save(tmp_path / "policy.pt")
    assert not stale.exists()
    assert live.exists() and other.exists() and mine.exists()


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
    # once the lock is free, a sweep takes it and releases it at the end
    with _records_file.records_lock(records):
        with pytest.raises(ValueError, match="in use by another sweep"):
            experiments.sweep(experiments.make_jobs(["pendulum"], ["rbf"], 1), records_path=records)
    fd = os.open(records, os.O_WRONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # nothing holds it any more
    finally:
        os.close(fd)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("abc", "resolution must be int, got str"),
        (1.5, "resolution must be int, got float"),
        (True, "resolution must be int, got True"),
        (0, "resolution must be an integer >= 1, got 0"),
        (11, "table does not fit the resolution"),
    ],
)
def test_a_grid_file_with_a_bad_resolution_names_the_file_and_field(saved_grid, value, message):
    from torchdrcpi.policies import _checksum

    payload = torch.load(saved_grid, weights_only=True)
    payload["resolution"] = value
    payload["checksum"] = _checksum(payload)  # a forger who knows the format
    torch.save(payload, saved_grid)
    with pytest.raises(ValueError, match=rf"'{saved_grid}' is not a valid .*: {message}"):
        load_policy(saved_grid)
