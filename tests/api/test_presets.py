"""The registry of settings: checked against Config at import, and Config's docstring made
from its fields' metadata."""

import dataclasses
import inspect

import pytest

from torchdrcpi import api, presets
from torchdrcpi.config import Config, field_meaning


def test_a_misspelt_or_invalid_setting_is_refused():
    with pytest.raises(ValueError, match="'n_rolouts' is not a Config field"):
        presets._check({"n_rolouts": 5}, "PAPER['acrobot']")
    with pytest.raises(ValueError, match="must be"):
        presets._check({"n_rollouts": 0}, "PAPER['acrobot']")


def test_the_docstring_lists_every_field_with_its_meaning():
    doc = inspect.getdoc(Config) or ""
    for f in dataclasses.fields(Config):
        assert f"\n{f.name} : " in doc, f.name
        first = field_meaning(f.name).split()[:3]
        assert " ".join(first) in " ".join(doc.split()), f.name


def test_the_letters_come_from_the_fields():
    assert api.PAPER_ALIASES == presets.PAPER_ALIASES
    assert api.PAPER_ALIASES["K"] == "n_rollouts"
    assert presets.field_name("beta") == "kernel_gamma"
    assert presets.field_name("crn") == "crn"
