"""A sweep started from a script: the ``if __name__ == "__main__":`` guard that spawned
worker processes need is detected when missing, with a clear error that names it."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = """
from torchdrcpi import experiments

TINY = {{"K": 4, "U": 10, "M": 5, "L": 1, "H": 10, "evaluation_episodes": 2,
         "evaluation_steps": 30, "max_iterations": 1}}
jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=1)
{call}
"""
CALL = "experiments.sweep(jobs, params=TINY, workers=2, records_path={path!r}, progress=False)"


def _run(tmp_path, guarded: bool) -> tuple[subprocess.CompletedProcess, str]:
    records = str(tmp_path / "runs.jsonl")
    call = CALL.format(path=records)
    if guarded:
        call = 'if __name__ == "__main__":\n    ' + call
    script = tmp_path / "sweep_script.py"
    script.write_text(textwrap.dedent(SCRIPT.format(call=call)))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, env=env, timeout=300
    )
    return done, records


@pytest.mark.slow
def test_a_script_without_the_main_guard_fails_with_an_error_naming_it(tmp_path):
    done, records = _run(tmp_path, guarded=False)
    assert done.returncode != 0, done.stderr
    assert 'if __name__ == "__main__":' in done.stderr
    assert "BrokenProcessPool" not in done.stderr
    # nothing recorded: no "worker died" record poisons the file for the guarded rerun
    assert not os.path.exists(records) or os.path.getsize(records) == 0


@pytest.mark.slow
def test_the_guarded_script_runs(tmp_path):
    done, records = _run(tmp_path, guarded=True)
    assert done.returncode == 0, done.stderr
    with open(records) as f:
        assert sum(1 for _ in f) == 2
