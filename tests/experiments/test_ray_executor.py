"""The Ray executor of ``experiments.sweep`` / ``torchdrcpi table --executor ray``.

The tests that run Ray start a local instance on 127.0.0.1 (no dashboard, no usage stats);
they are skipped when the ``ray`` extra is not installed (CI installs it).
"""

import json
import os
import signal
import sys
import time
from pathlib import Path

import pytest

from torchdrcpi import _executors, _records_file, experiments
from torchdrcpi.cli import main

# Read when ray is imported: keep the local instance on 127.0.0.1 (loopback node address,
# no lookup of a routable one) and send no usage statistics.
os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
try:
    import ray
except ImportError:
    ray = None

ROOT = Path(__file__).resolve().parents[2]
needs_ray = pytest.mark.skipif(ray is None, reason='Ray is not installed (pip install -e ".[ray]")')
# one local Ray instance at a time: its ports and session folder are the machine's
pytestmark = pytest.mark.xdist_group("ray")

# Small but not trivial: policies improve, some runs succeed and some do not.
SMALL = {
    "K": 10,
    "U": 60,
    "M": 20,
    "L": 1,
    "H": 50,
    "evaluation_episodes": 20,
    "evaluation_steps": 300,
    "max_iterations": 2,
}
# Runs of about a second, long enough to kill one while it runs.
LONGER = {**SMALL, "K": 20, "U": 100, "M": 30, "L": 2, "H": 100, "evaluation_steps": 1000}


def _strip(record):
    return {k: v for k, v in record.items() if k != "time_s"}


def _by_key(records):
    return sorted(records, key=lambda r: (r["domain"], r["kernel"], r["algorithm"], r["seed"]))


@pytest.fixture
def ray_env(monkeypatch):
    """Environment for a local Ray instance that its workers inherit; shut down after."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # never join someone else's cluster
    # Ray workers import torchdrcpi by name: make it this checkout, as in the test process.
    path = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(ROOT) + (os.pathsep + path if path else ""))
    yield
    if ray.is_initialized():
        ray.shutdown()


def test_executor_and_address_are_validated_up_front():
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=1)
    cases = [
        ({"executor": "dask"}, "executor must be one of"),
        ({"address": "auto"}, "address is for executor='ray' only"),
        ({"executor": "ray", "address": "localhost"}, "host:port"),
        ({"executor": "ray", "address": "ray://:10001"}, "host:port"),
        ({"executor": "ray", "address": "10.0.0.1:99999"}, "host:port"),
        ({"executor": "ray", "address": 6379}, "string"),
        ({"executor": "ray", "workers": 2}, "every CPU of the Ray cluster"),
        ({"executor": "ray", "params": {"device": "cuda:1"}}, "device='cuda'"),
    ]
    for kwargs, match in cases:
        with pytest.raises(ValueError, match=match):
            experiments.sweep(jobs, progress=False, **kwargs)
    for address in (None, "auto", "10.0.0.1:6379", "head-node:6379", "ray://head:10001"):
        experiments.check_executor("ray", address)


def test_each_run_asks_ray_for_one_cpu_or_one_gpu_and_is_never_retried_by_ray():
    assert _executors.ray_resources({}) == {"num_cpus": 1, "max_retries": 0}
    assert _executors.ray_resources({"device": "cpu"}) == {"num_cpus": 1, "max_retries": 0}
    cuda = _executors.ray_resources({"device": "cuda"})
    assert cuda == {"num_cpus": 1, "num_gpus": 1, "max_retries": 0}


def test_without_ray_the_error_says_how_to_install_it(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    assert not experiments.ray_available()
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=1)
    path = tmp_path / "runs.jsonl"
    with pytest.raises(ImportError, match=r'pip install .*\[ray\]"'):
        experiments.sweep(jobs, executor="ray", records_path=path, progress=False)
    assert not path.exists()  # refused before anything ran
    argv = ["table", "--domain", "pendulum", "--runs", "1", "--executor", "ray"]
    assert main([*argv, "--records", str(path)]) == 2
    assert '[ray]" (this checkout' in capsys.readouterr().err


@needs_ray
@pytest.mark.slow
def test_ray_records_equal_one_process_records(ray_env, tmp_path, capsys):
    js, path = tmp_path / "t.json", tmp_path / "runs.jsonl"
    argv = ["table", "--domain", "pendulum", "--kernel", "all", "--runs", "2", "--seed", "4"]
    argv += ["--executor", "ray", "--records", str(path), "--json", str(js)]
    for k, v in SMALL.items():
        argv += ["--set", f"{k}={v}"]
    assert main(argv) == 0
    assert not ray.is_initialized()  # the instance the sweep started is shut down
    err = capsys.readouterr().err
    assert "[8/8]" in err and "ETA" in err
    assert json.loads(js.read_text())["config"]["executor"] == "ray"

    jobs = experiments.make_jobs(["pendulum"], ["rbf", "poly"], runs=2, seed=4)
    local = experiments.sweep(jobs, params=SMALL, workers=1, progress=False)
    remote = experiments.read_records(path)
    assert len(remote) == 8 and all(r["status"] == "ok" for r in remote)
    assert any(r["success"] > 0 for r in local) and any(r["success"] < 1 for r in local)
    for a, b in zip(_by_key(local), _by_key(remote), strict=True):
        assert _strip(a) == _strip(b)  # every field, timings aside


def _descendants(pid):
    """Process ids of the descendants of ``pid`` (Linux /proc)."""
    children = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            children.setdefault(ppid, []).append(int(entry))
    out, stack = [], [pid]
    while stack:
        for child in children.get(stack.pop(), []):
            out.append(child)
            stack.append(child)
    return out


def _running_task_workers():
    """Ray worker processes of this test's instance that are running a sweep task now."""
    pids = []
    for pid in _descendants(os.getpid()):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                title = f.read()
        except OSError:
            continue
        if title.startswith(b"ray::_ray_task"):  # Ray titles a busy worker by its task
            pids.append(pid)
    return pids


@needs_ray
@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="finds workers in /proc")
def test_a_killed_ray_worker_is_recorded_failed_and_rerun_on_resume(ray_env, tmp_path):
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert ray.util.get_node_ip_address() == "127.0.0.1"
    jobs = experiments.make_jobs(["pendulum"], ["rbf"], runs=2, seed=0)
    path = tmp_path / "runs.jsonl"
    killed = []

    def kill_one_running_worker(done, total, record):
        deadline = time.monotonic() + 30
        while not killed and time.monotonic() < deadline:
            pids = _running_task_workers()
            if pids:
                os.kill(pids[0], signal.SIGKILL)
                killed.append(pids[0])
            else:
                time.sleep(0.01)

    first = experiments.sweep(
        jobs, params=LONGER, executor="ray", records_path=path, progress=kill_one_running_worker
    )
    assert len(killed) == 1
    assert ray.is_initialized()  # an instance the caller started is left running
    failed = [r for r in first if r["status"] != "ok"]
    assert len(failed) == 1 and "ray task died" in failed[0]["error"]
    assert len(experiments.read_records(path)) == 4  # the failure is recorded, not dropped

    reran = []
    second = experiments.sweep(
        jobs, params=LONGER, executor="ray", records_path=path, progress=lambda *a: reran.append(a)
    )
    assert [(d, t) for d, t, _ in reran] == [(4, 4)]  # only the failed run ran again
    assert _records_file.record_key(reran[0][2]) == _records_file.record_key(failed[0])
    lines = experiments.read_records(path)
    ok = [r for r in lines if r["status"] == "ok"]
    assert len(lines) == 5 and len(ok) == 4  # nothing lost, nothing duplicated
    assert {_records_file.record_key(r) for r in ok} == {j.key for j in jobs}

    # the re-run equals the same job run in this process (the other three are read back
    # from the records; that Ray's records equal one process's is the test above)
    job = next(j for j in jobs if j.key == _records_file.record_key(failed[0]))
    local = experiments.sweep([job], params=LONGER, workers=1, progress=False)
    rerun = next(r for r in second if _records_file.record_key(r) == job.key)
    assert _strip(rerun) == _strip(local[0])
    assert [_strip(r) for r in second if r is not rerun] == [
        _strip(r) for r in first if r["status"] == "ok"
    ]
