"""What the commands share: the help format, ``--set NAME=VALUE``, the errors reported in
one line, and a parameter named as the user typed it."""

from __future__ import annotations

import argparse
import contextlib
import re
import sys
import warnings
from collections.abc import Iterable, Iterator

from torchdrcpi import _validate as v
from torchdrcpi.presets import RECIPES, field_name

# fit() keywords each given by the option of its name (--algorithm, --kernel, ...).
FIT_OPTIONS = ("algorithm", "kernel", "seed", "device", "dtype", "threads")
# fit() keywords that have their own option: --set must not give them a second time.
OWN_OPTIONS = {
    **{name: f"--{name}" for name in FIT_OPTIONS},
    "progress": "--quiet",
    "domain": "the DOMAIN argument",
}
# The errors a bad command line, a bad file or a failing output produce: reported in one
# line with exit code 2, never as a traceback.
EXPECTED_ERRORS = (ValueError, TypeError, OSError)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Every option's help ends with its default; epilogs keep their line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if "(default" in text or action.default in (None, argparse.SUPPRESS):
            return text
        if isinstance(action, argparse._StoreTrueAction) and action.default is False:
            return text + " (default: off)"
        if isinstance(action, argparse._AppendAction) and action.default == []:
            return text + " (default: none)"
        return super()._get_help_string(action) or text


SET_EPILOG = (
    "Every --set NAME, its paper letter, type, default and meaning: torchdrcpi params DOMAIN"
)


class Parser(argparse.ArgumentParser):
    """argparse's parser whose "invalid choice" error also names the closest choices
    (``invalid choice: 'mountian_car' (...); did you mean 'mountain_car'?``); its
    subcommands' parsers are of this class too."""

    def _check_value(self, action, value):
        try:
            super()._check_value(action, value)
        except argparse.ArgumentError as err:
            if action.choices is None:
                raise
            from torchdrcpi._names import did_you_mean

            hint = did_you_mean(value, [str(c) for c in action.choices])
            raise argparse.ArgumentError(action, f"{err.message}{hint}") from None


def add_command(sub, name: str, handler, summary: str, **kwargs) -> argparse.ArgumentParser:
    """A subcommand that runs ``handler(args)``, its help formatted as every other's."""
    parser = sub.add_parser(name, help=summary, formatter_class=HelpFormatter, **kwargs)
    parser.set_defaults(handler=handler)
    return parser


def add_recipe_option(parser: argparse.ArgumentParser) -> None:
    """The ``--recipe`` of fit, params and table: the library's defaults or the paper's."""
    parser.add_argument(
        "--recipe",
        choices=RECIPES,
        default="library",
        help="the library's defaults (its measured departures from the paper) or the paper's "
        "method exactly",
    )


def threads_option(text: str) -> int:
    """``--threads N``: a whole number >= 1 (argparse type; fit checks the CPUs' bound)."""
    from torchdrcpi.threads import max_threads

    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(
            f"expected a whole number of threads from 1 to {max_threads()} (the CPUs this "
            f"process may use), got {text!r}; leave --threads out for 1"
        )
    return n


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A Python warning as one line in the CLI's words: no category, file or source line."""
    text = " ".join(_ANSI.sub("", str(message)).split())
    print(f"torchdrcpi: warning: {text}", file=sys.stderr if file is None else file)


@contextlib.contextmanager
def warnings_in_cli_words() -> Iterator[None]:
    """Show the warnings raised inside as ``torchdrcpi: warning: ...`` lines (the CLI only:
    the previous ``warnings.showwarning`` comes back on the way out)."""
    before = warnings.showwarning
    warnings.showwarning = _show_warning
    try:
        yield
    finally:
        warnings.showwarning = before


def add_set_option(parser: argparse.ArgumentParser, text: str) -> None:
    """The repeatable ``--set NAME=VALUE`` of fit and table (parsed by :func:`parse_set`)."""
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], help=text)


def parse_value(text: str) -> bool | int | float | str:
    """A ``--set`` value: ``true``/``false`` a bool, else an int, a float or the text."""
    if text.lower() in ("true", "false"):  # e.g. --set crn=false
        return text.lower() == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def parse_set(items: list[str], own: dict[str, str] | None = None, option: str = "--set") -> dict:
    """``NAME=VALUE`` items as a dict of values (:func:`parse_value`).

    Parameters
    ----------
    items : list of str
        The option's items.
    own : dict, optional
        Names that have an option of their own (name -> what to use instead); default
        :data:`OWN_OPTIONS`.
    option : str
        The option's name, for the messages.

    Returns
    -------
    dict
    """
    own = OWN_OPTIONS if own is None else own
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"{option} expects NAME=VALUE, got {item!r}")
        if name in own:
            raise ValueError(f"{option} {name}=...: use {own[name]} instead")
        params[name] = parse_value(value)
    return params


def output_failed(what: str, path: str, exc: BaseException) -> None:
    print(f"torchdrcpi: error: could not write {what} {path!r}: {exc}", file=sys.stderr)


def as_typed(exc: ValueError, typed: Iterable[str]) -> ValueError:
    """``exc`` naming its parameter as the user typed it, when that was the paper's letter
    (``K (n_rollouts) must be ...``); any other error unchanged.

    Parameters
    ----------
    exc : ValueError
        The error; an :class:`~torchdrcpi._validate.InvalidArgument` says its parameter.
    typed : iterable of str
        The names the user gave (``--set`` keys).

    Returns
    -------
    ValueError
    """
    said = {field_name(key): key for key in typed if field_name(key) != key}
    name = getattr(exc, "name", None)
    if not isinstance(exc, v.InvalidArgument) or name not in said:
        return exc
    words, text = f"{said[name]} ({name})", str(exc)
    # the checks' messages start with the name; any other gets it in front
    text = words + text[len(name) :] if text.startswith(name) else f"{words}: {text}"
    return v.InvalidArgument(text, name)


@contextlib.contextmanager
def in_typed_words(typed: Iterable[str]) -> Iterator[None]:
    """Re-raise a ``ValueError`` naming its parameter as the user typed it (:func:`as_typed`)."""
    try:
        yield
    except ValueError as exc:
        raise as_typed(exc, list(typed)) from None
