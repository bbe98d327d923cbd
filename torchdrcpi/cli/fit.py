"""``torchdrcpi fit DOMAIN``: learn a policy, print its summary, save and draw it."""

from __future__ import annotations

import argparse
import sys
import warnings

from torchdrcpi import _validate as v
from torchdrcpi import domains
from torchdrcpi._io import check_output_path
from torchdrcpi.cli._common import (
    EXPECTED_ERRORS,
    OWN_OPTIONS,
    SET_EPILOG,
    add_command,
    add_recipe_option,
    add_set_option,
    as_typed,
    output_failed,
    parse_set,
    threads_option,
)
from torchdrcpi.config import ALGORITHMS
from torchdrcpi.domains import gym_ids
from torchdrcpi.svm.kernels import KERNELS
from torchdrcpi.threads import check_threads

__all__ = ["add_parser", "run"]


def add_parser(sub, names: list[str]) -> None:
    """The ``fit`` subcommand.

    Parameters
    ----------
    sub : argparse subparsers action
        Where to add it.
    names : list of str
        The domains' names.
    """
    p_fit = add_command(
        sub,
        "fit",
        run,
        "learn a policy on a domain and print a summary",
        description="Learn a policy with DRCPI or RCPI and print its budget and one line "
        "per iteration (with an estimate of the time left), then a summary. With the "
        "default parameters a fit takes seconds (pendulum, mountain car) to a minute or two "
        "(acrobot) on a laptop CPU.",
        epilog=SET_EPILOG,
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
        type=threads_option,
        default=None,
        help="torch threads during the run on a CPU (default: 1, as fast on a quiet machine "
        "and robust on a busy one)",
    )
    p_fit.add_argument(
        "--save", metavar="FILE", help="write the final policy to FILE (default: not saved)"
    )
    p_fit.add_argument(
        "--save-result",
        metavar="FILE",
        help="write the whole result (policy, history, evaluations) to FILE, for "
        "torchdrcpi.load_result (default: not saved)",
    )
    p_fit.add_argument(
        "--plot",
        metavar="FILE.png",
        help="draw the policy map per iteration, Figures 1-2 (default: no figure)",
    )
    p_fit.add_argument(
        "--plot-arm",
        metavar="FILE.png|FILE.gif",
        help="acrobot only: draw the arm swinging up under the learned policy, a strip of "
        "frames (FILE.png, .pdf, ...) or an animation (FILE.gif) (default: none)",
    )
    add_recipe_option(p_fit)
    add_set_option(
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
    level = p_fit.add_mutually_exclusive_group()
    level.add_argument("--quiet", action="store_true", help="no progress lines (the summary only)")
    level.add_argument(
        "--verbose",
        "-v",
        action="store_true",
        help="a progress line per attempt too (default: the budget, then a line per "
        "iteration with an estimate of the time left)",
    )
    p_fit.epilog = (p_fit.epilog or "") + (
        "\n\nCtrl-C stops the fit after the current attempt and keeps what it learned:\n"
        "the summary says 'interrupted', --save/--save-result/--plot are written, and\n"
        "the exit status is 130. A second Ctrl-C aborts at once."
    )


def run(args: argparse.Namespace) -> int:
    """``torchdrcpi fit DOMAIN``: fit, print the summary, write the outputs asked for.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.

    Returns
    -------
    int
        0; 2 when an output could not be written; 130 when Ctrl-C stopped the fit early
        (its outputs written all the same).
    """
    from torchdrcpi import api

    params = parse_set(args.set, {**OWN_OPTIONS, "recipe": "--recipe"})
    if args.recipe != "library":
        params["recipe"] = args.recipe
    # the simulator's own names: fit's options (seed, ...) are not among them, so an
    # unknown name is reported by the domain, with the names it has
    domain_params = parse_set(args.domain_param, own={}, option="--domain-param") or {}
    task = gym_ids.get(args.domain)  # a gymnasium id: its domain and its settings
    if task is not None:
        name, given = task.domain, api.with_task_settings(task, params)
        domain_params = {**dict(task.domain_params), **domain_params}
    else:
        name, given = args.domain, params
    try:  # the parameters, in the user's words, before anything else
        config = api.resolve_config(name, args.algorithm, args.kernel, given)
    except ValueError as exc:
        raise as_typed(exc, params) from None
    # Every output is checked before the (long) training, not after it; an empty path is
    # refused, not taken for "no output".
    if args.save is not None:
        check_output_path(args.save, "--save")
    if args.save_result is not None:
        check_output_path(args.save_result, "--save-result")
    if args.plot is not None:
        from torchdrcpi.plotting import check_figure_path

        check_figure_path(args.plot, "--plot")
    if args.plot_arm is not None:
        _check_plot_arm(args.plot_arm, name)
    if args.gym_evaluate:
        _check_gym_evaluate(args, task)
    dtype = v.dtype(args.dtype)
    domain = domains.make(name, device=args.device, dtype=dtype, **domain_params)
    env = _gym_env_to_judge(args.domain, domain) if args.gym_evaluate else None
    seed = v.seed(args.seed)
    check_threads(args.threads)
    with warnings.catch_warnings():  # reported below, in the CLI's words
        warnings.simplefilter("ignore", api.PoorPolicyWarning)
        result = api.fit_resolved(  # the domain built and the config resolved once, above
            domain,
            config,
            seed=seed,
            progress=0 if args.quiet else 2 if args.verbose else 1,
            threads=args.threads,
            task=task,
        )
    if args.quiet:
        print(result.summary())
    _warn_if_poor(result)
    status = _write_outputs(args, result)
    if result.stopped_by == "interrupted":  # Ctrl-C: what was learned is kept, as asked
        if env is not None:
            env.close()
        print("torchdrcpi: interrupted", file=sys.stderr)
        return 130
    if env is not None:
        _print_gym_evaluation(result, env, task)
    return status


def _write_outputs(args: argparse.Namespace, result) -> int:
    """Save the policy and draw the figure, as asked: 0, or 2 if one of them failed."""
    status = 0
    # One failing output does not cost the others: each is tried, failures are reported.
    if args.save:
        try:  # every policy fit returns can be saved (π0 too)
            result.policy.save(args.save)
            print(f"policy written to {args.save}")
        except EXPECTED_ERRORS as exc:
            output_failed("the policy to", args.save, exc)
            status = 2
    if args.save_result:
        try:
            result.save(args.save_result)
            print(f"result written to {args.save_result} (torchdrcpi.load_result reads it)")
        except EXPECTED_ERRORS as exc:
            output_failed("the result to", args.save_result, exc)
            status = 2
    if args.plot:
        try:
            result.plot(args.plot)
            print(f"figure written to {args.plot}")
        except Exception as exc:  # matplotlib raises many types (missing extra, bad format)
            output_failed("the figure to", args.plot, exc)
            status = 2
    if args.plot_arm:
        gif = args.plot_arm.lower().endswith(".gif")
        try:  # a .gif is the animation, any other figure format the strip of frames
            if gif:
                result.plot_arm(gif=args.plot_arm)
            else:
                result.plot_arm(args.plot_arm)
            print(f"{'animation' if gif else 'figure'} of the arm written to {args.plot_arm}")
        except Exception as exc:  # as for --plot
            output_failed("the arm's figure to", args.plot_arm, exc)
            status = 2
    return status


def _check_plot_arm(path: str, domain: str) -> None:
    """``--plot-arm``: the acrobot (by name or gymnasium id), and a file it can write."""
    from torchdrcpi._acrobot_figure import check_gif_path
    from torchdrcpi.plotting import check_figure_path

    if domain != "acrobot":
        raise ValueError(
            f"--plot-arm draws the acrobot's arm; {domain!r} is not the acrobot "
            "(use acrobot or Acrobot-v1, or --plot for the policy map)"
        )
    if path.lower().endswith(".gif"):
        check_gif_path(path, "--plot-arm")
    else:
        check_figure_path(path, "--plot-arm")


def _check_gym_evaluate(args: argparse.Namespace, task) -> None:
    """``--gym-evaluate`` needs a gymnasium id and gymnasium (before anything is built)."""
    import importlib.util

    from torchdrcpi.gym import GYM_INSTALL_HINT

    if task is None:
        raise ValueError(
            f"--gym-evaluate needs a gymnasium id ({', '.join(gym_ids.ids())}), got "
            f"{args.domain!r}; judge other domains with torchdrcpi.gym.evaluate"
        )
    if importlib.util.find_spec("gymnasium") is None:
        raise ValueError(f"--gym-evaluate needs gymnasium: {GYM_INSTALL_HINT}")


def _gym_env_to_judge(gym_id: str, domain):
    """gymnasium's environment of the id, checked against the domain the fit runs on
    (before the fit: a mismatch is reported in seconds)."""
    import gymnasium
    import numpy as np

    from torchdrcpi.gym import observation_to_state

    env = gymnasium.make(gym_id)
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
    with the noise or without it (fit's own PoorPolicyWarning, in the CLI's words)."""
    from torchdrcpi.result import poor_policy_message

    message = poor_policy_message(result, seed="--seed", rollouts="--set K=...")
    if message is not None:
        print(f"torchdrcpi: warning: {message}", file=sys.stderr)
