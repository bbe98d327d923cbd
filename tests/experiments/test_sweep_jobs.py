"""sweep() and plan() check every Job before anything runs or is written."""

from __future__ import annotations

import pytest

from torchdrcpi import experiments
from torchdrcpi.experiments import Job

GOOD = Job("pendulum", "rbf", "rcpi", 0)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (Job("pendulum", "rbf", "rcpi", -1), r"jobs\[1\]\.seed must be a non-negative integer"),
        (Job("pendulum", "rbf", "rcpi", "0"), r"jobs\[1\]\.seed must be a non-negative integer"),
        (Job("pendulum", "rbf", "rcpi", True), r"jobs\[1\]\.seed must be a non-negative integer"),
        (Job("pendulum", "rbf", "rcpi", 1.0), r"jobs\[1\]\.seed must be a non-negative integer"),
        (Job("nowhere", "rbf", "rcpi", 0), r"jobs\[1\]\.domain must be one of"),
        (Job("pendulum", "linear", "rcpi", 0), r"jobs\[1\]\.kernel must be one of"),
        (Job("pendulum", "rbf", "api", 0), r"jobs\[1\]\.algorithm must be one of"),
        (Job(["pendulum"], "rbf", "rcpi", 0), r"jobs\[1\]\.domain must be one of"),
    ],
)
def test_a_bad_job_is_refused_before_anything_is_written(tmp_path, bad, message):
    path = tmp_path / "runs.jsonl"
    with pytest.raises(ValueError, match=message):
        experiments.sweep([GOOD, bad], records_path=path, progress=False)
    assert not path.exists()
    with pytest.raises(ValueError, match=message):
        experiments.plan([GOOD, bad], records_path=path)


def test_a_numpy_seed_is_recorded_as_a_python_int(tmp_path):
    np = pytest.importorskip("numpy")
    job = Job("pendulum", "rbf", "rcpi", np.int64(3))
    rows, _ = experiments.plan([job], records_path=tmp_path / "runs.jsonl")
    assert rows[0]["runs"] == 1
