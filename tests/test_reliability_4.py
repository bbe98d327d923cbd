"""Reliability, fourth pass: sweep parameters that JSON cannot hold as given, records with a
bad line that is not torn, result files that are FIFOs or hold NaN, a platform that could
not be loaded back, and files loaded onto a domain of another dtype."""

import json
import math
import os

import numpy as np
import pytest
import torch

import torchdrcpi
from torchdrcpi import domains, experiments
from torchdrcpi._records_file import append_line, drop_torn_tail, read_records

from .result_files import tampered as _tampered

TINY = dict(K=2, U=20, L=1, max_iterations=1, evaluation_episodes=5, evaluation_steps=50)
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")


def test_a_sweep_records_a_device_object_and_numpy_numbers_and_resumes_them(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    params = {**TINY, "K": np.int64(2), "device": torch.device("cpu")}
    (first,) = experiments.sweep(jobs, params=params, records_path=path, progress=False)
    record = json.loads(path.read_text().splitlines()[0])
    assert record["params"]["device"] == "cpu" and record["params"]["K"] == 2
    seen = []
    (again,) = experiments.sweep(
        jobs, params=params, records_path=path, progress=lambda d, t, r: seen.append(r)
    )
    assert again == first and len(path.read_text().splitlines()) == 1  # resumed, not rerun
    with pytest.raises(TypeError, match=r"params\['K'\] = .* cannot be recorded as JSON"):
        experiments.sweep(jobs, params={**TINY, "K": object()}, progress=False)
    with pytest.raises(TypeError, match=r"params\['U'\] = nan cannot be recorded"):
        experiments.sweep(jobs, params={**TINY, "U": math.nan}, progress=False)


def test_only_a_last_line_without_its_newline_counts_as_torn(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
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


@pytest.fixture(scope="module")
def saved32(tmp_path_factory):
    result = torchdrcpi.fit("pendulum", dtype="float32", progress=False, **TINY)
    path = tmp_path_factory.mktemp("r") / "fit.pt"
    result.save(path)
    return result, path


def test_a_result_loaded_onto_a_domain_of_another_dtype_computes_in_it(saved32, tmp_path):
    result, path = saved32
    f64 = domains.make("pendulum")
    back = torchdrcpi.load_result(path, domain=f64)
    states = f64.sample_uniform(200, torch.Generator().manual_seed(0))
    assert back.domain.dtype == torch.float64
    assert back.policy.decision_function(states).dtype == torch.float64
    assert all(h.probe_states.dtype == torch.float64 for h in back.history)
    # the same decisions as the float32 policy, whose numbers convert exactly
    assert torch.equal(back.policy(states), result.policy(states.float()))
    again = tmp_path / "again.pt"
    back.save(again)  # a float64 file now, consistently
    assert torchdrcpi.load_result(again).policy.decision_function(states).dtype == torch.float64
    policy_file = tmp_path / "p.pt"
    result.policy.save(policy_file)
    p = torchdrcpi.load_policy(policy_file, domain=f64)
    assert p.decision_function(states).dtype == torch.float64


def test_result_files_that_are_fifos_or_hold_nan_are_refused(saved32, tmp_path):
    _, path = saved32
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is a FIFO; give a regular file"):
        torchdrcpi.load_result(fifo)

    def nan_wall(meta):
        meta["wall_time_s"] = math.nan

    with pytest.raises(ValueError, match="wall_time_s must be a finite number, got nan"):
        torchdrcpi.load_result(_tampered(path, tmp_path / "nan.pt", nan_wall))


def test_a_platform_the_loader_would_refuse_is_not_saved(saved32, tmp_path):
    result, _ = saved32
    import copy

    bad = copy.copy(result)
    bad.platform = {**result.platform, "threads": 1}
    out = tmp_path / "bad.pt"
    with pytest.raises(TypeError, match="platform must map str to str; 'threads': 1 is not"):
        bad.save(out)
    assert not out.exists()


def test_load_result_rebuilds_on_the_device_asked_for_and_refuses_two_answers(saved32):
    _, path = saved32
    back = torchdrcpi.load_result(path, device="cpu")
    assert back.domain.device == torch.device("cpu")
    assert all(h.probe_states.device == torch.device("cpu") for h in back.history)
    with pytest.raises(ValueError, match="device is for a domain rebuilt from the file"):
        torchdrcpi.load_result(path, domain=domains.make("pendulum"), device="cpu")
    with pytest.raises(ValueError, match="unknown device 'bogus'"):
        torchdrcpi.load_result(path, device="bogus")
    if torch.cuda.is_available():
        on_gpu = torchdrcpi.load_result(path, device="cuda")
        assert on_gpu.policy.decision_function(on_gpu.history[0].probe_states).is_cuda


def test_a_device_with_its_index_is_the_device_its_tensors_report():
    from torchdrcpi.policies import RandomGridPolicy

    domain = domains.make("pendulum", device="cpu:0")
    assert domain.device == torch.empty(0).device
    s = domain.sample_initial(4, torch.Generator().manual_seed(0))
    domain.step(s, torch.zeros(4, dtype=torch.long))  # refused before: cpu vs cpu:0
    result = torchdrcpi.fit("pendulum", device="cpu:0", progress=False, **TINY)
    assert result.domain.device == torch.device("cpu")
    RandomGridPolicy(domain, seed=0)(s)
    if torch.cuda.is_available():  # "cuda" is cuda:0 for the tensors made there
        assert (
            domains.make("pendulum", device="cuda").device == torch.empty(0, device="cuda").device
        )


def test_the_sequential_test_gives_no_data_where_a_fixed_k_gives_none():
    from torchdrcpi.dominance import TIED, dominance_masks, sequential_decision

    # Q* = 0 under the relative rule (e.g. the acrobot one step from its goal): no data
    gen = torch.Generator().manual_seed(0)
    returns = torch.stack(
        [torch.zeros(10, dtype=torch.float64), -5 + 0.2 * torch.randn(10, generator=gen)]
    )[None].double()
    d = sequential_decision(returns, rule="relative")
    _pos, neg = dominance_masks(returns.mean(2), rule="relative")
    assert d.status.tolist() == [TIED] and not d.negative.any() and not neg.any()
    # one rollout has no spread: the statistical rule labels nothing from it
    one = torch.tensor([[[1.0], [0.0]]], dtype=torch.float64)
    d = sequential_decision(one, rule="statistical", budget_spent=True)
    assert not d.positive.any() and not d.negative.any()
    d = sequential_decision(one, rule="relative", budget_spent=True)  # the relative one does
    assert d.negative.tolist() == [[False, True]]


def test_dominance_and_budget_inputs_that_are_not_numbers_are_refused():
    from torchdrcpi.boundary import split_budget
    from torchdrcpi.dominance import dominance_masks

    q = torch.tensor([[1.0, 0.0]], dtype=torch.float64)
    std = torch.ones_like(q)
    with pytest.raises(ValueError, match="epsilon must be a finite number >= 0"):
        dominance_masks(q, rule="relative", epsilon=math.nan)
    with pytest.raises(ValueError, match="z must be a finite number >= 0"):
        dominance_masks(q, rule="statistical", q_std=std, n_rollouts=5, z=math.nan)
    with pytest.raises(ValueError, match="q_std must hold finite standard deviations >= 0"):
        dominance_masks(q, rule="statistical", q_std=-std, n_rollouts=5)
    with pytest.raises(ValueError, match=r"n_rollouts must be an integer, got 2.5"):
        dominance_masks(q, rule="statistical", q_std=std, n_rollouts=2.5)
    for bad in (math.inf, math.nan):
        with pytest.raises(ValueError, match="weights must be finite"):
            split_budget(torch.tensor([bad, 1.0]), 10)
    assert split_budget(torch.tensor([3.0, 1.0]), 8).tolist() == [6, 2]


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
    import subprocess
    import sys

    script = tmp_path / "sweep_walk.py"
    script.write_text(SWEEP_SCRIPT.format(tests=os.path.dirname(__file__)))
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, check=True
    ).stdout
    rows = json.loads(out.strip().splitlines()[-1])
    assert sorted(r[0] for r in rows) == ["drcpi", "rcpi"]
    assert all(status == "ok" for _, status, _ in rows), rows


def test_the_plan_refuses_records_the_sweep_would_refuse(tmp_path):
    path = tmp_path / "runs.jsonl"
    jobs = [experiments.Job("pendulum", "rbf", "rcpi", 0)]
    experiments.sweep(jobs, params=TINY, records_path=path, progress=False)
    rows, _ = experiments.plan(jobs, params=TINY, records_path=path)
    assert rows[0]["recorded"] == 1 and rows[0]["to_run"] == 0
    other = {**TINY, "K": 3}
    with pytest.raises(ValueError, match="holds runs made with other parameters"):
        experiments.sweep(jobs, params=other, records_path=path, progress=False)
    with pytest.raises(ValueError, match="holds runs made with other parameters"):
        experiments.plan(jobs, params=other, records_path=path)


@pytest.mark.parametrize(
    "name, params, message",
    [
        ("acrobot", {"torque": 0.0}, r"torque must be > 0, got 0.0"),
        ("acrobot", {"torque": -1.0}, r"torque must be > 0, got -1.0"),
        ("acrobot", {"initial_range": 10.0}, r"initial_range must be in \[0, min\(π"),
        ("pendulum", {"theta_max": 4.0}, r"theta_max must be in \(0, π\)"),
        ("pendulum", {"theta_dot_max": 0.1}, r"min\(theta_max, theta_dot_max\) = 0.1\)"),
        ("mountain_car", {"goal": 0.7}, r"goal=0.7, x_max=0.6"),
    ],
)
def test_domain_parameters_outside_their_meaning_are_refused(name, params, message):
    with pytest.raises(ValueError, match=message):
        domains.make(name, **params)


def test_threads_are_bounded_by_the_cpus_this_process_may_run_on(monkeypatch):
    from torchdrcpi import threads

    if not hasattr(os, "sched_getaffinity"):
        pytest.skip("no affinity masks here")
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0})
    assert threads.max_threads() == 1
    with pytest.raises(ValueError, match="threads=2 is more than the 1 logical CPUs this process"):
        threads.check_threads(2)
    threads.check_threads(1)


def test_the_memory_estimate_follows_how_attempts_are_batched():
    from torchdrcpi._batching import estimate_memory
    from torchdrcpi.api import resolve_config

    d = domains.make("pendulum")

    def est(algorithm, **kw):
        return estimate_memory(d, resolve_config(d, algorithm, "rbf", {"U": 2000, "L": 4, **kw}))

    # "auto" never batches RCPI's (uniform) attempts: the same rollouts as one at a time
    auto, one, all_ = (est("rcpi", batch_attempts=b) for b in ("auto", False, True))
    assert auto["rollouts"] == one["rollouts"] and all_["rollouts"] == 4 * one["rollouts"]
    # robust acceptance evaluates every candidate with and without the noise
    robust = est("rcpi", batch_attempts=False, acceptance="robust")
    plain = est("rcpi", batch_attempts=False, acceptance="return")
    assert robust["evaluation"] == 2 * plain["evaluation"]
    # DRCPI's directed attempts evaluate together when their probe sets fit in one U
    together = est("drcpi", batch_attempts="auto", M=100, recovery_attempts=0, acceptance="return")
    apart = est("drcpi", batch_attempts=False, M=100, recovery_attempts=0, acceptance="return")
    assert together["evaluation"] == (4 + 1) / 2 * apart["evaluation"]


def test_numpy_numbers_and_booleans_are_kept_as_python_ones_and_saved(tmp_path):
    from torchdrcpi.config import Config

    c = Config(crn=np.True_, C=np.float32(10.0), n_rollouts=np.int64(4), kernel_gamma=3)
    assert (type(c.crn), type(c.C), type(c.n_rollouts), type(c.kernel_gamma)) == (
        bool,
        float,
        int,
        float,
    )
    result = torchdrcpi.fit("pendulum", progress=False, **{**TINY, "C": np.float32(10.0)})
    result.save(tmp_path / "r.pt")  # was: "Object of type float32 is not JSON serializable"
    assert torchdrcpi.load_result(tmp_path / "r.pt").config == result.config
