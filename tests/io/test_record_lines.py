"""The lines of a records file: a last line without its newline, torn lines, unknown values."""

from __future__ import annotations

import json

import pytest

from tests.sizes import TINY_SWEEP
from torchdrcpi import _records_file, experiments
from torchdrcpi._records_file import append_line, drop_torn_tail, read_records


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


def test_only_a_last_line_without_its_newline_counts_as_torn(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    experiments.sweep(jobs, params=TINY_SWEEP, records_path=path, progress=False)
    good = path.read_text()
    path.write_text(good + '{"version": 1, "dom')  # torn: skipped, then cut
    assert len(read_records(path)) == 1
    drop_torn_tail(path)
    assert path.read_text() == good
    path.write_text(good + '{"version": 1, "dom\n')  # whole but bad: an error, named
    with pytest.raises(ValueError, match="line 2 is not a JSON record"):
        read_records(path)
    path.write_bytes(good.encode() + b'{"a": "\xff"}\n' + good.encode())
    with pytest.raises(ValueError, match="line 2 is not a JSON record"):
        read_records(path)
    path.write_text(good)
    append_line(path, good)
    assert len(read_records(path)) == 2
