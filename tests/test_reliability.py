"""Bad inputs, faults and hostile files at every public entry point.

Each case of :data:`CASES` feeds one entry point (``fit``, ``make``, ``step``, the policies,
``load_policy``, the SVM classes, both CLI commands) one class of bad input and asserts a
``ValueError``/``TypeError`` (or exit code 2 with a one-line message) naming the problem,
raised quickly (before any expensive work), with existing files untouched. The tests below
the table cover faults: a full disk while saving, and kill -9 of a two-worker sweep.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

import torchdrcpi
from torchdrcpi import domains
from torchdrcpi.cli import main
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy, load_policy
from torchdrcpi.svm import KernelSVC, OneVsRestSVC

ROOT = Path(__file__).resolve().parents[1]
TINY = dict(
    K=4, U=20, L=1, evaluation_episodes=5, evaluation_steps=50, max_iterations=1, progress=False
)
TINY_SET = [f"{k}={v}" for k, v in TINY.items() if k != "progress"]  # the same, as --set items


def _sets(items=TINY_SET):
    return [x for item in items for x in ("--set", item)]


# a one-run table of the pendulum, the start of the table cases below
_TABLE = ["table", "--domain", "pendulum", "--kernel", "rbf", "--runs", "1", "--quiet"]


def _svm_policy(domain, seed=0, n=300):
    gen = torch.Generator().manual_seed(seed)
    z = domain.scale(domain.sample_uniform(n, gen))
    rule = torch.where(z[:, 0] > 0.2, 2, torch.where(z[:, 0] < -0.2, 0, 1))
    sets = [(z, torch.where(rule == a, 1.0, -1.0).to(z.dtype)) for a in range(domain.n_actions)]
    return SVMPolicy(domain, OneVsRestSVC(kernel="rbf", C=10.0, gamma=1.0).fit(sets))


@pytest.fixture(scope="module")
def pend():
    return domains.make("pendulum")


@pytest.fixture(scope="module")
def policy(pend):
    return _svm_policy(pend)


@pytest.fixture
def saved(policy, tmp_path):
    path = tmp_path / "policy.pt"
    policy.save(path)
    return path


def _tampered(saved: Path, edit: Callable[[dict], None], rehash: bool = True) -> Path:
    """A copy of ``saved`` with ``edit`` applied to its payload; the checksum updated too
    (a forger who knows the format) unless ``rehash`` is False."""
    payload = torch.load(saved, weights_only=True)
    edit(payload)
    if rehash and "checksum" in payload:
        from torchdrcpi.policies import _checksum

        payload["checksum"] = _checksum(payload)
    out = saved.with_name("tampered.pt")
    torch.save(payload, out)
    return out


def _est(p, i=0):
    return p["classifier"]["estimators"][i]


def _cfg(p):
    return p["classifier"]["config"]


# --------------------------------------------------------------------------- the table
@dataclass
class Case:
    group: str
    name: str
    run: Callable  # (ctx) -> None; must raise
    error: type | tuple = (ValueError, TypeError)
    match: str | None = None


@dataclass
class Ctx:
    tmp: Path
    pend: domains.Domain
    policy: SVMPolicy
    saved: Path


def cli(argv: list[str], match: str):
    """Run the CLI; it must exit 2 with ``torchdrcpi: error: ...match...``, no traceback."""

    def run(ctx: Ctx):
        import io
        from contextlib import redirect_stderr, redirect_stdout

        err = io.StringIO()
        argv_ = [a.replace("{tmp}", str(ctx.tmp)) for a in argv]
        with redirect_stderr(err), redirect_stdout(io.StringIO()):
            code = main(argv_)
        text = err.getvalue()
        assert code == 2, f"exit code {code}, stderr {text!r}"
        assert "torchdrcpi: error:" in text and "Traceback" not in text, text
        import re

        assert re.search(match, text), text
        raise ValueError(text)  # the table's check: a clean, named refusal

    return run


def _step(states, actions=None, generator=None, name="pendulum"):
    def run(ctx: Ctx):
        env = domains.make(name)
        s = torch.tensor(states, dtype=torch.float64)
        a = torch.zeros(s.shape[0], dtype=torch.long) if actions is None else actions
        env.step(s, a, generator)

    return run


def _load(edit, match, rehash=True):
    def run(ctx: Ctx):
        load_policy(_tampered(ctx.saved, edit, rehash))

    return Case("tampered or truncated policy files", match, run, ValueError, match)


def _records(lines: list[str], match: str):
    def run(ctx: Ctx):
        path = ctx.tmp / "runs.jsonl"
        path.write_text("".join(line + "\n" for line in lines))
        from torchdrcpi import experiments

        experiments.sweep(
            experiments.make_jobs(["pendulum"], ["rbf"], 1),
            params={k: v for k, v in TINY.items() if k != "progress"},
            records_path=path,
            progress=False,
        )

    return Case("odd arguments and records", f"records {match}", run, ValueError, match)


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


NAN, INF = math.nan, math.inf
CASES = [
    # ---- outputs checked before any work (the CLI trains nothing, sweeps nothing)
    Case(
        "outputs checked before work",
        "fit --save missing folder",
        cli(["fit", "pendulum", "--quiet", "--save", "{tmp}/no/such/p.pt", *_sets()], "--save"),
    ),
    Case(
        "outputs checked before work",
        "fit --save a directory",
        cli(["fit", "pendulum", "--quiet", "--save", "{tmp}", *_sets()], "directory"),
    ),
    Case(
        "outputs checked before work",
        "fit --plot missing folder",
        cli(["fit", "pendulum", "--quiet", "--plot", "{tmp}/no/such/p.png", *_sets()], "--plot"),
    ),
    Case(
        "outputs checked before work",
        "table --records missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/no/such/r.jsonl", *_sets()],
            "--records",
        ),
    ),
    Case(
        "outputs checked before work",
        "table --json missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", "--json", "{tmp}/no/t.json", *_sets()],
            "--json",
        ),
    ),
    Case(
        "outputs checked before work",
        "table --markdown missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", "--markdown", "{tmp}/no/t.md", *_sets()],
            "--markdown",
        ),
    ),
    Case(
        "outputs checked before work",
        "sweep records_path missing folder",
        lambda ctx: __import__("torchdrcpi.experiments").experiments.sweep(
            __import__("torchdrcpi.experiments").experiments.make_jobs(["pendulum"], ["rbf"], 1),
            params={k: v for k, v in TINY.items() if k != "progress"},
            records_path=ctx.tmp / "no" / "r.jsonl",
            progress=False,
        ),
        ValueError,
        "does not exist",
    ),
    # ---- values that passed validation and failed late or deep
    Case(
        "huge sizes and late failures",
        "K=10**9",
        lambda ctx: torchdrcpi.fit("pendulum", **{**TINY, "K": 10**9}),
        ValueError,
        "needs about",
    ),
    Case(
        "huge sizes and late failures",
        "U=10**9",
        lambda ctx: torchdrcpi.fit("pendulum", **{**TINY, "U": 10**9}),
        ValueError,
        "needs about",
    ),
    Case(
        "huge sizes and late failures",
        "evaluation_episodes=10**9",
        lambda ctx: torchdrcpi.fit("pendulum", **{**TINY, "evaluation_episodes": 10**9}),
        ValueError,
        "needs about",
    ),
    Case(
        "huge sizes and late failures",
        "acrobot initial_resolution=10**6",
        lambda ctx: torchdrcpi.fit("acrobot", **{**TINY, "initial_resolution": 10**6}),
        ValueError,
        "initial policy grid",
    ),
    Case(
        "huge sizes and late failures",
        "RandomGridPolicy resolution=10**6 on acrobot",
        lambda ctx: RandomGridPolicy(domains.make("acrobot"), 0, 10**6),
        ValueError,
        "initial policy grid",
    ),
    Case(
        "huge sizes and late failures",
        "CLI fit --set U=10**9",
        cli(["fit", "pendulum", "--quiet", *_sets([*TINY_SET, "U=1000000000"])], "needs about"),
    ),
    Case(
        "huge sizes and late failures",
        "table --set K=10**9",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", *_sets([*TINY_SET, "K=1000000000"])],
            "needs about",
        ),
    ),
    # ---- devices
    *[
        Case("devices", f"{entry} device={dev!r}", run, ValueError, "available")
        for dev in ("cuda", "cuda:7", "meta", "nonsense")
        for entry, run in (
            ("fit", lambda ctx, dev=dev: torchdrcpi.fit("pendulum", device=dev, **TINY)),
            ("make", lambda ctx, dev=dev: domains.make("pendulum", device=dev)),
            ("load_policy", lambda ctx, dev=dev: load_policy(ctx.saved, device=dev)),
        )
        if not (dev.startswith("cuda") and dev == "cuda" and torch.cuda.is_available())
    ],
    Case("devices", "make device=3 (not a name)", lambda ctx: domains.make("pendulum", device=3)),
    Case("devices", "CLI fit --device nonsense", cli(["fit", "pendulum", "--device", "x"], "x")),
    Case("devices", "CLI fit --device meta", cli(["fit", "pendulum", "--device", "meta"], "meta")),
    # ---- tampered, truncated and foreign policy files
    _load(lambda p: _cfg(p).update(gamma=-5.0), "gamma"),
    _load(lambda p: _cfg(p).update(gamma=NAN), "gamma"),
    _load(lambda p: _cfg(p).update(C=0.0), "C"),
    _load(lambda p: _cfg(p).update(kernel="sigmoid"), "kernel"),
    _load(lambda p: _cfg(p).update(degree=0), "degree"),
    _load(lambda p: _cfg(p).update(tensor_dtype="int8"), "tensor_dtype"),
    _load(lambda p: _cfg(p).update(n_features_in=3), "n_features_in"),
    _load(lambda p: _est(p)["support_vectors"].fill_(NAN), "support_vectors"),
    _load(lambda p: _est(p)["intercept"].fill_(INF), "intercept"),
    _load(lambda p: _est(p)["dual_coef"].fill_(NAN), "dual_coef"),
    _load(lambda p: p["classifier"].update(estimators=[]), "estimators"),
    _load(lambda p: p["classifier"]["estimators"].pop(), "estimators"),
    _load(lambda p: _est(p).update(dual_coef=_est(p)["dual_coef"][:-1]), "dual_coef"),
    _load(
        lambda p: _est(p).update(support_vectors=torch.zeros(len(_est(p)["support"]), 3).double()),
        "support_vectors",
    ),
    _load(lambda p: _est(p).update(support_vectors="x"), "support_vectors"),
    _load(lambda p: p.update(dtype="int64"), "dtype"),
    _load(lambda p: p.update(domain_params="{not json"), "domain_params"),
    _load(lambda p: p.update(domain_params='{"initial_range": 100.0}'), "domain_params"),
    _load(lambda p: p.update(version=99), "version"),
    _load(lambda p: p.update(format="other"), "not a torchdrcpi policy"),
    _load(lambda p: p.pop("classifier"), "classifier"),
    _load(lambda p: _est(p)["support_vectors"].mul_(1.5), "checksum", rehash=False),
    _load(lambda p: _cfg(p).update(gamma=2.0), "checksum", rehash=False),
    Case(
        "tampered or truncated policy files",
        "truncated file",
        lambda ctx: load_policy(
            _write(ctx.tmp / "t.pt", ctx.saved.read_bytes()[: ctx.saved.stat().st_size // 2])
        ),
        ValueError,
        "not a readable",
    ),
    Case(
        "tampered or truncated policy files",
        "empty file",
        lambda ctx: load_policy(_write(ctx.tmp / "e.pt", b"")),
        ValueError,
        "not a readable",
    ),
    Case(
        "tampered or truncated policy files",
        "a directory",
        lambda ctx: load_policy(ctx.tmp),
        ValueError,
        "directory",
    ),
    # ---- NaN and inf
    *[
        Case("NaN and inf inputs", f"{who} on {v}", run, ValueError, "NaN or infinite")
        for v in (NAN, INF, -INF)
        for who, run in (
            (
                "SVMPolicy",
                lambda ctx, v=v: ctx.policy(torch.tensor([[0.0, v]], dtype=torch.float64)),
            ),
            (
                "SVMPolicy.decision_function",
                lambda ctx, v=v: ctx.policy.decision_function(
                    torch.tensor([[v, 0.0]], dtype=torch.float64)
                ),
            ),
            (
                "RandomGridPolicy",
                lambda ctx, v=v: RandomGridPolicy(ctx.pend, 0)(
                    torch.tensor([[v, 0.0]], dtype=torch.float64)
                ),
            ),
            ("step", _step([[0.0, v]])),
        )
    ],
    Case(
        "NaN and inf inputs",
        "step (0.1, 1e200) overflows",
        _step([[0.1, 1e200]]),
        ValueError,
        "overflow",
    ),
    Case(
        "NaN and inf inputs",
        "transition with NaN control",
        lambda ctx: ctx.pend.transition(
            torch.zeros(1, 2, dtype=torch.float64), torch.tensor([NAN], dtype=torch.float64)
        ),
        ValueError,
        "NaN",
    ),
    # ---- odd arguments
    Case(
        "odd arguments and records",
        "step generator=0",
        _step([[0.0, 0.0]], generator=0),
        TypeError,
        "generator",
    ),
    Case(
        "odd arguments and records",
        "SVMPolicy with an unfitted classifier",
        lambda ctx: SVMPolicy(ctx.pend, OneVsRestSVC()),
        ValueError,
        "not fitted",
    ),
    Case(
        "odd arguments and records",
        "SVMPolicy with a non-classifier",
        lambda ctx: SVMPolicy(ctx.pend, "svm"),
        TypeError,
        "classifier",
    ),
    Case(
        "odd arguments and records",
        "save(None)",
        lambda ctx: ctx.policy.save(None),
        TypeError,
        "path",
    ),
    Case(
        "odd arguments and records",
        "save(a directory)",
        lambda ctx: ctx.policy.save(ctx.tmp),
        ValueError,
        "directory",
    ),
    Case(
        "odd arguments and records",
        "save into a missing folder",
        lambda ctx: ctx.policy.save(ctx.tmp / "no" / "p.pt"),
        ValueError,
        "does not exist",
    ),
    Case(
        "odd arguments and records",
        "load_policy(domain='pendulum')",
        lambda ctx: load_policy(ctx.saved, domain="pendulum"),
        TypeError,
        "domain must be a Domain",
    ),
    Case(
        "odd arguments and records",
        "load_policy(domain=mountain car)",
        lambda ctx: load_policy(ctx.saved, domain=domains.make("mountain_car")),
        ValueError,
        "trained on domain 'pendulum'",
    ),
    Case(
        "odd arguments and records",
        "fit progress='yes'",
        lambda ctx: torchdrcpi.fit("pendulum", **{**TINY, "progress": "yes"}),
        TypeError,
        "progress",
    ),
    Case(
        "odd arguments and records",
        "fit dtype=torch.int64",
        lambda ctx: torchdrcpi.fit("pendulum", dtype=torch.int64, **TINY),
        ValueError,
        "dtype",
    ),
    Case(
        "odd arguments and records",
        "RandomGridPolicy resolution=2.7",
        lambda ctx: RandomGridPolicy(ctx.pend, 0, 2.7),
        TypeError,
        "resolution",
    ),
    Case(
        "odd arguments and records",
        "RandomGridPolicy seed=-1",
        lambda ctx: RandomGridPolicy(ctx.pend, -1),
        ValueError,
        "seed",
    ),
    Case(
        "odd arguments and records",
        "pendulum initial_range beyond the fall angle",
        lambda ctx: domains.make("pendulum", initial_range=2.0),
        ValueError,
        "initial_range",
    ),
    Case(
        "odd arguments and records",
        "CLI --set dtype=float32",
        cli(["fit", "pendulum", "--set", "dtype=float32"], "--dtype"),
    ),
    Case(
        "odd arguments and records",
        "CLI --set seed=1",
        cli(["fit", "pendulum", "--set", "seed=1"], "--seed"),
    ),
    Case(
        "odd arguments and records",
        "table --set algorithm=rcpi",
        cli(
            "table --domain pendulum --runs 1 --records {tmp}/r.jsonl --set algorithm=rcpi".split(),
            "algorithm",
        ),
    ),
    _records(["[1, 2]", ""], "not a record"),
    _records(["null", ""], "not a record"),
    _records(['{"version": 1, "domain": "pendulum"}', ""], "kernel"),
    _records(
        [
            '{"version": 2, "domain": "pendulum", "kernel": "rbf", "algorithm": "rcpi", '
            '"seed": 0, "status": "ok"}',
            "",
        ],
        "version",
    ),
    _records(
        [
            '{"version": 1, "domain": "pendulum", "kernel": "rbf", "algorithm": "rcpi", '
            '"seed": 0, "status": "ok"}',
            "",
        ],
        "lacks",
    ),
    # ---- the SVM classes (their own validation; the fit layer reports their errors)
    Case(
        "SVM classes",
        "OneVsRestSVC.fit with C=-1",
        lambda ctx: OneVsRestSVC(C=-1.0).fit(
            [(torch.zeros(2, 2).double(), torch.tensor([1.0, -1.0]).double())]
        ),
        ValueError,
        "C",
    ),
    Case(
        "SVM classes",
        "KernelSVC.fit with gamma=inf",
        lambda ctx: KernelSVC(gamma=INF).fit(
            torch.zeros(2, 2).double(), torch.tensor([1.0, -1.0]).double()
        ),
        ValueError,
        "gamma",
    ),
    Case(
        "SVM classes",
        "fit kernel_gamma=nan",
        lambda ctx: torchdrcpi.fit("pendulum", kernel_gamma=NAN, **TINY),
        ValueError,
        "kernel_gamma",
    ),
    Case(
        "SVM classes",
        "fit C=True",
        lambda ctx: torchdrcpi.fit("pendulum", C=True, **TINY),
        ValueError,
        "C",
    ),
]


def _ids():
    return [f"{c.group} | {c.name}" for c in CASES]


@pytest.mark.parametrize("case", CASES, ids=_ids())
def test_bad_input_is_refused_quickly_by_name(case, tmp_path, pend, policy, request):
    saved = tmp_path / "policy.pt"
    policy.save(saved)
    keep = tmp_path / "keep.txt"
    keep.write_text("previous content\n")
    before = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    request.getfixturevalue("no_work")  # no simulation, no solver iteration before the check
    with pytest.raises(case.error, match=case.match):
        case.run(Ctx(tmp_path, pend, policy, saved))
    for p, data in before.items():  # existing files untouched
        assert p.read_bytes() == data, f"{p.name} changed"


def test_svm_refuses_boolean_C():
    X = torch.randn(6, 2, generator=torch.Generator().manual_seed(0)).double()
    with pytest.raises(ValueError, match="C"):
        KernelSVC(C=True).fit(X, torch.tensor([1.0, -1.0] * 3).double())


def test_svm_predict_refuses_nan():
    X = torch.randn(6, 2, generator=torch.Generator().manual_seed(1)).double()
    m = KernelSVC().fit(X, torch.tensor([1.0, -1.0] * 3).double())
    with pytest.raises(ValueError, match="NaN"):
        m.predict(torch.full((1, 2), NAN).double())


# ----------------------------------------------------------------------- good inputs
def test_the_largest_seeds_run_end_to_end():
    for seed in (2**64 - 1, 2**64, 2**200):
        r = torchdrcpi.fit("pendulum", seed=seed, **TINY)
        assert r.seed == seed and math.isfinite(r.evaluation.mean_return)


def test_saved_policy_round_trips_and_carries_a_checksum(policy, saved):
    payload = torch.load(saved, weights_only=True)
    assert len(payload["checksum"]) == 64
    s = policy.domain.sample_uniform(50, torch.Generator().manual_seed(1))
    assert torch.equal(load_policy(saved)(s), policy(s))


def test_a_failing_plot_still_saves_the_policy(tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    def fail(*args, **kwargs):  # the write fails after training (a bad format is refused before)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", fail)
    save, plot = tmp_path / "p.pt", tmp_path / "figure.png"
    argv = ["fit", "pendulum", "--quiet", "--save", str(save), "--plot", str(plot), *_sets()]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and "could not write the figure" in err and "Traceback" not in err
    load_policy(save)  # written and loadable


def test_json_and_markdown_outputs_are_replaced_atomically(tmp_path, monkeypatch):
    from torchdrcpi._io import atomic_write

    target = tmp_path / "table.json"
    target.write_text("old")

    def torn(f):
        f.write(b"half of the new content")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        atomic_write(target, torn)
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.json"]  # no temporary left
    atomic_write(target, "new")
    assert target.read_text() == "new"


# ------------------------------------------------------------------------ full disk
_SAVE_BIG = """
import resource, signal, sys, torch
sys.path.insert(0, {root!r})
from tests.test_reliability import _svm_policy
from torchdrcpi import domains
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
policy = _svm_policy(domains.make("pendulum"), seed=1, n=2000)
{limit}
try:
    policy.save({path!r})
except OSError as exc:
    print("save failed:", exc)
    sys.exit(3)
"""


def _run_save_big(path: Path, limit: str) -> subprocess.CompletedProcess:
    code = _SAVE_BIG.format(root=str(ROOT), path=str(path), limit=limit)
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)


def test_overwriting_a_policy_when_writes_fail_midway_keeps_the_old_file(policy, tmp_path):
    """A file-size limit makes every write past 4 KiB fail (EFBIG) mid-file, like a full disk."""
    path = tmp_path / "policy.pt"
    policy.save(path)
    before = path.read_bytes()
    assert len(before) > 4096
    limit = "resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.RLIM_INFINITY))"
    proc = _run_save_big(path, limit)
    assert proc.returncode == 3, proc.stderr
    assert path.read_bytes() == before
    load_policy(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.pt"]


@contextlib.contextmanager
def _tiny_tmpfs(folder: Path, size: str):
    folder.mkdir()
    try:
        mounted = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(folder)],
            capture_output=True,
        )
    except OSError:
        mounted = None
    if mounted is None or mounted.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", str(folder)], check=False)


def test_overwriting_a_policy_on_a_full_disk_keeps_the_old_file(policy, tmp_path):
    with _tiny_tmpfs(tmp_path / "disk", "256k") as disk:
        path = disk / "policy.pt"
        policy.save(path)
        before = path.read_bytes()
        with contextlib.suppress(OSError), open(disk / "filler", "wb") as f:
            while True:  # fill the disk to the last byte
                f.write(b"\0" * 4096)
                f.flush()
        proc = _run_save_big(path, "")
        assert proc.returncode == 3 and "No space" in proc.stdout, proc.stdout + proc.stderr
        assert path.read_bytes() == before
        load_policy(path)
        assert sorted(p.name for p in disk.iterdir()) == ["filler", "policy.pt"]


# ------------------------------------------------------------------------- kill -9
@pytest.mark.slow
def test_kill_9_of_a_two_worker_sweep_loses_and_duplicates_nothing(tmp_path):
    records = tmp_path / "runs.jsonl"
    argv = [
        sys.executable, "-m", "torchdrcpi.cli", "table", "--domain", "pendulum",
        "--kernel", "rbf", "--runs", "6", "--workers", "2", "--quiet",
        "--records", str(records), *_sets(),
    ]  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if records.exists() and records.read_text().count("\n") >= 2:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the sweep finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and both workers
    proc.wait()
    partial = [json.loads(line) for line in records.read_text().splitlines() if line.strip()]
    assert 2 <= len(partial) < 12
    done = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    from torchdrcpi.experiments import read_records

    final = read_records(records)
    keys = [(r["algorithm"], r["seed"]) for r in final if r["status"] == "ok"]
    assert len(keys) == len(set(keys)) == 12  # nothing lost, nothing run twice
    assert final[: len(partial)] == partial  # the records written before the kill stand
