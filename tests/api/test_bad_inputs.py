"""Bad inputs at every public entry point, refused quickly and by name.

Each case of :data:`CASES` feeds one entry point (``fit``, ``make``, ``step``, the policies,
``load_policy``, the SVM classes, both CLI commands) one class of bad input and asserts a
``ValueError``/``TypeError`` (or exit code 2 with a one-line message) naming the problem,
raised quickly (before any expensive work), with existing files untouched.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch

import torchdrcpi
from tests.sizes import TINY, TINY_ITEMS, set_options
from torchdrcpi import domains
from torchdrcpi.cli import main
from torchdrcpi.policies import RandomGridPolicy, SVMPolicy, load_policy
from torchdrcpi.svm import KernelSVC, OneVsRestSVC

_TABLE = ["table", "--domain", "pendulum", "--kernel", "rbf", "--runs", "1", "--quiet"]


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
        cli(
            ["fit", "pendulum", "--quiet", "--save", "{tmp}/no/such/p.pt", *set_options()], "--save"
        ),
    ),
    Case(
        "outputs checked before work",
        "fit --save a directory",
        cli(["fit", "pendulum", "--quiet", "--save", "{tmp}", *set_options()], "directory"),
    ),
    Case(
        "outputs checked before work",
        "fit --plot missing folder",
        cli(
            ["fit", "pendulum", "--quiet", "--plot", "{tmp}/no/such/p.png", *set_options()],
            "--plot",
        ),
    ),
    Case(
        "outputs checked before work",
        "table --records missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/no/such/r.jsonl", *set_options()],
            "--records",
        ),
    ),
    Case(
        "outputs checked before work",
        "table --json missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", "--json", "{tmp}/no/t.json", *set_options()],
            "--json",
        ),
    ),
    Case(
        "outputs checked before work",
        "table --markdown missing folder",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", "--markdown", "{tmp}/no/t.md", *set_options()],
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
        cli(
            ["fit", "pendulum", "--quiet", *set_options([*TINY_ITEMS, "U=1000000000"])],
            "needs about",
        ),
    ),
    Case(
        "huge sizes and late failures",
        "table --set K=10**9",
        cli(
            [*_TABLE, "--records", "{tmp}/r.jsonl", *set_options([*TINY_ITEMS, "K=1000000000"])],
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
def test_bad_input_is_refused_quickly_by_name(case, tmp_path, pend, pend_policy, request):
    saved = tmp_path / "policy.pt"
    pend_policy.save(saved)
    keep = tmp_path / "keep.txt"
    keep.write_text("previous content\n")
    before = {p: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    request.getfixturevalue("no_work")  # no simulation, no solver iteration before the check
    with pytest.raises(case.error, match=case.match):
        case.run(Ctx(tmp_path, pend, pend_policy, saved))
    for p, data in before.items():  # existing files untouched
        assert p.read_bytes() == data, f"{p.name} changed"
