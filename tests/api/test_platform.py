"""A fit records where it ran (versions, processor, torch's kernels, threads, device), and its
result file keeps that record."""

import os
import re
import sys

import pytest
import torch

import torchdrcpi
from tests.result_files import tampered as tampered_file
from torchdrcpi._platform import NUMERIC_VARIABLES, describe

SMALL = dict(K=4, U=30, L=2, evaluation_episodes=10, evaluation_steps=100, max_iterations=1)


def test_the_platform_names_the_versions_the_processor_and_the_kernels(monkeypatch):
    for name in NUMERIC_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    info = describe("cpu")
    assert info["torch"] == torch.__version__ and info["torchdrcpi"] == torchdrcpi.__version__
    assert info["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert info["threads"] == str(torch.get_num_threads()) and info["device"] == "cpu"
    assert info["blas"] == ("mkl" if torch.backends.mkl.is_available() else "other")
    assert all(isinstance(v, str) and v for v in info.values())
    assert not set(NUMERIC_VARIABLES) & set(info)
    if sys.platform.startswith("linux"):
        with open("/proc/cpuinfo") as f:
            text = f.read()
        found = re.search(r"^model name\s*:\s*(.+)$", text, re.M)
        family = re.search(r"^cpu family\s*:\s*(\d+)$", text, re.M)
        if found:
            assert info["cpu"].startswith(found.group(1).strip())
        if found and family:  # the generation too, not only the vendor's line
            assert f"(cpu family {family.group(1)}, model " in info["cpu"]
    # a variable that changes the kernels or their rounding is recorded when set
    monkeypatch.setenv("MKL_CBWR", "COMPATIBLE")
    assert describe("cpu")["MKL_CBWR"] == "COMPATIBLE"


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_fit_records_its_platform_and_its_result_file_keeps_it(tmp_path):
    before = torch.get_num_threads()
    result = torchdrcpi.fit("pendulum", seed=0, progress=False, threads=1, **SMALL)
    assert torch.get_num_threads() == before
    assert result.platform["threads"] == "1"  # the fit's own thread count, not the caller's
    assert result.platform["torch"] == torch.__version__
    assert result.platform["device"] == "cpu"
    path = os.path.join(tmp_path, "fit.pt")
    result.save(path)
    assert torchdrcpi.load_result(path).platform == result.platform

    def tampered(change):
        return tampered_file(path, os.path.join(tmp_path, "changed.pt"), change)

    def older_file(meta):  # written before the platform was recorded: loads, empty
        del meta["platform"]

    assert torchdrcpi.load_result(tampered(older_file)).platform == {}

    def not_text(meta):
        meta["platform"]["threads"] = 1

    with pytest.raises(ValueError, match=r"platform\.threads must be str, got 1"):
        torchdrcpi.load_result(tampered(not_text))

    def not_a_dict(meta):
        meta["platform"] = ["cpu"]

    with pytest.raises(ValueError, match="platform must be dict"):
        torchdrcpi.load_result(tampered(not_a_dict))
