"""The CLI's output paths and thread counts: refused before training in one line, and a
figure that cannot be written does not lose the saved policy."""

from __future__ import annotations

import errno

import pytest

from tests.sizes import TINY_SET, set_options
from torchdrcpi import experiments
from torchdrcpi.cli import main
from torchdrcpi.policies import load_policy


def test_a_failing_plot_still_saves_the_policy(tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    def fail(*args, **kwargs):  # the write fails after training (a bad format is refused before)
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(Figure, "savefig", fail)
    save, plot = tmp_path / "p.pt", tmp_path / "figure.png"
    argv = ["fit", "pendulum", "--quiet", "--save", str(save), "--plot", str(plot), *set_options()]
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and "could not write the figure" in err and "Traceback" not in err
    load_policy(save)  # written and loadable


def test_cli_threads_beyond_the_cpus_is_one_line_exit_2(no_work, capsys):
    code = main(["fit", "pendulum", "--quiet", "--threads", "1000000", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "threads=1000000" in err and len(err.strip().splitlines()) == 1
    # threads has its own option: --set threads=... is refused, pointing to it
    code = main(["fit", "pendulum", "--quiet", "--set", "threads=1000000", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "--threads" in err and len(err.strip().splitlines()) == 1


def test_cli_plot_with_an_unknown_format_is_refused_before_training(no_work, tmp_path, capsys):
    code = main(["fit", "pendulum", "--quiet", "--plot", str(tmp_path / "f.xyz"), *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and "--plot" in err and "'xyz'" in err and "Traceback" not in err


@pytest.mark.parametrize("option", ["--save", "--plot"])
def test_cli_fit_refuses_an_empty_output_path(no_work, option, capsys):
    code = main(["fit", "pendulum", "--quiet", option, "", *TINY_SET])
    err = capsys.readouterr().err
    assert code == 2 and f"{option} must be a non-empty path" in err


@pytest.mark.parametrize("option", ["--records", "--json", "--markdown"])
def test_cli_table_refuses_an_empty_output_path(option, capsys, monkeypatch):
    def no_sweep(*args, **kwargs):
        raise AssertionError("the sweep started")

    monkeypatch.setattr(experiments, "table", no_sweep)
    code = main(["table", "--domain", "pendulum", "--runs", "1", option, ""])
    assert code == 2 and f"{option} must be a non-empty path" in capsys.readouterr().err
