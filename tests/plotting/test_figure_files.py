"""Figure files: written atomically, their format and target checked before drawing."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from torchdrcpi import _plot_base, plotting


def _half_then_fail(self, fname, *args, **kwargs):
    """A savefig that writes part of a file, then fails as on a full disk."""
    if hasattr(fname, "write"):
        fname.write(b"\x89PNG half a figure")
    else:
        Path(fname).write_bytes(b"\x89PNG half a figure")
    raise OSError(errno.ENOSPC, "No space left on device")


def test_a_failing_figure_write_keeps_the_old_figure(grid_policy, pend, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    path = tmp_path / "traj.png"
    plotting.plot_trajectory(grid_policy, pend, path, episodes=1, max_steps=5)
    before = path.read_bytes()
    assert before.startswith(b"\x89PNG") and len(before) > 1000
    monkeypatch.setattr(Figure, "savefig", _half_then_fail)
    with pytest.raises(OSError, match="No space"):
        plotting.plot_trajectory(grid_policy, pend, path, episodes=1, max_steps=5)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["traj.png"]  # no temporary left


def test_every_figure_entry_point_writes_atomically(tiny_result, tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    writers = {
        "plot": tiny_result.plot,
        "curve": tiny_result.plot_learning_curve,
        "trajectory": lambda p: tiny_result.plot_trajectory(p, episodes=1, max_steps=5),
    }
    for name in writers:
        (tmp_path / f"{name}.png").write_bytes(b"old figure")
    monkeypatch.setattr(Figure, "savefig", _half_then_fail)
    for name, write in writers.items():
        with pytest.raises(OSError):
            write(tmp_path / f"{name}.png")
        assert (tmp_path / f"{name}.png").read_bytes() == b"old figure", name
    assert len(list(tmp_path.iterdir())) == len(writers)


def test_figure_format_and_target_are_checked_before_drawing(tiny_result, tmp_path, monkeypatch):
    def no_drawing(*args, **kwargs):
        raise AssertionError("drawing started")

    monkeypatch.setattr(_plot_base, "pyplot", no_drawing)
    with pytest.raises(ValueError, match=r"extension 'xyz'.*png"):
        tiny_result.plot(tmp_path / "f.xyz")
    with pytest.raises(ValueError, match="no extension"):
        tiny_result.plot_learning_curve(tmp_path / "figure")
    folder = tmp_path / "figures"
    folder.mkdir()
    with pytest.raises(ValueError, match="is a directory"):
        tiny_result.plot(folder)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figures"]  # no figures.png


def test_figure_format_follows_the_extension(grid_policy, pend, tmp_path):
    plotting.plot_trajectory(grid_policy, pend, tmp_path / "t.PDF", episodes=1, max_steps=3)
    assert (tmp_path / "t.PDF").read_bytes().startswith(b"%PDF")
