"""The records file of a sweep: what counts as a torn last line, and hostile lines."""

from __future__ import annotations

import json

import pytest

from torchdrcpi._records_file import drop_torn_tail, read_records

RECORD = {
    "version": 1,
    "domain": "pendulum",
    "kernel": "rbf",
    "algorithm": "rcpi",
    "seed": 0,
    "status": "error",
    "error": "boom",
}


def _line(**change) -> bytes:
    return json.dumps({**RECORD, **change}).encode() + b"\n"


def test_a_last_line_with_a_non_utf8_byte_is_torn_for_both_reader_and_resume(tmp_path):
    """A complete-looking last line that is not UTF-8 is torn to read_records; the resume
    must cut it too, not append a newline that makes every later read fail."""
    path = tmp_path / "runs.jsonl"
    tail = json.dumps({**RECORD, "seed": 1, "error": "X"}).encode().replace(b"X", b"\xff")
    path.write_bytes(_line() + tail)
    assert [r["seed"] for r in read_records(path)] == [0]
    drop_torn_tail(path)
    assert path.read_bytes() == _line()
    assert [r["seed"] for r in read_records(path)] == [0]


def test_a_whole_last_record_without_its_newline_is_kept_by_both(tmp_path):
    path = tmp_path / "runs.jsonl"
    path.write_bytes(_line() + _line(seed=1)[:-1])
    assert [r["seed"] for r in read_records(path)] == [0, 1]
    drop_torn_tail(path)
    assert path.read_bytes() == _line() + _line(seed=1)
    assert [r["seed"] for r in read_records(path)] == [0, 1]


@pytest.mark.parametrize(
    "line",
    [
        b"[" * 100_000 + b"]" * 100_000,
        b'{"version": 1, "seed": ' + b"9" * 5000 + b"}",
    ],
    ids=["nested-100000-deep", "int-of-5000-digits"],
)
def test_a_hostile_line_is_refused_naming_the_file_and_line(tmp_path, line):
    path = tmp_path / "runs.jsonl"
    path.write_bytes(_line() + line + b"\n")
    with pytest.raises(ValueError, match=r"runs\.jsonl' line 2 is not a JSON record"):
        read_records(path)


def test_a_hostile_torn_last_line_is_cut(tmp_path):
    path = tmp_path / "runs.jsonl"
    path.write_bytes(_line() + b"[" * 100_000)
    assert [r["seed"] for r in read_records(path)] == [0]
    drop_torn_tail(path)
    assert path.read_bytes() == _line()
