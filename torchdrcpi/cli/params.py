"""``torchdrcpi params [DOMAIN]`` and ``torchdrcpi domains``: what can be set, and where."""

from __future__ import annotations

import argparse
import dataclasses
import re
import textwrap

from torchdrcpi import domains, presets
from torchdrcpi.cli._common import add_command, add_recipe_option
from torchdrcpi.config import ALGORITHMS, Config, field_meaning
from torchdrcpi.domains import gym_ids
from torchdrcpi.presets import RECIPES

__all__ = ["add_parsers", "config_parameters", "run_domains", "run_params"]


def add_parsers(sub, names: list[str]) -> None:
    """The ``domains`` and ``params`` subcommands.

    Parameters
    ----------
    sub : argparse subparsers action
        Where to add them.
    names : list of str
        The domains' names.
    """
    add_command(sub, "domains", run_domains, "list the domains and their parameters")

    p_params = add_command(
        sub,
        "params",
        run_params,
        "list every --set parameter: name, paper letter, type, default, meaning",
        description="The parameters --set accepts (fit and table), with the defaults fit "
        "uses for DOMAIN (the library's defaults; --recipe paper for the paper's).",
    )
    p_params.add_argument(
        "domain",
        nargs="?",
        choices=names + gym_ids.ids(),
        default=None,
        help="show this domain's defaults, or a gymnasium id's (the id's settings on top of "
        "its domain's) (default: the defaults shared by every domain)",
    )
    p_params.add_argument(
        "--algorithm", choices=ALGORITHMS, default="drcpi", help="defaults for this algorithm"
    )
    add_recipe_option(p_params)


def run_domains(args: argparse.Namespace) -> int:
    """``torchdrcpi domains``: every domain, its state, actions and parameters."""
    for name in domains.available():
        d = domains.make(name)
        print(f"{name}: state ({', '.join(d.state_names)}), actions {list(d.action_names)}")
        print(f"  {d.params}")
    return 0


def config_parameters(domain: str | None = None, algorithm: str = "drcpi", recipe: str = "library"):
    """Every parameter ``--set`` (and :func:`torchdrcpi.fit`) accepts, described.

    The meanings are those of the :class:`~torchdrcpi.config.Config` fields' metadata (one
    source for the API reference and the command line).

    Parameters
    ----------
    domain : str, optional
        Give this domain's defaults (the library's per-domain values), or a gymnasium id's
        (its domain's, then the id's settings, as ``fit(id)`` uses them); default: the
        defaults shared by every domain.
    algorithm : {"drcpi", "rcpi"}
        The algorithm whose defaults to give.
    recipe : {"library", "paper"}
        The library's defaults or the paper's.

    Returns
    -------
    list of dict
        One per parameter, in ``Config`` order: ``name``, ``alias`` (the paper's letter or
        ``""``), ``type``, ``default`` and ``meaning``.
    """
    defaults = {f.name: f.default for f in dataclasses.fields(Config)}
    task = gym_ids.get(domain)
    if task is not None:  # a gymnasium id: its domain's defaults, then the id's settings
        defaults.update(presets.domain_defaults(task.domain, algorithm, recipe))
        defaults.update(presets.with_task_settings(task, {"recipe": recipe}))
        defaults.pop("recipe")
    elif domain is not None:
        defaults.update(presets.domain_defaults(domain, algorithm, recipe))
    elif recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; allowed: {RECIPES}")
    letters = {name: letter for letter, name in presets.PAPER_ALIASES.items()}
    rows = []
    for f in dataclasses.fields(Config):
        meaning = _plain(field_meaning(f.name))
        if f.name in ("algorithm", "kernel"):
            meaning = f"set with --{f.name} (fit(..., {f.name}=...))"
        rows.append(
            {
                "name": f.name,
                "alias": letters.get(f.name, ""),
                "type": str(f.type),
                "default": defaults[f.name],
                "meaning": meaning,
            }
        )
    rows.append(
        {
            "name": "recipe",
            "alias": "",
            "type": "str",
            "default": recipe,
            "meaning": '"library" (the library\'s measured departures from the paper) or '
            '"paper" (the paper\'s method exactly)',
        }
    )
    return rows


def _plain(text: str) -> str:
    """Docstring markup as plain text: ``x`` -> x, :mod:`~a.b` -> b, :func:`a.b` -> a.b."""

    def role(m: re.Match) -> str:
        target = m.group(1)
        return target[1:].split(".")[-1] if target.startswith("~") else target

    return re.sub(r":\w+:`([^`]+)`", role, text).replace("``", "")


def run_params(args: argparse.Namespace) -> int:
    """``torchdrcpi params [DOMAIN]``: every parameter, its letter, default and meaning."""
    rows = config_parameters(args.domain, args.algorithm, args.recipe)
    task = gym_ids.get(args.domain)
    if task:
        where = (
            f"for {args.domain} ({task.domain} domain, {args.algorithm}, the id's settings on "
            f"top of the {args.recipe} recipe)"
        )
    elif args.domain:
        where = f"for {args.domain} ({args.algorithm}, {args.recipe} recipe)"
    else:
        where = "shared by every domain (torchdrcpi params DOMAIN for a domain's)"
    print(f"--set NAME=VALUE parameters, defaults {where}:")
    print("(letters: the paper's names, accepted as aliases; recipe=paper: the paper's method)")
    # what the id sets on top of its domain's defaults, marked on its rows
    by_id = {} if task is None else config_parameters(task.domain, args.algorithm, args.recipe)
    by_id = {r["name"]: r["default"] for r in by_id}
    for r in rows:
        alias = f" ({r['alias']})" if r["alias"] else ""
        mark = ""
        if task is not None and r["name"] in task.defaults():
            mark = _mark(task, r["default"], by_id[r["name"]])
        print(f"  {r['name']}{alias}: {r['type']}, default {r['default']!r}{mark}")
        for chunk in textwrap.wrap(r["meaning"], 84):
            print(f"      {chunk}")
    if task is not None:
        _print_domain_params(task)
    return 0


def _mark(task, value, default) -> str:
    """``[set by ID; DOMAIN: DEFAULT]``: a value a gymnasium id sets, beside its domain's."""
    if value == default:
        return f"  [set by {task.gym_id}, as {task.domain}'s]"
    return f"  [set by {task.gym_id}; {task.domain}: {default!r}]"


def _print_domain_params(task) -> None:
    """The simulator's parameters of a gymnasium id (``--domain-param``), marking the ones
    the id sets on top of its domain's defaults."""
    own = domains.make(task.domain).params
    params = domains.make(task.domain, **dict(task.domain_params)).params
    print(
        f"\n--domain-param NAME=VALUE parameters of {task.gym_id} (the {task.domain} domain "
        "configured as the environment):"
    )
    for f in dataclasses.fields(params):
        value, default = getattr(params, f.name), getattr(own, f.name)
        mark = _mark(task, value, default) if f.name in dict(task.domain_params) else ""
        print(f"  {f.name}: {value!r}{mark}")
