"""The CLI's help and parameter listing, values named as the user typed them, --threads."""

from __future__ import annotations

import re

import pytest

import torchdrcpi
from torchdrcpi.cli import _build_parser, config_parameters, main
from torchdrcpi.config import Config, config_fields


def _subparser(name):
    parser = _build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices[name]


@pytest.mark.parametrize("command", ["fit", "table", "params"])
def test_help_gives_every_option_a_text_and_its_default(command):
    sub = _subparser(command)
    formatter = sub._get_formatter()
    for action in sub._actions:
        if not action.option_strings or action.dest == "help":
            continue
        text = formatter._expand_help(action) if action.help else ""
        assert text and "default" in text, (action.option_strings, text)


def test_fit_help_states_the_defaults(capsys):
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    for fragment in ("(default: drcpi)", "(default: rbf)", "(default: 0)", "--threads"):
        assert fragment in out
    assert "torchdrcpi params" in out


def test_params_listing_covers_every_config_field(capsys):
    rows = config_parameters("acrobot")
    assert [r["name"] for r in rows] == [*config_fields(), "recipe"]
    assert all(r["meaning"] for r in rows)
    letters = {r["alias"]: r["name"] for r in rows if r["alias"]}
    paper = dict(K="n_rollouts", H="horizon", L="attempts", U="n_uniform", M="n_directed")
    assert letters == {**paper, "beta": "kernel_gamma", "r": "coef0", "d": "degree"}
    by_name = {r["name"]: r for r in rows}
    # the acrobot's library defaults, not the dataclass's
    assert by_name["dominance"]["default"] == "statistical"
    assert by_name["n_uniform"]["default"] == 800
    assert config_parameters()[3]["default"] == Config().n_rollouts
    assert "``" not in " ".join(r["meaning"] for r in rows)  # docstring markup removed
    assert main(["params", "acrobot"]) == 0
    out = capsys.readouterr().out
    for name in config_fields():
        assert re.search(rf"^  {name}\b", out, re.M), name
    assert "n_rollouts (K): int, default 50" in out


@pytest.mark.parametrize("command", [["fit", "pendulum"], ["table", "--domain", "pendulum"]])
def test_a_bad_value_is_named_as_the_user_typed_it(command, capsys, tmp_path):
    extra = ["--records", str(tmp_path / "r.jsonl")] if command[0] == "table" else []
    assert main([*command, *extra, "--set", "K=abc"]) == 2
    err = capsys.readouterr().err
    assert "K (n_rollouts) must be an integer >= 1, got 'abc'" in err
    assert main([*command, *extra, "--set", "n_rollouts=abc"]) == 2
    assert "error: n_rollouts must be" in capsys.readouterr().err


def test_fit_threads_reach_fit(monkeypatch):
    seen = {}

    def fake_fit(*args, **kwargs):
        seen.update(kwargs)
        raise ValueError("stop here")

    monkeypatch.setattr(torchdrcpi.api, "fit_resolved", fake_fit)  # the CLI's entry
    assert main(["fit", "pendulum", "--threads", "2", "--quiet"]) == 2
    assert seen["threads"] == 2
    assert main(["fit", "pendulum", "--set", "threads=2"]) == 2  # one way to say it
