"""The first hour of a user: sweep estimates, outputs that lead with success, CLI help and
parameter listing, typed snippets, concise reprs, and saved results."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi import _plot_base, _progress, _table, experiments
from torchdrcpi._progress import TYPICAL_RUN_SECONDS, RunTimeEstimator, SweepProgress, format_record
from torchdrcpi.cli import _build_parser, config_parameters, main
from torchdrcpi.config import Config, config_fields
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.records import AttemptRecord

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(K=4, U=30, M=10, L=2, H=20, evaluation_episodes=5, evaluation_steps=100)


# --- the sweep's time estimate --------------------------------------------------------------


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


# --- numbers that speak -----------------------------------------------------------------------


def _evaluation(**kw):
    base = dict(mean_return=-50.0, std_return=0.01, success_rate=0.48, mean_steps=312.4)
    return Evaluation(**{**base, **kw}, episodes=100, steps=1000)


def _record(evaluation, accepted=True):
    return AttemptRecord(
        iteration=2,
        attempt=1,
        probe_kind="directed",
        probe_states=torch.zeros(50, 4),
        training_sizes=[(3, 4), (5, 6)],
        support_vectors=[7, 8],
        evaluation=evaluation,
        accepted=accepted,
        rollouts=300,
        simulation_steps=3000,
        evaluation_steps=1000,
        seconds=1.25,
    )


def test_progress_lines_lead_with_success_and_steps():
    line = format_record(_record(_evaluation()))
    head = (
        "iteration 2 attempt 1: success 48%, steps to goal 312, discounted return -50.0000 ACCEPTED"
    )
    assert line.startswith(head), line
    assert "balanced steps 312" in format_record(_record(_evaluation()), goal=False)
    assert "no training data" in format_record(_record(None))


def test_figure_titles_use_the_log_format():
    e = _evaluation(mean_return=2.508e-08, success_rate=1.0, mean_steps=3000.0)
    assert (
        _plot_base.perf(e, goal=False)
        == "success 100%, balanced steps 3000, discounted return 0.0000"
    )
    assert "0.0000" in format_record(_record(e), goal=False)
    assert _progress.format_return(-1e-9) == "0.0000"
    assert _progress.format_success(0.995) == "99.5%"


def test_table_progress_line_leads_with_success():
    r = _fake_record("mountain_car", "rbf", "drcpi", 3, 2.04)
    r.update(success=0.97, steps=140.2, success_noise_free=1.0, **{"return": -0.61})
    line = _table.progress_line(4, 10, r)
    assert line == (
        "[4/10] mountain_car rbf drcpi seed 3: success 97%, steps to goal 140, "
        "discounted return -0.6100; noise-free success 100% (2.0 s)"
    )


def test_attempt_record_repr_shows_shapes_not_tensors():
    text = repr(_record(_evaluation()))
    assert "tensor(" not in text and "probe_states=<[50, 4]>" in text
    assert "success 48%" in text and len(text) < 400


# --- CLI help, parameters, threads, errors in the user's words -----------------------------


def _subparser(name):
    parser = _build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[name]


@pytest.mark.parametrize("command", ["fit", "table", "params"])
def test_help_gives_every_option_a_text_and_its_default(command):
    sub = _subparser(command)
    formatter = sub._get_formatter()
    for action in sub._actions:
        if not action.option_strings or action.dest == "help":
            continue
        text = formatter._expand_help(action) if action.help else ""
        assert text and "default" in text, (action.option_strings, text)


def test_fit_help_states_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for fragment in ("(default: drcpi)", "(default: rbf)", "(default: 0)", "--threads"):
        assert fragment in out
    assert "torchdrcpi params" in out


def test_params_listing_covers_every_config_field(capsys):
    rows = config_parameters("acrobot")
    assert [r["name"] for r in rows] == [*config_fields(), "recipe"]
    assert all(r["meaning"] for r in rows)
    letters = {r["alias"]: r["name"] for r in rows if r["alias"]}
    paper = dict(K="n_rollouts", H="horizon", L="attempts", U="n_uniform", M="n_directed")
    assert letters == {**paper, "beta": "kernel_gamma", "r": "coef0", "d": "degree"}
    by_name = {r["name"]: r for r in rows}
    # the acrobot's library defaults, not the dataclass's
    assert by_name["dominance"]["default"] == "statistical"
    assert by_name["n_uniform"]["default"] == 800
    assert config_parameters()[3]["default"] == Config().n_rollouts
    assert "``" not in " ".join(r["meaning"] for r in rows)  # docstring markup removed
    assert main(["params", "acrobot"]) == 0
    out = capsys.readouterr().out
    for name in config_fields():
        assert re.search(rf"^  {name}\b", out, re.M), name
    assert "n_rollouts (K): int, default 50" in out


@pytest.mark.parametrize("command", [["fit", "pendulum"], ["table", "--domain", "pendulum"]])
def test_a_bad_value_is_named_as_the_user_typed_it(command, capsys, tmp_path):
    extra = ["--records", str(tmp_path / "r.jsonl")] if command[0] == "table" else []
    assert main([*command, *extra, "--set", "K=abc"]) == 2
    err = capsys.readouterr().err
    assert "K (n_rollouts) must be an integer >= 1, got 'abc'" in err
    assert main([*command, *extra, "--set", "n_rollouts=abc"]) == 2
    assert "error: n_rollouts must be" in capsys.readouterr().err


def test_fit_threads_reach_fit(monkeypatch):
    seen = {}

    def fake_fit(*args, **kwargs):
        seen.update(kwargs)
        raise ValueError("stop here")

    monkeypatch.setattr(torchdrcpi.api, "fit_resolved", fake_fit)  # the CLI's entry
    assert main(["fit", "pendulum", "--threads", "2", "--quiet"]) == 2
    assert seen["threads"] == 2
    assert main(["fit", "pendulum", "--set", "threads=2"]) == 2  # one way to say it


# --- results saved and loaded -----------------------------------------------------------------


@pytest.fixture(scope="module")
def small_result():
    # the pendulum: a few short episodes tell a balancing policy from the falling π0
    params = {**TINY, "U": 60, "evaluation_episodes": 10}
    return torchdrcpi.fit("pendulum", seed=0, progress=False, max_iterations=2, **params)


def _same_evaluation(a, b):
    assert dataclasses.asdict(a) == dataclasses.asdict(b)


def test_save_and_load_round_trip_every_field(small_result, tmp_path):
    r = small_result
    assert r.iterations >= 1, "the fixture must accept at least one candidate"
    path = tmp_path / "result.pt"
    r.save(path)
    q = torchdrcpi.load_result(path)
    for f in dataclasses.fields(r):
        a, b = getattr(r, f.name), getattr(q, f.name)
        if f.name == "policy":
            assert type(a) is type(b)
            states = torch.rand(
                64, 2, dtype=torch.float64, generator=torch.Generator().manual_seed(0)
            )
            lo, hi = r.domain.state_low, r.domain.state_high
            states = lo + (hi - lo) * states
            assert torch.equal(a(states), b(states))
            assert torch.equal(a.decision_function(states), b.decision_function(states))
        elif f.name == "domain":
            assert (a.name, a.params, a.dtype) == (b.name, b.params, b.dtype)
        elif f.name == "history":
            assert len(a) == len(b)
            for x, y in zip(a, b, strict=True):
                for g in dataclasses.fields(x):
                    u, v = getattr(x, g.name), getattr(y, g.name)
                    if g.name == "candidate":
                        assert (v is None) == (not x.accepted or u is None)
                        if v is not None:
                            assert torch.equal(
                                u.decision_function(states), v.decision_function(states)
                            )
                    elif g.name == "boundary":
                        assert (u is None) == (v is None)
                        if u is not None:
                            for h in dataclasses.fields(u):
                                s, t = getattr(u, h.name), getattr(v, h.name)
                                assert torch.equal(s, t) if isinstance(s, torch.Tensor) else s == t
                    elif isinstance(u, torch.Tensor):
                        assert torch.equal(u, v)
                    else:
                        assert u == v, g.name
        elif isinstance(a, Evaluation):
            _same_evaluation(a, b)
        else:
            assert a == b, f.name
    assert q.summary() == r.summary()
    fig = q.plot_learning_curve()
    assert fig.axes


def _tamper(path, out, change):
    payload = torch.load(path, weights_only=True)
    change(payload)
    torch.save(payload, out)


def test_load_refuses_tampered_results(small_result, tmp_path):
    from torchdrcpi._result_file import _checksum

    path = tmp_path / "result.pt"
    small_result.save(path)

    def edit_seed(p):  # an edited field, checksum not recomputed
        meta = json.loads(p["meta"])
        meta["seed"] = 7
        p["meta"] = json.dumps(meta)

    bad = tmp_path / "bad.pt"
    _tamper(path, bad, edit_seed)
    with pytest.raises(ValueError, match="fails its checksum"):
        torchdrcpi.load_result(bad)

    def wrong_type(p):  # a wrong type with a recomputed checksum: the field check catches it
        meta = json.loads(p["meta"])
        meta["iterations"] = "two"
        p["meta"] = json.dumps(meta)
        p["checksum"] = _checksum(p["meta"], p["tensors"], p["policies"])

    _tamper(path, bad, wrong_type)
    with pytest.raises(ValueError, match="iterations must be int, got 'two'"):
        torchdrcpi.load_result(bad)

    def wrong_shape(p):
        p["tensors"]["history.0.probe_states"] = torch.zeros(3, 5, dtype=torch.float64)
        p["checksum"] = _checksum(p["meta"], p["tensors"], p["policies"])

    _tamper(path, bad, wrong_shape)
    with pytest.raises(ValueError, match=r"probe_states must have shape \[n, 2\]"):
        torchdrcpi.load_result(bad)

    data = path.read_bytes()
    bad.write_bytes(data[: len(data) // 2])  # truncated
    with pytest.raises(ValueError, match="not a readable torchdrcpi result"):
        torchdrcpi.load_result(bad)

    class Evil:  # weights_only refuses objects it would have to unpickle by code
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    torch.save({"format": "torchdrcpi-result", "evil": Evil()}, bad)
    with pytest.raises(ValueError, match="not a readable torchdrcpi result"):
        torchdrcpi.load_result(bad)
    small_result.policy.save(bad)  # a policy file is not a result file
    with pytest.raises(ValueError, match="not a torchdrcpi result file"):
        torchdrcpi.load_result(bad)


def test_fit_result_repr_is_concise(small_result):
    text = repr(small_result)
    assert "tensor(" not in text and "AttemptRecord" in text
    assert str(small_result) == small_result.summary()
    history = repr(small_result.history)
    assert "tensor(" not in history
    assert history.count("AttemptRecord(") == len(small_result.history)


# --- the README's and getting started's snippets type-check ------------------------------------


def _python_blocks(path: Path) -> str:
    text = path.read_text()
    return "\n".join(re.findall(r"```python\n(.*?)```", text, re.S))


def test_readme_and_getting_started_snippets_type_check(tmp_path):
    pytest.importorskip("mypy", reason="mypy is in the dev extra")
    config = tmp_path / "mypy.ini"
    # the snippets are checked; the library is read (silently), torch and friends are not
    config.write_text(
        "[mypy]\nfollow_imports = silent\nignore_missing_imports = True\n"
        "[mypy-torch.*,numpy.*,scipy.*,matplotlib.*,pytorch_kinematics.*]\n"
        "follow_imports = skip\n"
    )
    files = []
    for page in (ROOT / "README.md", ROOT / "docs" / "getting_started.md"):
        code = _python_blocks(page)
        assert "torchdrcpi" in code, page
        f = tmp_path / f"snippet_{page.stem}.py"
        f.write_text(code)
        files.append(str(f))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MYPYPATH": str(ROOT)}
    proc = subprocess.run(
        [sys.executable, "-m", "mypy", "--config-file", str(config), "--no-incremental", *files],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
