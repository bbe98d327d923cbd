"""A sweep's progress: its time estimate, the dry run's plan, lines or a bar, tqdm optional."""

from __future__ import annotations

import io
import json
import sys

import numpy as np
import pytest

from tests.paths import ROOT
from torchdrcpi import _progress, _table, experiments
from torchdrcpi._progress import TYPICAL_RUN_SECONDS, RunTimeEstimator, SweepProgress
from torchdrcpi.cli import main


def _sweep_times(slowdown: float, seed: int = 0) -> list[tuple[tuple[str, str, str], float]]:
    """A Table I sweep (10 seeds per key, in the table's order) on a machine ``slowdown``
    times slower than the shipped table, each run ±30% around its key's time."""
    rng = np.random.default_rng(seed)
    runs = []
    for key, typical in TYPICAL_RUN_SECONDS.items():
        for _ in range(10):
            runs.append((key, typical * slowdown * float(rng.uniform(0.7, 1.3))))
    return runs


@pytest.mark.parametrize("slowdown", [0.5, 2.5])
def test_eta_of_a_sweep_of_mixed_run_times_tracks_the_truth(slowdown):
    runs = _sweep_times(slowdown)
    estimator = RunTimeEstimator()
    errors, naive_ratios = [], []
    spent = 0.0
    for i, (key, seconds) in enumerate(runs[:-10]):  # while 10 runs or more are left
        estimator.add(key, seconds)
        spent += seconds
        rest = runs[i + 1 :]
        truth = sum(s for _, s in rest)
        estimate = estimator.remaining(k for k, _ in rest)
        errors.append(abs(estimate - truth) / truth)
        naive = spent / (i + 1) * len(rest)  # the mean of the runs so far, for every run left
        naive_ratios.append(truth / naive)
    # from the first finished run on, within the ±30% of one run's noise, and far closer
    # on average; the machine's speed (slowdown) is learned, not assumed
    assert max(errors) < 0.3, max(errors)
    assert np.mean(errors) < 0.1, np.mean(errors)
    # the average of the runs so far promises a sweep several times too short: the fast
    # pendulum runs come first, the acrobot's last
    assert max(naive_ratios) > 4


def test_eta_learns_each_kind_from_its_runs_and_shares_the_work_over_workers():
    a, b, c = ("x", "rbf", "rcpi"), ("y", "rbf", "rcpi"), ("z", "rbf", "rcpi")
    estimator = RunTimeEstimator(typical={a: 10.0, b: 10.0, c: 10.0}, workers=2)
    for seconds in (28.0, 32.0):
        estimator.add(a, seconds)
    for seconds in (2.0, 4.0):
        estimator.add(b, seconds)
    assert estimator.run_seconds(a) == pytest.approx(30.0)
    assert estimator.run_seconds(b) == pytest.approx(3.0)
    # an unseen kind: its typical time times the machine's speed so far (66 s / 40 s)
    assert estimator.run_seconds(c) == pytest.approx(10.0 * 66.0 / 40.0)
    # 3 runs of a, 2 of b over two workers: (90 + 6) / 2
    assert estimator.remaining([a, a, a, b, b]) == pytest.approx(48.0)
    # never less than the longest run left
    assert estimator.remaining([a, b]) == pytest.approx(30.0)
    assert estimator.remaining([]) == 0.0


def _fake_record(domain, kernel, algorithm, seed, time_s):
    r = {
        "version": experiments.RECORD_FORMAT_VERSION,
        "domain": domain,
        "kernel": kernel,
        "algorithm": algorithm,
        "seed": seed,
        "params": {},
        "status": "ok",
    }
    r.update({m: 1.0 for m in experiments.METRICS})
    r["time_s"] = time_s
    return r


def test_table_dry_run_prints_the_plan_and_runs_nothing(tmp_path, capsys):
    records = tmp_path / "runs.jsonl"
    code = main(
        [
            "table",
            "--dry-run",
            "--domain",
            "pendulum",
            "--kernel",
            "rbf",
            "--runs",
            "3",
            "--records",
            str(records),
            "--workers",
            "2",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert not records.exists()
    assert "6 runs to do (0 already recorded)" in out
    # the shipped table's typical times, three runs of each, over two workers
    typical = _progress.TYPICAL_RUN_SECONDS
    expected = (
        3 * typical["pendulum", "rbf", "rcpi"] + 3 * typical["pendulum", "rbf", "drcpi"]
    ) / 2
    assert f"estimated {_progress.format_duration(expected)} with 2 workers" in out
    rows = [line.split() for line in out.splitlines() if line.startswith("pendulum")]
    assert [r[2] for r in rows] == ["rcpi", "drcpi"] and all(r[3:5] == ["3", "3"] for r in rows)
    # recorded runs count as done and teach the estimate
    records.write_text(json.dumps(_fake_record("pendulum", "rbf", "rcpi", 0, 20.0)) + "\n")
    assert main(["table", "--dry-run", "--domain", "pendulum", "--kernel", "rbf", "--runs", "3",
                 "--records", str(records)]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "5 runs to do (1 already recorded)" in out
    rcpi = next(r.split() for r in out.splitlines() if r.split()[:3] == ["pendulum", "rbf", "rcpi"])
    assert rcpi[3:] == ["3", "2", "20.0", "40s"]  # runs, to run, s/run (learned), time


def test_sweep_progress_prints_lines_when_not_a_terminal():
    stream = io.StringIO()  # as when stderr is piped or logged
    bar = SweepProgress(total=3, stream=stream)
    assert not bar.uses_bar
    bar.update("[1/3] pendulum rbf rcpi seed 0: success 100%", 125.0)
    bar.update("[3/3] pendulum rbf rcpi seed 2: success 90%", None)
    bar.close()
    assert stream.getvalue().splitlines() == [
        "[1/3] pendulum rbf rcpi seed 0: success 100%, ETA 2m05s",
        "[3/3] pendulum rbf rcpi seed 2: success 90%",
    ]


def test_sweep_progress_bar_with_tqdm():
    pytest.importorskip("tqdm")
    stream = io.StringIO()
    bar = SweepProgress(total=4, done=1, stream=stream, bar=True)
    assert bar.uses_bar
    bar.update("[2/4] run", 30.0)
    bar.close()
    text = stream.getvalue()
    assert "2/4" in text and "ETA 30s" in text and "[2/4] run" in text


def test_without_tqdm_a_forced_bar_falls_back_to_lines(monkeypatch):
    monkeypatch.setitem(sys.modules, "tqdm", None)  # as if it were not installed
    monkeypatch.setitem(sys.modules, "tqdm.auto", None)
    stream = io.StringIO()
    bar = SweepProgress(total=2, stream=stream, bar=True)
    assert not bar.uses_bar
    bar.update("[1/2] run", 5.0)
    assert stream.getvalue() == "[1/2] run, ETA 5s\n"


def test_in_a_notebook_without_ipywidgets_progress_is_plain_lines(monkeypatch):
    """tqdm's notebook bar needs ipywidgets; without it tqdm.auto would warn and redraw a
    text bar in the cell, so the lines are used."""
    pytest.importorskip("tqdm")
    import importlib.util

    monkeypatch.setattr(_progress, "_in_notebook", lambda: True)
    real = importlib.util.find_spec
    for widgets, bar in ((False, False), (True, True)):

        def find_spec(name, *args, widgets=widgets):
            if name == "ipywidgets":
                return object() if widgets else None
            return real(name, *args)

        monkeypatch.setattr(importlib.util, "find_spec", find_spec)
        stream = io.StringIO()  # not a terminal: only the notebook asks for a bar
        progress = SweepProgress(total=2, stream=stream)
        assert progress.uses_bar is bar
        progress.close()


def test_tqdm_is_imported_lazily():
    """No module of the library imports tqdm at import time (it is an optional extra)."""
    import ast

    for path in sorted((ROOT / "torchdrcpi").rglob("*.py")):
        tree = ast.parse(path.read_text())
        for node in tree.body:
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                names = [node.module or ""]
            assert not any(n.split(".")[0] == "tqdm" for n in names), path


def test_table_progress_line_leads_with_success():
    r = _fake_record("mountain_car", "rbf", "drcpi", 3, 2.04)
    r.update(success=0.97, steps=140.2, success_noise_free=1.0, **{"return": -0.61})
    line = _table.progress_line(4, 10, r)
    assert line == (
        "[4/10] mountain_car rbf drcpi seed 3: success 97%, steps to goal 140, "
        "discounted return -0.6100; noise-free success 100% (2.0 s)"
    )
