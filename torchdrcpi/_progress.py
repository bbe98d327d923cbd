"""How runs report themselves: one performance format, sweep time estimates, progress bars.

- :func:`format_performance`: success first, then the mean steps to the goal (goal
  domains) or the balanced steps (the pendulum), then the return; the same text in the
  progress lines, the summaries and the figure titles.
- :class:`RunTimeEstimator`: the time a sweep has left, learned per (domain, kernel,
  algorithm) from the runs done and, before the first one of a kind, from
  :data:`TYPICAL_RUN_SECONDS` scaled by how fast this machine has been so far.
- :class:`SweepProgress`: a tqdm bar where a person watches (a terminal, or Jupyter through
  ``tqdm.auto``), plain lines where output is piped or logged, or when tqdm (an optional
  dependency, ``pip install tqdm``) is not installed.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from collections.abc import Iterable, Mapping
from typing import Any, TextIO

from torchdrcpi import _validate

__all__ = [
    "TYPICAL_RUN_SECONDS",
    "FitProgress",
    "Progress",
    "RunTimeEstimator",
    "SweepProgress",
    "format_duration",
    "format_performance",
    "format_record",
    "format_return",
    "format_success",
    "progress_level",
    "reporter",
]

#: ``(domain, kernel, algorithm)``; callers may pass any sequence of str (made a tuple).
Key = tuple[str, ...]

# Seconds of one single-threaded run with the library's defaults on a 2-core CPU: the median
# ``time_s`` per key in docs/results/robustness/library.jsonl (seeds 0–29, two runs at a
# time on a shared machine, so on the slow side). The acrobot's RCPI keys were not run
# with these defaults: twice their time with the paper's method (the evaluation now runs
# twice); the acrobot POLY DRCPI key as the RBF one (its 10 runs shared the machine with
# other heavy jobs). A first estimate only: the estimator replaces it with this machine's times as
# runs finish.
_COLUMNS = (("rbf", "rcpi"), ("rbf", "drcpi"), ("poly", "rcpi"), ("poly", "drcpi"))
_SECONDS = {  # by domain, in the order of _COLUMNS
    "pendulum": (19.4, 4.3, 17.8, 3.8),
    "mountain_car": (20.5, 4.6, 28.5, 5.4),
    "acrobot": (126.0, 45.0, 103.0, 45.0),
}
TYPICAL_RUN_SECONDS: dict[Key, float] = {
    (domain, kernel, algorithm): seconds
    for domain, row in _SECONDS.items()
    for (kernel, algorithm), seconds in zip(_COLUMNS, row, strict=True)
}
# A run of a kind the table does not know (e.g. a user's domain), before any run finished.
UNKNOWN_RUN_SECONDS = 10.0


def format_success(rate: float) -> str:
    """A success rate in percent with up to three significant digits.

    Parameters
    ----------
    rate : float
        In [0, 1].

    Returns
    -------
    str
        E.g. ``"48%"``, ``"99.5%"``, ``"100%"``.
    """
    if math.isnan(rate):
        return "–"
    return f"{100 * rate:.3g}%"


def format_return(value: float) -> str:
    """A mean return with four decimals, ``-0.0000`` written ``0.0000``.

    Parameters
    ----------
    value : float
        The return; NaN (no episode to average) is written ``"–"``.

    Returns
    -------
    str
    """
    if math.isnan(value):
        return "–"
    text = f"{value:.4f}"
    return "0.0000" if text == "-0.0000" else text


def format_performance(
    success: float,
    steps: float,
    mean_return: float,
    goal: bool = True,
    *,
    return_std: float | None = None,
) -> str:
    """Success, steps and return, in that order: what people read first comes first.

    Parameters
    ----------
    success : float
        Success rate in [0, 1].
    steps : float
        Mean episode length; an episode that fails counts its whole length.
    mean_return : float
        Mean discounted return.
    goal : bool
        The domain's ``termination_is_success``: the steps are steps *to the goal* (fewer
        is better) when True, steps *balanced* (more is better) when False.
    return_std : float, optional
        Shown as ``± std`` after the return.

    Returns
    -------
    str
        E.g. ``"success 48%, steps to goal 312, discounted return -41.2032"`` (the paper's
        yardstick, the domain's reward discounted; said so, as gymnasium's is not).
    """
    what = "steps to goal" if goal else "balanced steps"
    shown = "–" if math.isnan(steps) else f"{steps:.0f}"
    text = (
        f"success {format_success(success)}, {what} {shown}, "
        f"discounted return {format_return(mean_return)}"
    )
    if return_std is not None:
        text += f" (± {return_std:.4f})"
    return text


def format_duration(seconds: float) -> str:
    """``"45s"``, ``"3m05s"`` or ``"2h10m"``.

    Parameters
    ----------
    seconds : float
        Rounded to whole seconds; a negative duration counts as 0.

    Returns
    -------
    str
    """
    s = max(0, round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


class RunTimeEstimator:
    """Time left in a sweep, learned per (domain, kernel, algorithm).

    A run of a kind already seen is expected to take the mean time of those runs. A run of
    a kind not seen yet takes its :data:`TYPICAL_RUN_SECONDS` entry times this machine's
    speed so far (the seen runs' total time over their typical total), so one slow kind
    does not make every other kind look slow, and the first minutes of a sweep of fast
    runs do not promise a short sweep when slow runs are still to come.

    Parameters
    ----------
    typical : mapping, optional
        Seconds per run by ``(domain, kernel, algorithm)``; default
        :data:`TYPICAL_RUN_SECONDS`.
    workers : int
        Runs at once; the time left is the work left shared by them.
    """

    def __init__(self, typical: Mapping[Key, float] | None = None, workers: int = 1) -> None:
        self.typical = dict(TYPICAL_RUN_SECONDS if typical is None else typical)
        self.workers = max(1, int(workers))
        self._seen: dict[Key, list[float]] = {}

    def add(self, key: Key, seconds: float) -> None:
        """Learn from a finished run.

        Parameters
        ----------
        key : tuple of str
            ``(domain, kernel, algorithm)``.
        seconds : float
            Its wall time (``time_s`` of its record).
        """
        if math.isfinite(seconds) and seconds >= 0:
            self._seen.setdefault(tuple(key), []).append(float(seconds))

    def _speed(self) -> float:
        known = [
            (sum(v), len(v) * self.typical[k]) for k, v in self._seen.items() if k in self.typical
        ]
        spent, typical = sum(s for s, _ in known), sum(t for _, t in known)
        return spent / typical if typical > 0 else 1.0

    def run_seconds(self, key: Key) -> float:
        """Expected seconds of one more run of ``key``.

        Parameters
        ----------
        key : tuple of str
            ``(domain, kernel, algorithm)``.

        Returns
        -------
        float
        """
        key = tuple(key)
        seen = self._seen.get(key)
        if seen:
            return sum(seen) / len(seen)
        if key in self.typical:
            return self.typical[key] * self._speed()
        every = [t for v in self._seen.values() for t in v]
        return sum(every) / len(every) if every else UNKNOWN_RUN_SECONDS

    def remaining(self, keys: Iterable[Key]) -> float:
        """Expected wall seconds of the runs ``keys`` (one entry per run still to do).

        Parameters
        ----------
        keys : iterable of tuple of str
            The kinds of the runs left, with repetition.

        Returns
        -------
        float
            Their total time over the workers, but at least the longest of them.
        """
        times = [self.run_seconds(k) for k in keys]
        if not times:
            return 0.0
        return max(sum(times) / min(self.workers, len(times)), max(times))


def _in_notebook() -> bool:
    shell = sys.modules.get("IPython")
    ip = getattr(shell, "get_ipython", lambda: None)() if shell else None
    return ip is not None and hasattr(ip, "kernel")


def _tqdm_class(stream: TextIO) -> Any:
    """tqdm's bar class when a person watches ``stream``, else None (plain lines)."""
    notebook = _in_notebook()
    if not notebook and not (hasattr(stream, "isatty") and stream.isatty()):
        return None
    if notebook and importlib.util.find_spec("ipywidgets") is None:
        # tqdm's notebook bar is an ipywidget: without one tqdm.auto warns ("IProgress not
        # found") and redraws a text bar into the cell, so plain lines read better
        return None
    try:  # optional: imported only when a bar would be shown
        from tqdm.auto import tqdm
    except ImportError:
        return None
    return tqdm


class SweepProgress:
    """Reports a sweep's finished runs: a bar, or one line per run.

    Parameters
    ----------
    total : int
        Runs in the sweep.
    done : int
        Runs already recorded before this sweep started.
    stream : file, optional
        Where to report; default ``sys.stderr``.
    bar : bool or None
        Force (True) or refuse (False) the tqdm bar; None decides: a bar on a terminal or
        in Jupyter when tqdm is installed, lines otherwise.
    """

    def __init__(
        self, total: int, done: int = 0, stream: TextIO | None = None, bar: bool | None = None
    ) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.total = total
        cls = _tqdm_class(self.stream) if bar is not False else None
        if bar and cls is None:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                cls = None
            else:
                cls = tqdm
        self._bar = None
        if cls is not None:
            self._bar = cls(
                total=total,
                initial=done,
                file=self.stream,
                unit="run",
                dynamic_ncols=True,
                # tqdm's own estimate assumes equal runs: ours goes in the postfix
                bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
            )

    @property
    def uses_bar(self) -> bool:
        """Whether a tqdm bar is shown.

        Returns
        -------
        bool
        """
        return self._bar is not None

    def update(self, line: str, eta_s: float | None) -> None:
        """Report one finished run.

        Parameters
        ----------
        line : str
            What the run did (the bar shows it as its description, lines print it).
        eta_s : float or None
            Estimated seconds left.
        """
        eta = "" if eta_s is None else f"ETA {format_duration(eta_s)}"
        if self._bar is None:
            tail = f", {eta}" if eta else ""
            print(f"{line}{tail}", file=self.stream, flush=True)
            return
        self._bar.set_postfix_str(eta, refresh=False)
        self._bar.update(1)
        self._bar.write(line, file=self.stream)

    def close(self) -> None:
        """Close the bar (nothing for lines)."""
        if self._bar is not None:
            self._bar.close()


def record_printer(line: Any) -> Any:
    """A progress callback that prints ``line(record)`` to stderr, flushed.

    Parameters
    ----------
    line : callable
        Record → text.

    Returns
    -------
    callable
        Record → None.
    """

    def report(record: Any) -> None:
        print(line(record), file=sys.stderr, flush=True)

    return report


def format_record(r: Any, goal: bool = True) -> str:
    """One progress line for an attempt: success (and noise-free success), steps, return.

    Parameters
    ----------
    r : AttemptRecord
        A :class:`~torchdrcpi.records.AttemptRecord`.
    goal : bool
        The domain's ``termination_is_success``: steps to the goal (True) or balanced
        steps (False, the pendulum).

    Returns
    -------
    str
    """
    pos = sum(p for p, _ in r.training_sizes)
    neg = sum(n for _, n in r.training_sizes)
    head = f"iteration {r.iteration} attempt {r.attempt}"
    where = f"{len(r.probe_states)} {r.probe_kind} probes, data +{pos}/-{neg}"
    if r.evaluation is None and getattr(r, "rejected_at", None) is not None:
        return (
            f"{head}: rejected at evaluation step {r.rejected_at}, sure not to beat the "
            f"current policy ({where}, SVs {r.support_vectors}, {r.seconds:.1f} s)"
        )
    if r.evaluation is None:
        return f"{head}: no training data ({where}, {r.seconds:.1f} s)"
    e = r.evaluation
    perf = format_performance(e.success_rate, e.mean_steps, e.mean_return, goal)
    if e.noise_free is not None:
        perf = perf.replace(",", f" ({format_success(e.noise_free.success_rate)} noise-free),", 1)
    return (
        f"{head}: {perf}{' ACCEPTED' if r.accepted else ''} "
        f"({where}, SVs {r.support_vectors}, {r.seconds:.1f} s)"
    )


#: Verbosity levels of ``fit(progress=...)``: True is 1, False and None are 0.
SILENT, ITERATIONS, ATTEMPTS = 0, 1, 2
# At level 1 without a bar, a line on how the iteration goes at most this often (seconds):
# an iteration of restarts can run for minutes.
HEARTBEAT_S = 30.0


class Progress:
    """What the loop tells about a run: every attempt's record and the run's milestones.

    The loop calls :meth:`attempt` for every record (the plain callable form a user's
    ``progress`` takes) and the milestone hooks around them; here they do nothing.
    """

    def attempt(self, record: Any) -> None:
        """One attempt's :class:`~torchdrcpi.records.AttemptRecord`."""

    def started(self, initial: Any, seconds: float) -> None:
        """perf(π0) is known (``seconds``: what it took)."""

    def iteration_started(self, k: int, restarts_left: int, may_restart: bool) -> None:
        """Iteration ``k`` begins; ``may_restart``: a failed iteration may restart."""

    def iteration_ended(
        self, k: int, records: list, accepted: Any, restarts_left: int, may_restart: bool
    ) -> None:
        """Iteration ``k`` ended: its records, the accepted one (or None); ``may_restart``:
        whether the next iteration may restart."""

    def finished(self, stopped_by: str) -> None:
        """The loop ended (before the final evaluation)."""


class _Callback(Progress):
    """A user's callable: it receives the attempt records, nothing else."""

    def __init__(self, receive: Any) -> None:
        self.receive = receive

    def attempt(self, record: Any) -> None:
        self.receive(record)


class FitProgress(Progress):
    """A fit's progress as a person reads it: budgets, time left, a bar or lines.

    Level 1 prints a header with the run's budget (iterations, attempts, restarts), π0's
    performance, then one line per iteration; where a person watches (a terminal, Jupyter)
    and tqdm is installed, a bar follows the current iteration's attempts, and without one
    a line tells how the iteration goes at most every :data:`HEARTBEAT_S` seconds. Level 2
    adds one line per attempt. Every line that gives a time left says it is an estimate:
    the time the attempts left in this iteration's budget take at the mean cost of those
    done (by probe kind), plus the final evaluation (twice perf(π0)'s cost): how long
    the run still takes if nothing more improves.

    Parameters
    ----------
    config : Config
        The run's budgets.
    goal : bool
        The domain's ``termination_is_success``.
    level : int
        1 or 2.
    prefix : str
        Names the run of several (``best_of``).
    stream : file, optional
        Default ``sys.stderr``.
    bar : bool or None
        Force or refuse the tqdm bar; None: where a person watches.
    units : callable, optional
        The accepted attempt's record → text or None, appended to the line of its
        iteration (a fit by gymnasium id: its episode reward).
    """

    def __init__(
        self,
        config: Any,
        goal: bool,
        level: int = ITERATIONS,
        prefix: str = "",
        stream: TextIO | None = None,
        bar: bool | None = None,
        units: Any = None,
    ) -> None:
        self.config, self.goal, self.level, self.prefix = config, goal, level, prefix
        self.stream = sys.stderr if stream is None else stream
        self.units = units
        self._bar_wanted = bar
        self._bar: Any = None
        self._clock = time.perf_counter()
        self._t0 = self._clock
        self._seconds: dict[str, list[float]] = {}  # attempt seconds by probe kind
        self._final_s = 0.0
        self._k, self._in_iteration = 0, 0
        self._restarts_left, self._may_restart = config.restarts, False
        self._iteration_t0 = self._last_line = self._clock

    # -- what a line says -------------------------------------------------------------
    def _print(self, text: str) -> None:
        line = self.prefix + text
        if self._bar is not None:
            self._bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def _mean_seconds(self, kind: str | None) -> float:
        every = [t for v in self._seconds.values() for t in v]
        chosen = self._seconds.get(kind or "", []) or every
        return sum(chosen) / len(chosen) if chosen else math.nan

    def _left(self) -> tuple[int, int]:
        """Attempts the current iteration may still run: of its L, and restarts."""
        c, done = self.config, self._in_iteration
        restarts = self._restarts_left if self._may_restart else 0
        if done <= c.attempts:
            return c.attempts - done, restarts
        return 0, max(0, restarts - (done - c.attempts))

    def _budget(self) -> int:
        return sum(self._left())

    def time_left(self) -> float:
        """Estimated seconds until the run ends if nothing more improves: the current
        iteration's remaining attempts at their mean cost (restarts at the uniform
        attempts'), and the final evaluation.

        Returns
        -------
        float
            NaN before any attempt finished.
        """
        regular, restarts = self._left()
        kind = "uniform" if self._seconds.get("uniform") else None
        left = 0.0
        if regular:
            left += regular * self._mean_seconds(None)
        if restarts:
            left += restarts * self._mean_seconds(kind)
        return left + self._final_s

    def _eta(self) -> str:
        left = self.time_left()
        if math.isnan(left):
            return ""
        return f"at most ~{format_duration(left)} left if nothing more improves (estimate)"

    def _where(self) -> str:
        """``"attempt 19 (restart 9 of 16)"`` or ``"attempt 3 of 10"``."""
        c, n = self.config, self._in_iteration
        if n <= c.attempts:
            return f"attempt {n} of {c.attempts}"
        used = c.restarts - self._restarts_left + (n - c.attempts)
        return f"attempt {n} (restart {used} of {c.restarts})"

    def _iteration(self, k: int) -> str:
        return f"iteration {k} of at most {self.config.max_iterations}"

    # -- the hooks ----------------------------------------------------------------------
    def started(self, initial: Any, seconds: float) -> None:
        c = self.config
        self._final_s = 2 * seconds  # the final evaluation: noisy and noise-free
        restarts = f", {c.restarts} restarts in reserve" if c.restarts else ""
        self._print(
            f"{c.algorithm.upper()}: at most {c.max_iterations} iterations of "
            f"{c.attempts} attempts{restarts}"
        )
        perf = format_performance(
            initial.success_rate, initial.mean_steps, initial.mean_return, self.goal
        )
        self._print(f"random initial policy: {perf} ({seconds:.1f} s)")

    def iteration_started(self, k: int, restarts_left: int, may_restart: bool) -> None:
        self._k, self._in_iteration = k, 0
        self._restarts_left, self._may_restart = restarts_left, may_restart
        self._iteration_t0 = self._last_line = time.perf_counter()
        cls = self._bar_class()
        if cls is not None:
            if self._bar is None:
                self._bar = cls(
                    total=self._budget(),
                    file=self.stream,
                    unit="attempt",
                    dynamic_ncols=True,
                    leave=False,
                    bar_format="{l_bar}{bar}| {n_fmt}/{total_fmt} [{elapsed}{postfix}]",
                )
            else:
                self._bar.reset(total=self._budget())
            self._bar.set_description_str(f"{self.prefix}{self._iteration(k)}", refresh=True)

    def _bar_class(self) -> Any:
        if self._bar_wanted is False:
            return None
        cls = _tqdm_class(self.stream)
        if cls is None and self._bar_wanted:
            try:
                from tqdm.auto import tqdm
            except ImportError:
                return None
            return tqdm
        return cls

    def attempt(self, record: Any) -> None:
        self._in_iteration = record.attempt
        self._seconds.setdefault(record.probe_kind, []).append(record.seconds)
        eta = self._eta()
        if self._bar is not None:
            self._bar.total = self._in_iteration + self._budget()
            post = self._where() if record.attempt > self.config.attempts else ""
            self._bar.update(1)
            # attempts are seconds apart: every one is shown
            self._bar.set_postfix_str(", ".join(p for p in (post, eta) if p), refresh=True)
        if self.level >= ATTEMPTS:
            extra = "" if record.attempt <= self.config.attempts else f" ({self._where()})"
            self._print(f"{format_record(record, self.goal)}{extra}; {eta}")
            return
        now = time.perf_counter()
        if self._bar is None and now - self._last_line >= HEARTBEAT_S:
            self._last_line = now
            spent = format_duration(now - self._iteration_t0)
            self._print(f"{self._iteration(self._k)}: {self._where()} done ({spent}); {eta}")

    def iteration_ended(
        self, k: int, records: list, accepted: Any, restarts_left: int, may_restart: bool
    ) -> None:
        c = self.config
        spent = time.perf_counter() - self._iteration_t0
        elapsed = format_duration(time.perf_counter() - self._t0)
        n = len(records)
        cost = f"{n} attempt{'s' if n != 1 else ''}, {format_duration(spent)}; elapsed {elapsed}"
        restarts = f", restarts {c.restarts - restarts_left} of {c.restarts} used"
        if c.restarts == 0:
            restarts = ""
        # what the next iteration may still cost, if it improves nothing
        self._in_iteration, self._restarts_left, self._may_restart = 0, restarts_left, may_restart
        eta = self._eta() if accepted is not None else ""
        if eta:
            restarts += f"; {eta}"
        if accepted is None:
            self._print(f"{self._iteration(k)}: no attempt improved ({cost}{restarts})")
            return
        e = accepted.evaluation
        perf = format_performance(e.success_rate, e.mean_steps, e.mean_return, self.goal)
        if e.noise_free is not None:
            perf += f"; noise-free success {format_success(e.noise_free.success_rate)}"
        shown = None if self.units is None else self.units(accepted)
        if shown:
            perf += f"; {shown}"
        where = f"attempt {accepted.attempt}"
        self._print(f"{self._iteration(k)}: accepted {where}: {perf} ({cost}{restarts})")

    def finished(self, stopped_by: str) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        if stopped_by == "interrupted":
            self._print("interrupted: evaluating the best policy so far")


def progress_level(progress: Any) -> int | None:
    """The verbosity of ``progress`` (0, 1, 2), or None for a callable.

    Parameters
    ----------
    progress : bool, int, None or callable

    Returns
    -------
    int or None
    """
    value = _validate.progress(progress)
    if value is None or value is False:
        return SILENT
    if value is True:
        return ITERATIONS
    if isinstance(value, int):
        return value
    return None


def reporter(
    progress: Any, goal: bool = True, prefix: str = "", config: Any = None, units: Any = None
) -> Progress:
    """Where a run's progress goes: ``True`` or ``1`` prints a line per iteration (with
    ``config``; the loop itself never prints; ``prefix`` names the run of several), ``2`` a
    line per attempt too, a callable receives the attempt records, ``0``/``False``/``None``
    drops them.

    Parameters
    ----------
    progress : bool, int, None or callable
    goal : bool
        The domain's ``termination_is_success`` (how the lines read).
    prefix : str
    config : Config, optional
        The run's budgets; without it, levels 1 and 2 print one line per attempt (the
        records alone).
    units : callable, optional
        See :class:`FitProgress`.

    Returns
    -------
    Progress
    """
    level = progress_level(progress)  # the one check of what progress may be
    if level is None:
        return _Callback(progress)
    if level == SILENT:
        return Progress()
    if config is None:
        return _Callback(record_printer(lambda r: prefix + format_record(r, goal)))
    return FitProgress(config, goal, level, prefix, units=units)
