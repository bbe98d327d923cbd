"""Writes that fail midway (a full disk, a file-size limit) leave the old file whole."""

from __future__ import annotations

import contextlib
import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.paths import ROOT
from torchdrcpi.policies import load_policy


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


_SAVE_BIG = """
import resource, signal, sys, torch
sys.path.insert(0, {root!r})
from tests.policies.fitted import band_policy
from torchdrcpi import domains
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
policy = band_policy(domains.make("pendulum"), seed=1, n=2000)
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


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_overwriting_a_policy_when_writes_fail_midway_keeps_the_old_file(pend_policy, tmp_path):
    """A file-size limit makes every write past 4 KiB fail (EFBIG) mid-file, like a full disk."""
    path = tmp_path / "policy.pt"
    pend_policy.save(path)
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


@pytest.mark.slow  # tens of seconds on a 2-core machine: in the full suite, not the fast one
def test_overwriting_a_policy_on_a_full_disk_keeps_the_old_file(pend_policy, tmp_path):
    with _tiny_tmpfs(tmp_path / "disk", "256k") as disk:
        path = disk / "policy.pt"
        pend_policy.save(path)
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
