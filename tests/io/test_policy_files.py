"""Policy files: a checksum, round trips, FIFOs, symbolic links, stale temporaries and
hostile grid files."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from torchdrcpi import domains, experiments, load_policy
from torchdrcpi.policies import RandomGridPolicy


@pytest.fixture
def saved(pend_policy, tmp_path):
    path = tmp_path / "policy.pt"
    pend_policy.save(path)
    return path


def test_saved_policy_round_trips_and_carries_a_checksum(pend_policy, saved):
    payload = torch.load(saved, weights_only=True)
    assert len(payload["checksum"]) == 64
    s = pend_policy.domain.sample_uniform(50, torch.Generator().manual_seed(1))
    assert torch.equal(load_policy(saved)(s), pend_policy(s))


def test_random_grid_policy_round_trips(tmp_path):
    domain = domains.make("acrobot", noise_std=0.1, dtype=torch.float32)
    policy = RandomGridPolicy(domain, seed=5, resolution=4)
    path = tmp_path / "pi0.pt"
    policy.save(path)
    loaded = load_policy(path)
    assert isinstance(loaded, RandomGridPolicy)
    assert loaded.domain.params == domain.params and loaded.domain.dtype == torch.float32
    states = domain.sample_uniform(2000, torch.Generator().manual_seed(0))
    assert torch.equal(loaded(states), policy(states))
    with pytest.raises(ValueError, match=r"not on the given|not for the given"):
        load_policy(path, domain=domains.make("pendulum"))


def test_fifos_are_refused_as_policy_and_records_files(grid_policy, tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        load_policy(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        experiments.read_records(fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        experiments.sweep(experiments.make_jobs(["pendulum"], ["rbf"], 1), records_path=fifo)
    with pytest.raises(ValueError, match="is a FIFO"):
        grid_policy.save(fifo)  # not replaced by a regular file either
    assert fifo.is_fifo()


def test_saving_through_a_symlink_keeps_the_link(grid_policy, tmp_path):
    real = tmp_path / "store" / "policy.pt"
    real.parent.mkdir()
    real.write_bytes(b"old")
    link = tmp_path / "current.pt"
    link.symlink_to(real)
    grid_policy.save(link)
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert torch.equal(load_policy(real).table, grid_policy.table)
    assert sorted(p.name for p in real.parent.iterdir()) == ["policy.pt"]


def test_stale_temporaries_of_killed_saves_are_removed(grid_policy, tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    stale = tmp_path / f".policy.pt.{dead.pid}.abcd_123.tmp"
    live = tmp_path / f".policy.pt.{os.getpid()}.zzzzzzzz.tmp"  # a save in progress here
    other = tmp_path / f".other.pt.{dead.pid}.abcd_123.tmp"  # another file's
    mine = tmp_path / "notes.tmp"
    for p in (stale, live, other, mine):
        p.write_bytes(b"partial")
    grid_policy.save(tmp_path / "policy.pt")
    assert not stale.exists()
    assert live.exists() and other.exists() and mine.exists()


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("abc", "resolution must be int, got str"),
        (1.5, "resolution must be int, got float"),
        (True, "resolution must be int, got True"),
        (0, "resolution must be an integer >= 1, got 0"),
        (11, "table does not fit the resolution"),
    ],
)
def test_a_grid_file_with_a_bad_resolution_names_the_file_and_field(saved_grid, value, message):
    from torchdrcpi.policies import _checksum

    payload = torch.load(saved_grid, weights_only=True)
    payload["resolution"] = value
    payload["checksum"] = _checksum(payload)  # a forger who knows the format
    torch.save(payload, saved_grid)
    with pytest.raises(ValueError, match=rf"'{saved_grid}' is not a valid .*: {message}"):
        load_policy(saved_grid)
