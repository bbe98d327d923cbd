"""Command line: ``torchdrcpi fit DOMAIN``, ``table``, ``params [DOMAIN]`` and ``domains``."""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys
import textwrap
import warnings
from collections.abc import Iterator, Sequence

from torchdrcpi import domains
from torchdrcpi._io import atomic_write, check_output_path
from torchdrcpi.api import RECIPES
from torchdrcpi.config import ALGORITHMS
from torchdrcpi.domains import gym_ids
from torchdrcpi.svm.kernels import KERNELS

# fit() keywords each given by the option of its name (--algorithm, --kernel, ...).
_FIT_OPTIONS = ("algorithm", "kernel", "seed", "device", "dtype", "threads")
# fit() keywords that have their own option: --set must not give them a second time.
_OWN_OPTIONS = {
    **{name: f"--{name}" for name in _FIT_OPTIONS},
    "progress": "--quiet",
    "domain": "the DOMAIN argument",
}
# The errors a bad command line, a bad file or a failing output produce: reported in one
# line with exit code 2, never as a traceback.
_EXPECTED_ERRORS = (ValueError, TypeError, OSError)


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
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


_SET_EPILOG = (
    "Every --set NAME, its paper letter, type, default and meaning: torchdrcpi params DOMAIN"
)


def _add_command(sub, name: str, handler, summary: str, **kwargs) -> argparse.ArgumentParser:
    """A subcommand that runs ``handler(args)``, its help formatted as every other's."""
    parser = sub.add_parser(name, help=summary, formatter_class=_HelpFormatter, **kwargs)
    parser.set_defaults(handler=handler)
    return parser


def _add_set_option(parser: argparse.ArgumentParser, text: str) -> None:
    """The repeatable ``--set NAME=VALUE`` of fit and table (parsed by :func:`_parse_set`)."""
    parser.add_argument("--set", metavar="NAME=VALUE", action="append", default=[], help=text)


def _build_parser() -> argparse.ArgumentParser:
    names = domains.available()
    parser = argparse.ArgumentParser(
        prog="torchdrcpi",
        description=(
            "Classification-based rollout policy iteration (RCPI) and directed exploration "
            f"(DRCPI) with kernel SVM policies. Domains: {', '.join(names)}."
        ),
        epilog="Help on a command: torchdrcpi COMMAND --help",
        formatter_class=_HelpFormatter,
    )
    from torchdrcpi import __version__

    parser.add_argument("--version", action="version", version=f"torchdrcpi {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    _add_command(sub, "domains", _cmd_domains, "list the domains and their parameters")

    p_params = _add_command(
        sub,
        "params",
        _cmd_params,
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
    p_params.add_argument(
        "--recipe", choices=RECIPES, default="library", help="library defaults or the paper's"
    )

    p_fit = _add_command(
        sub,
        "fit",
        _cmd_fit,
        "learn a policy on a domain and print a summary",
        description="Learn a policy with DRCPI or RCPI and print one line per attempt, "
        "then a summary. With the default parameters a fit takes seconds (pendulum, "
        "mountain car) to a minute or two (acrobot) on a laptop CPU.",
        epilog=_SET_EPILOG,
    )
    p_fit.add_argument(
        "domain",
        choices=names + gym_ids.ids(),
        help="the domain to learn: a name, or a gymnasium id (see the gymnasium page)",
    )
    p_fit.add_argument(
        "--algorithm",
        choices=ALGORITHMS,
        default="drcpi",
        help="drcpi: directed probes around the policy's boundaries; rcpi: uniform probes",
    )
    p_fit.add_argument(
        "--kernel", choices=KERNELS, default="rbf", help="the SVM kernel (rbf, or poly of degree d)"
    )
    p_fit.add_argument(
        "--seed", type=int, default=0, help="seed of every random draw of the run (>= 0)"
    )
    p_fit.add_argument(
        "--device", default=None, help="torch device, e.g. cpu or cuda (default: cpu)"
    )
    p_fit.add_argument(
        "--dtype", choices=("float64", "float32"), default="float64", help="floating point type"
    )
    p_fit.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads during the run on a CPU (default: 1, as fast on a quiet machine "
        "and robust on a busy one)",
    )
    p_fit.add_argument(
        "--save", metavar="FILE", help="write the final policy to FILE (default: not saved)"
    )
    p_fit.add_argument(
        "--plot",
        metavar="FILE.png",
        help="draw the policy map per iteration, Figures 1-2 (default: no figure)",
    )
    _add_set_option(
        p_fit,
        "override a parameter (e.g. --set K=20 --set dominance=statistical); "
        "repeatable; the names: torchdrcpi params",
    )
    p_fit.add_argument(
        "--domain-param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="set a parameter of the simulator (e.g. --domain-param noise_std=0.0); "
        "see `torchdrcpi domains`; repeatable",
    )
    p_fit.add_argument(
        "--gym-evaluate",
        action="store_true",
        help="with a gymnasium id: after the fit, judge the policy in gymnasium's own "
        "environment (100 episodes, reset seeds 0-99: mean and std episode reward, success, "
        "the id's reward threshold); needs gymnasium",
    )
    p_fit.add_argument("--quiet", action="store_true", help="no per-attempt progress lines")

    p_table = _add_command(
        sub,
        "table",
        _cmd_table,
        "reproduce Table I: many seeded RCPI and DRCPI runs, aggregated",
        description="Run RCPI and DRCPI for every domain, kernel and seed, and print Table "
        "I. The full table (--runs 10) takes about an hour on a 2-core CPU with 2 workers; "
        "--dry-run prints the plan and its estimated time without running anything.",
        epilog=_SET_EPILOG,
    )
    p_table.add_argument(
        "--domain", choices=(*names, "all"), default="all", help="one domain, or all"
    )
    p_table.add_argument(
        "--kernel", choices=(*KERNELS, "all"), default="all", help="one kernel, or both"
    )
    p_table.add_argument("--runs", type=int, default=10, help="seeds per algorithm")
    p_table.add_argument("--seed", type=int, default=0, help="first seed")
    p_table.add_argument("--workers", type=int, default=1, help="worker processes")
    p_table.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="local worker processes, or one Ray task per run (needs the ray extra; "
        "see docs/cluster.md)",
    )
    p_table.add_argument(
        "--address",
        default=None,
        help="Ray cluster to join: auto, HOST:PORT or ray://HOST:PORT "
        "(default: a local Ray instance)",
    )
    p_table.add_argument(
        "--records",
        metavar="FILE",
        default="torchdrcpi_runs.jsonl",
        help="JSON-lines file of finished runs; rerunning resumes from it",
    )
    p_table.add_argument(
        "--json", metavar="FILE", help="write the aggregated table as JSON (default: not written)"
    )
    p_table.add_argument(
        "--markdown", metavar="FILE", help="write the table as markdown (default: not written)"
    )
    _add_set_option(
        p_table, "override a parameter of every run; repeatable; the names: torchdrcpi params"
    )
    p_table.add_argument(
        "--dry-run",
        action="store_true",
        help="print the runs to do and their estimated time, then exit without running",
    )
    p_table.add_argument("--quiet", action="store_true", help="no per-run progress")
    return parser


def _parse_value(text: str):
    if text.lower() in ("true", "false"):  # e.g. --set crn=false
        return text.lower() == "true"
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def _cmd_domains(args: argparse.Namespace) -> int:
    for name in domains.available():
        d = domains.make(name)
        print(f"{name}: state ({', '.join(d.state_names)}), actions {list(d.action_names)}")
        print(f"  {d.params}")
    return 0


def config_parameters(domain: str | None = None, algorithm: str = "drcpi", recipe: str = "library"):
    """Every parameter ``--set`` (and :func:`torchdrcpi.fit`) accepts, described.

    The meanings are those of the :class:`~torchdrcpi.algorithms.Config` docstring (one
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
    import dataclasses

    from torchdrcpi.api import PAPER_ALIASES, domain_defaults
    from torchdrcpi.config import Config

    meanings = _config_meanings()
    defaults = {f.name: f.default for f in dataclasses.fields(Config)}
    task = gym_ids.get(domain)
    if task is not None:  # a gymnasium id: its domain's defaults, then the id's settings
        from torchdrcpi.api import with_task_settings

        defaults.update(domain_defaults(task.domain, algorithm, recipe))
        defaults.update(with_task_settings(task, {"recipe": recipe}))
        defaults.pop("recipe")
    elif domain is not None:
        defaults.update(domain_defaults(domain, algorithm, recipe))
    elif recipe not in RECIPES:
        raise ValueError(f"unknown recipe {recipe!r}; allowed: {RECIPES}")
    letters = {v: k for k, v in PAPER_ALIASES.items()}
    rows = []
    for f in dataclasses.fields(Config):
        meaning = meanings.get(f.name, "")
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


def _config_meanings() -> dict[str, str]:
    """Field name -> its text in ``Config``'s numpy-style Attributes section.

    An entry may name several fields (``C, kernel_gamma : float, float``): they share the
    text.
    """
    import inspect

    from torchdrcpi.config import Config

    doc = inspect.getdoc(Config) or ""
    lines = doc.split("Attributes\n----------\n", 1)[-1].splitlines()
    out: dict[str, str] = {}
    names: list[str] = []
    for line in lines:
        if line and not line.startswith(" "):
            names = [n.strip() for n in line.split(":", 1)[0].split(",")]
            for n in names:
                out[n] = ""
        elif line.strip():
            for n in names:
                out[n] = f"{out[n]} {line.strip()}".strip()
    return {k: _plain(v) for k, v in out.items()}


def _plain(text: str) -> str:
    """Docstring markup as plain text: ``x`` -> x, :mod:`~a.b` -> b, :func:`a.b` -> a.b."""

    def role(m: re.Match) -> str:
        target = m.group(1)
        return target[1:].split(".")[-1] if target.startswith("~") else target

    return re.sub(r":\w+:`([^`]+)`", role, text).replace("``", "")


def _cmd_params(args: argparse.Namespace) -> int:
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
    for r in rows:
        alias = f" ({r['alias']})" if r["alias"] else ""
        print(f"  {r['name']}{alias}: {r['type']}, default {r['default']!r}")
        for chunk in textwrap.wrap(r["meaning"], 84):
            print(f"      {chunk}")
    return 0


def _typed_names(typed: Sequence[str]) -> dict[str, str]:
    """Canonical parameter name -> the alias the user typed for it (``n_rollouts`` -> ``K``)."""
    from torchdrcpi.api import PAPER_ALIASES

    return {PAPER_ALIASES[k]: k for k in typed if k in PAPER_ALIASES}


def _as_typed(exc: Exception, typed: Sequence[str]) -> Exception:
    """``exc`` with each parameter the user gave by its letter named by that letter."""
    text = str(exc)
    for name, alias in _typed_names(typed).items():
        text = re.sub(rf"\b{re.escape(name)}\b", f"{alias} ({name})", text)
    return ValueError(text) if text != str(exc) and type(exc) is ValueError else exc


@contextlib.contextmanager
def _in_typed_words(params: dict) -> Iterator[None]:
    """Re-raise a ``ValueError`` naming each parameter as the user typed it (see _as_typed)."""
    try:
        yield
    except ValueError as exc:
        raise _as_typed(exc, list(params)) from None


def _parse_set(items: list[str], own: dict[str, str] | None = None, option: str = "--set") -> dict:
    own = _OWN_OPTIONS if own is None else own
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise ValueError(f"{option} expects NAME=VALUE, got {item!r}")
        if name in own:
            raise ValueError(f"{option} {name}=...: use {own[name]} instead")
        params[name] = _parse_value(value)
    return params


def _output_failed(what: str, path: str, exc: BaseException) -> None:
    print(f"torchdrcpi: error: could not write {what} {path!r}: {exc}", file=sys.stderr)


def _cmd_fit(args: argparse.Namespace) -> int:
    from torchdrcpi.api import fit, resolve_config, with_task_settings
    from torchdrcpi.result import PoorPolicyWarning

    params = _parse_set(args.set)
    # the simulator's own names: fit's options (seed, ...) are not among them, so an
    # unknown name is reported by the domain, with the names it has
    domain_params = _parse_set(args.domain_param, own={}, option="--domain-param") or None
    task = gym_ids.get(args.domain)  # a gymnasium id: its domain and its settings
    name, given = (task.domain, with_task_settings(task, params)) if task else (args.domain, params)
    try:  # the parameters, in the user's words, before anything else
        resolve_config(name, args.algorithm, args.kernel, given)
    except ValueError as exc:
        raise _as_typed(exc, list(params)) from None
    # Every output is checked before the (long) training, not after it; an empty path is
    # refused, not taken for "no output".
    if args.save is not None:
        check_output_path(args.save, "--save")
    if args.plot is not None:
        from torchdrcpi.plotting import check_figure_path

        check_figure_path(args.plot, "--plot")
    env = _gym_env_to_judge(args, task, domain_params) if args.gym_evaluate else None
    with warnings.catch_warnings():  # reported below, as the CLI reports warnings
        warnings.simplefilter("ignore", PoorPolicyWarning)
        result = fit(
            args.domain,
            progress=not args.quiet,
            domain_params=domain_params,
            **{name: getattr(args, name) for name in _FIT_OPTIONS},
            **params,
        )
    if args.quiet:
        print(result.summary())
    _warn_if_poor(result)
    status = 0
    # One failing output does not cost the others: each is tried, failures are reported.
    if args.save:
        try:  # every policy fit returns can be saved (π0 too)
            result.policy.save(args.save)
            print(f"policy written to {args.save}")
        except _EXPECTED_ERRORS as exc:
            _output_failed("the policy to", args.save, exc)
            status = 2
    if args.plot:
        try:
            result.plot(args.plot)
            print(f"figure written to {args.plot}")
        except Exception as exc:  # matplotlib raises many types (missing extra, bad format)
            _output_failed("the figure to", args.plot, exc)
            status = 2
    if env is not None:
        _print_gym_evaluation(result, env, task)
    return status


def _gym_env_to_judge(args: argparse.Namespace, task, domain_params):
    """gymnasium's environment of the id, checked against the domain the fit will build
    (before the fit: a mismatch or a missing gymnasium is reported in seconds)."""
    import importlib.util

    from torchdrcpi import domains
    from torchdrcpi.gym import GYM_INSTALL_HINT

    if task is None:
        raise ValueError(
            f"--gym-evaluate needs a gymnasium id ({', '.join(gym_ids.ids())}), got "
            f"{args.domain!r}; judge other domains with torchdrcpi.gym.evaluate"
        )
    if importlib.util.find_spec("gymnasium") is None:
        raise ValueError(f"--gym-evaluate needs gymnasium: {GYM_INSTALL_HINT}")
    import gymnasium
    import numpy as np

    from torchdrcpi.gym import observation_to_state

    params = {**dict(task.domain_params), **(domain_params or {})}
    domain = domains.make(task.domain, device=args.device, **params)
    env = gymnasium.make(args.domain)
    try:  # only the match is checked here (a zero observation: no random draw)
        observation_to_state(env, domain, np.zeros(env.observation_space.shape))
    except ValueError as exc:
        env.close()
        raise ValueError(f"--gym-evaluate: {exc}") from None
    return env


def _print_gym_evaluation(result, env, task) -> None:
    from torchdrcpi.gym import evaluate

    try:
        ev = evaluate(result.policy, env)
    finally:
        env.close()
    verdict = "solved" if ev.mean_reward >= task.reward_threshold else "not solved"
    print(
        f"in gymnasium's {task.gym_id}: mean reward {ev.mean_reward:.1f} ± {ev.std_reward:.1f} "
        f"over {len(ev.episode_rewards)} episodes (reset seeds 0-{len(ev.episode_rewards) - 1}), "
        f"success {ev.success_rate:.0%}; reward threshold {task.reward_threshold:g}: {verdict}"
    )


def _warn_if_poor(result) -> None:
    """A warning on stderr when the final policy succeeds in under half of its episodes,
    with the noise or without it (fit's own PoorPolicyWarning message, as the CLI reports)."""
    from torchdrcpi.result import poor_policy_message

    message = poor_policy_message(result)
    if message is not None:
        print(f"torchdrcpi: warning: {message}", file=sys.stderr)


def _cmd_table(args: argparse.Namespace) -> int:
    from torchdrcpi import experiments

    # "all": the paper's Table I domains (the cart-pole is gymnasium's, not the paper's)
    paper = [n for n in domains.available() if n != "cartpole"]
    names = paper if args.domain == "all" else [args.domain]
    kernels = list(KERNELS) if args.kernel == "all" else [args.kernel]
    if args.executor == "ray" and not experiments.ray_available():
        hint = experiments.RAY_INSTALL_HINT
        print(f"torchdrcpi: error: --executor ray needs Ray: {hint}", file=sys.stderr)
        return 2
    own = {"seed": "--seed", "progress": "--quiet", "domain": "--domain", "kernel": "--kernel"}
    params = _parse_set(args.set, own)
    if args.dry_run:
        jobs = experiments.make_jobs(names, kernels, args.runs, args.seed)
        with _in_typed_words(params):  # plan checks the parameters as the sweep does
            rows, seconds = experiments.plan(
                jobs,
                params=params,
                workers=args.workers,
                records_path=args.records,
                executor=args.executor,
            )
        print(experiments.format_plan(rows, seconds, args.workers), end="")
        return 0
    # Every output is checked before the sweep, not after it (an empty path is refused).
    if args.records is not None:
        check_output_path(args.records, "--records")
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path is not None:
            check_output_path(path, option)
    # The sweep checks the parameters (once) before anything runs.
    with _in_typed_words(params):
        rows, config, records = experiments.table(
            names,
            kernels,
            args.runs,
            seed=args.seed,
            params=params,
            workers=args.workers,
            records_path=args.records,
            progress=not args.quiet,
            executor=args.executor,
            address=args.address,
        )
    markdown = experiments.to_markdown(rows)
    print(markdown, end="")
    failed = [r for r in records if r["status"] != "ok"]
    for r in failed:
        print(f"FAILED {r['domain']} {r['kernel']} {r['algorithm']} seed {r['seed']}: {r['error']}")
    status = 1 if failed else 0
    outputs = (
        ("--json", args.json, lambda: experiments.to_json(rows, config)),
        ("--markdown", args.markdown, lambda: markdown),
    )
    for option, path, text in outputs:
        if path is not None:
            try:
                atomic_write(path, text(), option)
            except _EXPECTED_ERRORS as exc:
                _output_failed(f"{option} output", path, exc)
                status = 2
    return status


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
        then.
    """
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
        return args.handler(args)
    except BrokenPipeError:  # not an error of the command: main ends quietly
        raise
    except _EXPECTED_ERRORS as exc:
        text = str(exc) if not isinstance(exc, OSError) else f"{type(exc).__name__}: {exc}"
        print(f"torchdrcpi: error: {text}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's code for SIGINT (128 + 2)
        print("torchdrcpi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
