"""Command line: ``torchdrcpi fit DOMAIN``, ``table``, ``params [DOMAIN]`` and ``domains``.

One module per command group (:mod:`~torchdrcpi.cli.fit`, :mod:`~torchdrcpi.cli.table`,
:mod:`~torchdrcpi.cli.params`); here the parser, :func:`main` and its exit codes.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Sequence

from torchdrcpi import domains
from torchdrcpi.cli import fit, params, table
from torchdrcpi.cli._common import (
    EXPECTED_ERRORS,
    HelpFormatter,
    Parser,
    parse_set,
    warnings_in_cli_words,
)
from torchdrcpi.cli.params import config_parameters

__all__ = ["config_parameters", "main"]

# the name scripts and tests use for the NAME=VALUE rules
_parse_set = parse_set


def _build_parser() -> argparse.ArgumentParser:
    """The ``torchdrcpi`` parser, every command's options included."""
    names = domains.available()
    parser = Parser(
        prog="torchdrcpi",
        description=(
            "Classification-based rollout policy iteration (RCPI) and directed exploration "
            f"(DRCPI) with kernel SVM policies. Domains: {', '.join(names)}."
        ),
        epilog="Help on a command: torchdrcpi COMMAND --help",
        formatter_class=HelpFormatter,
    )
    from torchdrcpi import __version__

    parser.add_argument("--version", action="version", version=f"torchdrcpi {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    params.add_parsers(sub, names)
    fit.add_parser(sub, names)
    table.add_parser(sub, names)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``torchdrcpi`` console script.

    Parameters
    ----------
    argv : sequence of str, optional
        The arguments after the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        The exit status: 0 on success, 1 when runs failed (``table``), 2 on a usage or
        parameter error, 130 when interrupted (Ctrl-C), after one line on stderr. 141
        (128 + SIGPIPE, as for a command the signal ended) when the reader of the
        output went away early, e.g. ``torchdrcpi params | head -1``; nothing is printed
        then. 2, after one line on stderr, when there is no standard output at all
        (``torchdrcpi params >&-``).
    """
    if sys.stdout is None:  # started with its stdout closed: Python sets it to None
        if sys.stderr is not None:
            print(
                "torchdrcpi: error: standard output is closed; nothing can be printed",
                file=sys.stderr,
            )
        return 2
    try:
        try:
            return _main(argv)
        finally:
            sys.stdout.flush()  # a closed pipe shows here, not in Python's exit
    except BrokenPipeError:
        _stdout_to_devnull()
        return 141


def _stdout_to_devnull() -> None:
    """Point stdout at the null device: what is still buffered for it is dropped at exit."""
    with contextlib.suppress(OSError, ValueError):  # stdout may have no descriptor
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)


def _main(argv: Sequence[str] | None) -> int:
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        with warnings_in_cli_words():
            return args.handler(args)
    except BrokenPipeError:  # not an error of the command: main ends quietly
        raise
    except EXPECTED_ERRORS as exc:
        text = str(exc) if not isinstance(exc, OSError) else f"{type(exc).__name__}: {exc}"
        print(f"torchdrcpi: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's code for SIGINT (128 + 2)
        print("torchdrcpi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
