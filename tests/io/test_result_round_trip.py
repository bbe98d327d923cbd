"""A fit's result saved and loaded: every field, refusals of tampered files, a concise repr."""

from __future__ import annotations

import dataclasses
import json
import os

import pytest
import torch

import torchdrcpi
from torchdrcpi.evaluation import Evaluation

TINY = dict(K=4, U=30, M=10, L=2, H=20, evaluation_episodes=5, evaluation_steps=100)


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
