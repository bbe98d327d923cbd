"""Ctrl-C during a fit keeps the work: the first SIGINT stops at a safe point and the fit
returns (or the CLI saves) what it learned, ``stopped_by="interrupted"``; a second one
aborts at once. Real signals, in subprocesses and in this process."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import warnings

import pytest

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.algorithms import policy_iteration
from torchdrcpi.api import resolve_config

# An acrobot fit of small sizes: each attempt takes seconds, the whole fit far longer than
# the tests wait, so the signal always lands mid-fit.
SMALL = dict(K=4, U=100, M=20, L=3, H=60, evaluation_episodes=10, evaluation_steps=500)
CLI_SETS = [item for k, val in SMALL.items() for item in ("--set", f"{k}={val}")]
FIT_SCRIPT = (
    "import torchdrcpi, warnings\n"
    "warnings.simplefilter('ignore')\n"
    f"r = torchdrcpi.fit('acrobot', seed=0, progress=2, **{SMALL!r})\n"
    "print('STOPPED_BY', r.stopped_by, r.iterations, len(r.history), flush=True)\n"
)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "PYTHONUNBUFFERED": "1"}


def _start(argv: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=_env(), text=True
    )


def _wait_for(stream, text: str, timeout: float = 120.0) -> list[str]:
    """Lines read from ``stream`` up to the first that holds ``text``."""
    seen, t0 = [], time.monotonic()
    while time.monotonic() - t0 < timeout:
        line = stream.readline()
        if not line:
            break
        seen.append(line)
        if text in line:
            return seen
    raise AssertionError(f"no line with {text!r} in {seen!r}")


def _finish(proc: subprocess.Popen, timeout: float = 120.0) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_cli_fit_interrupted_saves_the_result_and_exits_130(tmp_path):
    path = tmp_path / "result.pt"
    policy = tmp_path / "policy.pt"
    argv = [sys.executable, "-m", "torchdrcpi.cli", "fit", "acrobot", *CLI_SETS]
    proc = _start([*argv, "--verbose", "--save-result", str(path), "--save", str(policy)])
    _wait_for(proc.stderr, "iteration 1 attempt 1")  # the first attempt's line (-v)
    proc.send_signal(signal.SIGINT)
    out, err = _finish(proc)
    assert proc.returncode == 130, (out, err)
    assert "Traceback" not in err
    assert "interrupted" in out.splitlines()[0]  # the summary says so
    assert f"result written to {path}" in out and f"policy written to {policy}" in out
    assert err.rstrip().endswith("torchdrcpi: interrupted")
    result = torchdrcpi.load_result(path)
    assert result.stopped_by == "interrupted"
    assert len(result.history) >= 1  # stopped after an attempt, not before perf(π0)
    assert "interrupted" in result.summary()
    torchdrcpi.load_policy(policy)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_fit_in_python_returns_the_result_on_the_first_sigint():
    proc = _start([sys.executable, "-c", FIT_SCRIPT])
    _wait_for(proc.stderr, "iteration 1 attempt 1")
    proc.send_signal(signal.SIGINT)
    out, err = _finish(proc)
    assert proc.returncode == 0, (out, err)
    assert "KeyboardInterrupt" not in err and "Traceback" not in err
    assert "stopping at the next safe point" in err
    line = next(x for x in out.splitlines() if x.startswith("STOPPED_BY"))
    _, stopped_by, iterations, attempts = line.split()
    assert int(iterations) >= 0
    assert stopped_by == "interrupted" and int(attempts) >= 1
    assert "interrupted (Ctrl-C)" in out  # the summary fit printed


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_second_sigint_aborts_at_once():
    proc = _start([sys.executable, "-c", FIT_SCRIPT])
    _wait_for(proc.stderr, "random initial policy")
    proc.send_signal(signal.SIGINT)
    _wait_for(proc.stderr, "stopping at the next safe point")
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)  # an attempt takes seconds: the fit is still running
    out, err = _finish(proc)
    assert time.monotonic() - t0 < 30
    assert proc.returncode != 0 and "KeyboardInterrupt" in err
    assert "STOPPED_BY" not in out


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_cli_second_sigint_exits_130_without_a_result(tmp_path):
    path = tmp_path / "result.pt"
    argv = [sys.executable, "-m", "torchdrcpi.cli", "fit", "acrobot", *CLI_SETS]
    proc = _start([*argv, "--save-result", str(path)])
    _wait_for(proc.stderr, "random initial policy")
    proc.send_signal(signal.SIGINT)
    _wait_for(proc.stderr, "stopping at the next safe point")
    proc.send_signal(signal.SIGINT)
    _, err = _finish(proc)
    assert proc.returncode == 130
    assert err.rstrip().endswith("torchdrcpi: interrupted") and "Traceback" not in err
    assert not path.exists()


SMALL_MC = dict(K=8, U=100, M=25, L=3, H=100, evaluation_episodes=10, evaluation_steps=400)


def test_sigint_in_this_process_keeps_the_history_so_far_and_restores_the_handler():
    """A SIGINT sent from the second attempt's record: the fit stops at the next safe
    point (after that attempt, or the batch it came in), its history is the start of the
    uninterrupted fit's, and Python's handler is back."""
    full = torchdrcpi.fit("mountain_car", seed=3, progress=False, max_iterations=3, **SMALL_MC)
    assert len(full.history) > 2
    seen = []

    def interrupt_at_second(record):
        seen.append(record)
        if len(seen) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cut = torchdrcpi.fit(
            "mountain_car", seed=3, progress=interrupt_at_second, max_iterations=3, **SMALL_MC
        )
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    assert cut.stopped_by == "interrupted"
    n = len(cut.history)
    assert 2 <= n < len(full.history)
    assert [(r.iteration, r.attempt) for r in cut.history] == [
        (r.iteration, r.attempt) for r in full.history[:n]
    ]
    for a, b in zip(cut.history, full.history[:n], strict=True):
        assert a.accepted == b.accepted and a.support_vectors == b.support_vectors
    accepted = [r for r in cut.history if r.accepted]
    assert cut.iterations == len(accepted)
    if accepted:  # the best policy so far is the last accepted one
        assert cut.policy is accepted[-1].candidate
    assert cut.evaluation.episodes == full.evaluation.episodes  # a complete final evaluation


def test_an_interrupt_before_any_attempt_returns_the_initial_policy():
    """Stopped at the first safe point (right after perf(π0)): π0's result, no history."""
    dom = domains.make("mountain_car")
    config = resolve_config(dom, "drcpi", "rbf", dict(SMALL_MC))
    out = policy_iteration(dom, config, seed=3, stop=lambda: True)
    assert out.stopped_by == "interrupted" and out.history == [] and out.iterations == 0
    assert type(out.policy).__name__ == "RandomGridPolicy"
    assert out.final_evaluation.episodes == config.evaluation_episodes


def test_a_caller_handler_is_left_in_charge():
    """A SIGINT handler of the caller's own stays installed during the fit."""
    calls = []

    def mine(signum, frame):
        calls.append(signum)

    previous = signal.signal(signal.SIGINT, mine)
    try:
        seen = []

        def interrupt_once(record):
            seen.append(record)
            if len(seen) == 1:
                os.kill(os.getpid(), signal.SIGINT)

        result = torchdrcpi.fit(
            "mountain_car", seed=3, progress=interrupt_once, max_iterations=1, **SMALL_MC
        )
        assert calls == [signal.SIGINT]
        assert result.stopped_by != "interrupted"
        assert signal.getsignal(signal.SIGINT) is mine
    finally:
        signal.signal(signal.SIGINT, previous)


def test_a_sweep_run_aborts_on_sigint_rather_than_recording_an_early_stop():
    """Sweeps run their fits under ``sigint_aborts``: Ctrl-C raises at once (the run is
    not recorded) instead of returning an interrupted result."""
    from torchdrcpi._interrupt import sigint_aborts

    def interrupt(record):
        os.kill(os.getpid(), signal.SIGINT)

    with pytest.raises(KeyboardInterrupt), sigint_aborts():
        torchdrcpi.fit("mountain_car", seed=3, progress=interrupt, max_iterations=1, **SMALL_MC)
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
