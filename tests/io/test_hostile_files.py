"""Hostile policy and result files whose checksum a forger sealed again: every one is
refused with a ValueError that names the file and the field, never a raw error."""

from __future__ import annotations

import sys

import pytest
import torch

from tests.result_files import tampered
from torchdrcpi import domains, load_result
from torchdrcpi.policies import SVMPolicy, load_policy
from torchdrcpi.svm import OneVsRestSVC

DEEP = "[" * 100_000 + "]" * 100_000
LONG_INT = 10**5000  # beyond Python's 4,300-digit limit for int <-> str


@pytest.fixture(autouse=True)
def _digit_limit():
    # a forger may lift the limit to seal a file; the loader must not need to
    limit = sys.get_int_max_str_digits()
    yield
    sys.set_int_max_str_digits(limit)


@pytest.fixture(scope="module")
def saved_policy(tmp_path_factory):
    domain = domains.make("pendulum")
    gen = torch.Generator().manual_seed(0)
    z = domain.scale(domain.sample_uniform(200, gen))
    rule = torch.where(z[:, 0] > 0.2, 2, torch.where(z[:, 0] < -0.2, 0, 1))
    sets = [(z, torch.where(rule == a, 1.0, -1.0).to(z.dtype)) for a in range(3)]
    path = tmp_path_factory.mktemp("policy") / "policy.pt"
    SVMPolicy(domain, OneVsRestSVC(kernel="rbf", C=10.0, gamma=1.0).fit(sets)).save(path)
    return path


def _forged(saved, tmp_path, edit):
    from torchdrcpi.policies import _checksum

    payload = torch.load(saved, weights_only=True)
    edit(payload)
    sys.set_int_max_str_digits(0)
    try:
        payload["checksum"] = _checksum(payload)
    except (RuntimeError, NotImplementedError):  # no bytes to hash: sparse, meta
        payload["checksum"] = "0" * 64
    finally:
        sys.set_int_max_str_digits(4300)
    out = tmp_path / "forged.pt"
    torch.save(payload, out)
    return out


def _config(key, value):
    def edit(p):
        p["classifier"]["config"][key] = value

    return edit


def _estimator(key, value):
    def edit(p):
        p["classifier"]["estimators"][0][key] = value

    return edit


def _set(key, value):
    def edit(p):
        p[key] = value

    return edit


def _sparse(p):
    e = p["classifier"]["estimators"][0]
    e["support_vectors"] = e["support_vectors"].to_sparse()


def _meta(p):
    e = p["classifier"]["estimators"][0]
    e["dual_coef"] = torch.empty_like(e["dual_coef"], device="meta")


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (_config("C", 10**400), "classifier.config.C"),
        (_config("gamma", 10**400), "classifier.config.gamma"),
        (_config("coef0", 10**400), "classifier.config.coef0"),
        # (torch.load refuses a pickled int beyond the digit limit: no field to name)
        (_config("degree", LONG_INT), ""),
        (_estimator("n_iter", LONG_INT), ""),
        (_set("domain_params", DEEP), "domain_params"),
        (_set("domain_params", '{"mass": ' + "9" * 5000 + "}"), "domain_params"),
        (_sparse, r"classifier.estimators\[0\].support_vectors"),
        (_meta, r"classifier.estimators\[0\].dual_coef"),
        (_set("extra", torch.eye(2).to_sparse_csr()), "extra"),
        (_set("extra", torch.zeros(2, device="meta")), "extra"),
    ],
    ids=[
        "C-1e400",
        "gamma-1e400",
        "coef0-1e400",
        "degree-5000-digits",
        "n_iter-5000-digits",
        "domain_params-nested",
        "domain_params-5000-digits",
        "sparse-support-vectors",
        "meta-dual-coef",
        "sparse-csr-extra",
        "meta-extra",
    ],
)
def test_a_hostile_policy_file_is_refused_naming_file_and_field(
    saved_policy, tmp_path, edit, field
):
    path = _forged(saved_policy, tmp_path, edit)
    pattern = rf"'{path}' is not a (valid|readable) torchdrcpi policy: {field}"
    with pytest.raises(ValueError, match=pattern):
        load_policy(path)


def test_a_domain_parameter_beyond_float_range_names_the_file(saved_policy, tmp_path):
    path = _forged(saved_policy, tmp_path, _set("domain_params", '{"mass": ' + "9" * 400 + "}"))
    with pytest.raises(ValueError, match=rf"'{path}' is not a valid torchdrcpi policy"):
        load_policy(path)


@pytest.fixture(scope="module")
def saved_result(tmp_path_factory):
    import torchdrcpi

    params = {"K": 4, "U": 20, "M": 5, "L": 1, "H": 10, "evaluation_episodes": 3}
    r = torchdrcpi.fit(
        "pendulum", seed=0, progress=False, max_iterations=1, evaluation_steps=50, **params
    )
    path = tmp_path_factory.mktemp("result") / "result.pt"
    r.save(path)
    return path


def _meta_text(saved, tmp_path, text):
    from torchdrcpi._result_file import _checksum

    payload = torch.load(saved, weights_only=True)
    payload["meta"] = text
    payload["checksum"] = _checksum(text, payload["tensors"], payload["policies"])
    out = tmp_path / "forged.pt"
    torch.save(payload, out)
    return out


@pytest.mark.parametrize(
    "text",
    [DEEP, '{"seed": ' + "9" * 5000 + "}"],
    ids=["nested-100000-deep", "int-5000-digits"],
)
def test_a_result_file_with_hostile_meta_is_refused_naming_the_file(saved_result, tmp_path, text):
    path = _meta_text(saved_result, tmp_path, text)
    with pytest.raises(ValueError, match=rf"'{path}' is not a valid torchdrcpi result: meta "):
        load_result(path)


def test_a_result_number_beyond_float_range_names_the_field(saved_result, tmp_path):
    out = tampered(saved_result, tmp_path / "forged.pt", lambda m: m.update(wall_time_s=10**400))
    with pytest.raises(ValueError, match=r"is not a valid torchdrcpi result: wall_time_s must"):
        load_result(out)


def test_a_result_file_with_a_sparse_tensor_is_refused(saved_result, tmp_path):
    payload = torch.load(saved_result, weights_only=True)
    name = next(iter(payload["tensors"]))
    payload["tensors"][name] = payload["tensors"][name].to_sparse()
    payload["checksum"] = "0" * 64  # (the checksum cannot even be computed on it)
    out = tmp_path / "forged.pt"
    torch.save(payload, out)
    with pytest.raises(ValueError, match=rf"is not a valid torchdrcpi result: tensors.{name} "):
        load_result(out)
