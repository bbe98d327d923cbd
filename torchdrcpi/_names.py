"""Suggestions for a name the user mistyped: the closest allowed ones, and the message an
unknown domain name gets (the domains and the gymnasium ids). A leaf module: the ids are
registered here by :mod:`torchdrcpi.domains.gym_ids` when it is imported (``import
torchdrcpi`` does), the domain names passed in, so that neither the domains nor the presets
import the other to build a message.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable

__all__ = ["GYM_IDS", "did_you_mean", "unknown_domain_message"]

# The gymnasium ids of torchdrcpi.domains.gym_ids.GYM_TASKS, in its order (filled by it).
GYM_IDS: list[str] = []


def did_you_mean(name: object, candidates: Iterable[str]) -> str:
    """``"; did you mean 'K'?"`` for the candidates closest to ``name``, or ``""``.

    A candidate equal to ``name`` but for case comes first (``k`` → ``K``), then the
    closest spellings (:func:`difflib.get_close_matches`, case ignored).

    Parameters
    ----------
    name : object
        What the user gave (anything but a string gets no suggestion).
    candidates : iterable of str
        The names allowed.

    Returns
    -------
    str
    """
    if not isinstance(name, str):
        return ""
    options = list(dict.fromkeys(candidates))
    lower = {c.lower(): c for c in reversed(options)}
    found = [c for c in options if c.lower() == name.lower() and c != name]
    found += [
        lower[m] for m in difflib.get_close_matches(name.lower(), list(lower), n=3, cutoff=0.6)
    ]
    found = list(dict.fromkeys(found))[:3]
    if not found:
        return ""
    return "; did you mean " + " or ".join(repr(f) for f in found) + "?"


def unknown_domain_message(name: object, names: Iterable[str]) -> str:
    """What an unknown domain name is told: the domains and the gymnasium ids accepted,
    and the closest of them.

    Parameters
    ----------
    name : object
        The name given.
    names : iterable of str
        The domains' names (:func:`torchdrcpi.domains.available`).

    Returns
    -------
    str
    """
    names = list(names)
    hint = did_you_mean(name, names + GYM_IDS)
    return (
        f"unknown domain {name!r}{hint or ';'} available domains: "
        f"{', '.join(names)}; gymnasium ids: {', '.join(GYM_IDS)}"
    )
