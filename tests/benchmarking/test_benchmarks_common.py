"""benchmarks/_common.py (seed ranges, the resumable JSONL record, the platform stamp) and
the benchmarks as a package run from the repository root."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from benchmarks import _common

ROOT = Path(__file__).resolve().parents[2]


def test_parse_seeds_ranges_lists_and_refusals():
    assert _common.parse_seeds("0-2,5,1") == [0, 1, 2, 5]
    assert _common.parse_seeds("100-102") == [100, 101, 102]
    for bad in ("", "a-3", "3-", "1,,2", "-1"):
        with pytest.raises(ValueError, match="--seeds expects"):
            _common.parse_seeds(bad)


def test_record_rows_round_trip_and_a_torn_last_line_is_dropped(tmp_path):
    path = tmp_path / "new" / "rows.jsonl"  # the folder is created
    assert _common.read_rows(path) == []
    rows = [{"task": "CartPole-v1", "seed": s, "mean": 500.0 - s} for s in range(3)]
    for row in rows:
        _common.append_row(path, row)
    assert _common.read_rows(path) == rows
    with open(path, "a") as f:  # a run killed while writing its fourth row
        f.write('{"task": "CartPole-v1", "se')
    assert _common.read_rows(path) == rows
    # the torn line is gone from the file, so the next row starts on a line of its own
    _common.append_row(path, {"seed": 3})
    assert [json.loads(line) for line in path.read_text().splitlines()] == [*rows, {"seed": 3}]


def test_platform_stamp_names_the_commit_torch_and_threads():
    stamp = _common.platform_stamp("cpu")
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    if head:
        assert stamp["commit"] in (head, head + "+dirty")
    assert stamp["torch"] == torch.__version__
    assert stamp["threads"] == str(torch.get_num_threads())
    assert stamp["cpu"]


def test_stopwatch_measures_the_block():
    with _common.Stopwatch() as t:
        torch.ones(10).sum()
    assert 0 < t.seconds < 5


@pytest.mark.slow
def test_every_benchmark_imports_as_a_module_of_the_package():
    names = sorted(p.stem for p in (ROOT / "benchmarks").glob("[a-z]*.py"))
    assert "gym_tasks" in names and "fit_speed" in names
    code = (
        "import importlib, sys\nfor n in sys.argv[1:]: importlib.import_module('benchmarks.' + n)"
    )
    run = subprocess.run(
        [sys.executable, "-c", code, *names], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert run.returncode == 0, run.stderr[-3000:]
