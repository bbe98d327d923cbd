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

import math
import sys
from collections.abc import Iterable, Mapping
from typing import Any, TextIO

from torchdrcpi import _validate

__all__ = [
    "TYPICAL_RUN_SECONDS",
    "RunTimeEstimator",
    "SweepProgress",
    "format_duration",
    "format_performance",
    "format_record",
    "format_return",
    "format_success",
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
        E.g. ``"success 48%, steps to goal 312, return -41.2032"``.
    """
    what = "steps to goal" if goal else "balanced steps"
    shown = "–" if math.isnan(steps) else f"{steps:.0f}"
    text = f"success {format_success(success)}, {what} {shown}, return {format_return(mean_return)}"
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


def reporter(progress: Any, goal: bool = True, prefix: str = "") -> Any:
    """Where a run's attempt records go: ``True`` prints them (the loop itself never
    prints; ``prefix`` names the run of several), a callable receives them,
    ``False``/``None`` drops them.

    Parameters
    ----------
    progress : bool, None or callable
    goal : bool
        The domain's ``termination_is_success`` (how the lines read).
    prefix : str

    Returns
    -------
    callable
        Takes an :class:`~torchdrcpi.records.AttemptRecord`.
    """
    _validate.progress(progress)  # the one check of what progress may be
    if progress is True:
        return record_printer(lambda r: prefix + format_record(r, goal))
    if progress is False or progress is None:
        return lambda r: None
    return progress
