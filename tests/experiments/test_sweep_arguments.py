"""sweep's arguments: run counts, progress, parameters JSON cannot hold, domains registered in
a script's main block, and the plan refusing what the sweep refuses."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import torch

from tests.paths import ROOT
from tests.sizes import TINY_SWEEP
from torchdrcpi import experiments

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_a_runs_count_beyond_the_bound_is_refused_by_name():
    with pytest.raises(
        ValueError, match=rf"runs must be an integer in \[1, {experiments.MAX_RUNS}\]"
    ):
        experiments.make_jobs(["pendulum"], ["rbf"], 10**9)


def test_sweep_refuses_a_progress_that_is_neither_bool_nor_callable():
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], 1)
    with pytest.raises(TypeError, match="progress must be True, False or a callable"):
        experiments.sweep(jobs, progress="yes")


def test_a_sweep_records_a_device_object_and_numpy_numbers_and_resumes_them(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    params = {**TINY_SWEEP, "K": np.int64(2), "device": torch.device("cpu")}
    (first,) = experiments.sweep(jobs, params=params, records_path=path, progress=False)
    record = json.loads(path.read_text().splitlines()[0])
    assert record["params"]["device"] == "cpu" and record["params"]["K"] == 2
    seen = []
    (again,) = experiments.sweep(
        jobs, params=params, records_path=path, progress=lambda d, t, r: seen.append(r)
    )
    assert again == first and len(path.read_text().splitlines()) == 1  # resumed, not rerun
    with pytest.raises(TypeError, match=r"params\['K'\] = .* cannot be recorded as JSON"):
        experiments.sweep(jobs, params={**TINY_SWEEP, "K": object()}, progress=False)
    with pytest.raises(TypeError, match=r"params\['U'\] = nan cannot be recorded"):
        experiments.sweep(jobs, params={**TINY_SWEEP, "U": math.nan}, progress=False)


SWEEP_SCRIPT = """
import json, sys
sys.path.insert(0, {tests!r})
from walk import Walk
from torchdrcpi import domains, experiments

if __name__ == "__main__":  # registered here only: spawned workers never run this block
    domains.register("walk", Walk)
    jobs = experiments.make_jobs(["walk"], ["rbf"], runs=1, seed=0)
    tiny = dict(K=2, U=10, L=1, max_iterations=1, evaluation_episodes=3, evaluation_steps=20)
    records = experiments.sweep(jobs, params=tiny, workers=2, progress=False)
    print(json.dumps([[r["algorithm"], r["status"], r.get("error")] for r in records]))
"""


@pytest.mark.slow
def test_a_domain_registered_in_the_main_block_runs_in_worker_processes(tmp_path):

    script = tmp_path / "sweep_walk.py"
    script.write_text(SWEEP_SCRIPT.format(tests=str(ROOT / "tests")))
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, check=True
    ).stdout
    rows = json.loads(out.strip().splitlines()[-1])
    assert sorted(r[0] for r in rows) == ["drcpi", "rcpi"]
    assert all(status == "ok" for _, status, _ in rows), rows


def test_the_plan_refuses_records_the_sweep_would_refuse(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    experiments.sweep(jobs, params=TINY_SWEEP, records_path=path, progress=False)
    rows, _ = experiments.plan(jobs, params=TINY_SWEEP, records_path=path)
    assert rows[0]["recorded"] == 1 and rows[0]["to_run"] == 0
    other = {**TINY_SWEEP, "K": 3}
    with pytest.raises(ValueError, match="holds runs made with other parameters"):
        experiments.sweep(jobs, params=other, records_path=path, progress=False)
    with pytest.raises(ValueError, match="holds runs made with other parameters"):
        experiments.plan(jobs, params=other, records_path=path)
