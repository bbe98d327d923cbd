import json
import math

import pytest

from torchdrcpi import experiments
from torchdrcpi.cli import main

TINY = {
    "K": 4,
    "U": 30,
    "M": 10,
    "L": 1,
    "H": 20,
    "evaluation_episodes": 5,
    "evaluation_steps": 100,
    "max_iterations": 2,
}


def _strip(r):
    return {k: v for k, v in r.items() if k not in ("time_s",)}


def test_aggregate_by_hand():
    base = {"domain": "pendulum", "kernel": "rbf", "algorithm": "rcpi", "status": "ok"}
    recs = []
    for i, (steps, succ) in enumerate([(10, 1.0), (20, 0.5), (60, 0.0)]):
        r = dict(base, seed=i, success=succ, simulation_steps=steps)
        r.update({m: 1.0 for m in experiments.METRICS if m not in r})
        recs.append(r)
    recs.append(dict(base, seed=9, status="error", error="boom"))
    (row,) = experiments.aggregate(recs)
    assert row["runs"] == 3 and row["failed"] == 1
    assert row["simulation_steps"] == 30.0
    assert row["simulation_steps_std"] == pytest.approx(math.sqrt((400 + 100 + 900) / 2))
    assert row["success"] == 0.5
    md = experiments.to_markdown([row])
    assert "| pendulum | rbf | RCPI | 3 (1 failed) | 30 ± 26 |" in md


def test_a_single_run_has_no_spread():
    """One run's std is unknown, not 0: NaN in the row, null in JSON, no "± 0" in markdown."""
    r = {"domain": "pendulum", "kernel": "rbf", "algorithm": "drcpi", "status": "ok"}
    r.update({m: 2.0 for m in experiments.METRICS}, simulation_steps=1234, success=1.0)
    (row,) = experiments.aggregate([r])
    assert row["simulation_steps"] == 1234.0 and math.isnan(row["simulation_steps_std"])
    md = experiments.to_markdown([row])
    assert "| pendulum | rbf | DRCPI | 1 | 1,234 | 2 | 2.0 |" in md and "±" not in md
    assert json.loads(experiments.to_json([row], {}))["rows"][0]["simulation_steps_std"] is None


def test_sweep_resumes_from_records_and_reports_crashes(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=2, seed=0)
    assert len(jobs) == 4  # 2 algorithms × 2 seeds
    first = experiments.sweep(jobs[:3], params=TINY, records_path=path, progress=False)
    assert all(r["status"] == "ok" for r in first)
    # A torn last line (the process died mid-write) is ignored.
    with open(path, "a") as f:
        f.write('{"domain": "pend')
    seen = []
    all_records = experiments.sweep(
        jobs, params=TINY, records_path=path, progress=lambda d, t, r: seen.append((d, t))
    )
    assert seen == [(4, 4)]  # only the missing run ran
    # The torn line was cut before appending: the file reads back whole.
    assert sorted(r["seed"] for r in experiments.read_records(path)) == [0, 0, 1, 1]
    assert [_strip(r) for r in all_records[:3]] == [_strip(r) for r in first]
    # Other parameters in the same file are refused rather than mixed.
    with pytest.raises(ValueError, match="other parameters"):
        experiments.sweep(jobs, params={**TINY, "K": 5}, records_path=path, progress=False)
    # Invalid parameters are refused before anything runs.
    with pytest.raises(ValueError, match="n_rollouts"):
        experiments.sweep(jobs[:1], params={"K": 0}, progress=False)
    with pytest.raises(ValueError, match="dtype"):
        experiments.sweep(jobs[:1], params={"dtype": "float16"}, progress=False)


def test_a_run_that_crashes_is_recorded_with_its_error(monkeypatch, tmp_path):
    def boom(*args, **kwargs):
        raise RuntimeError("simulated crash")

    monkeypatch.setattr(experiments, "fit", boom)
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=1)
    path = tmp_path / "runs.jsonl"
    records = experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
    assert [r["status"] for r in records] == ["error", "error"]
    assert "simulated crash" in records[0]["error"] and "Traceback" in records[0]["traceback"]
    assert len(experiments.read_records(path)) == 2  # written, and retried on resume
    (row,) = [r for r in experiments.aggregate(records) if r["algorithm"] == "rcpi"]
    assert row["runs"] == 0 and row["failed"] == 1


def test_make_jobs_validates():
    with pytest.raises(ValueError, match="unknown domain"):
        experiments.make_jobs(["hopper"], ["rbf"], 1)
    with pytest.raises(ValueError, match="unknown kernel"):
        experiments.make_jobs(["pendulum"], ["linear"], 1)
    with pytest.raises(ValueError, match="runs"):
        experiments.make_jobs(["pendulum"], ["rbf"], 0)


@pytest.mark.slow
def test_workers_give_the_same_records_as_one_process():
    jobs = experiments.make_jobs(["mountain_car"], ["rbf"], runs=2, seed=3)
    one = experiments.sweep(jobs, params=TINY, workers=1, progress=False)
    two = experiments.sweep(jobs, params=TINY, workers=2, progress=False)
    assert [_strip(r) for r in one] == [_strip(r) for r in two]


def test_table_cli_writes_json_and_markdown(tmp_path, capsys):
    js, md = tmp_path / "t.json", tmp_path / "t.md"
    argv = ["table", "--domain", "pendulum", "--kernel", "poly", "--runs", "1"]
    argv += ["--json", str(js), "--markdown", str(md), "--records", str(tmp_path / "r.jsonl")]
    for k, v in TINY.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    data = json.loads(js.read_text())
    assert data["config"]["runs"] == 1 and data["config"]["kernels"] == ["poly"]
    algs = sorted(r["algorithm"] for r in data["rows"])
    assert algs == ["drcpi", "rcpi"]
    for r in data["rows"]:
        assert 0.0 <= r["success"] <= 1.0 and r["runs"] == 1
        for m in experiments.METRICS:
            assert m in r and f"{m}_std" in r
    assert "| pendulum | poly | DRCPI | 1 |" in md.read_text()
    assert "[2/2]" in capsys.readouterr().err


def test_resume_refuses_records_made_with_other_defaults(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "drcpi", 0)]
    (first,) = experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
    assert first["config"]["n_rollouts"] == TINY["K"]
    # the same record, as if written when a default (here the horizon) was different
    record = json.loads(path.read_text().splitlines()[0])
    record["config"]["horizon"] = record["config"]["horizon"] + 1
    path.write_text(json.dumps(record) + "\n")
    with pytest.raises(ValueError, match="horizon"):
        experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
    # records without the field (older files) are taken as they are
    del record["config"]
    path.write_text(json.dumps(record) + "\n")
    (again,) = experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
    assert again == record  # the recorded run, not a new one
    assert len(path.read_text().splitlines()) == 1
