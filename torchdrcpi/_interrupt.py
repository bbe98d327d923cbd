"""Ctrl-C during a fit: the first SIGINT asks the loop to stop, the second aborts.

:func:`stop_on_sigint` installs a SIGINT handler for the length of a fit, in the main
thread only (elsewhere signals are not the library's to change, and it does nothing), and
puts the previous handler back afterwards. The first SIGINT only sets a flag
(:class:`StopRequest`): the loop looks at it at its safe points (after perf(π0), between
attempts, after a batch of attempts, between iterations) and ends there, keeping the best
policy accepted so far. The second one restores the previous handler and raises
:class:`KeyboardInterrupt` where the program is, as Ctrl-C does without the library.

A handler the caller installed itself (anything but Python's default) or an ignored
SIGINT is left alone: the caller has decided what Ctrl-C does. :func:`sigint_aborts` is
such a handler, for callers whose Ctrl-C must abort a fit at once (a sweep: a run it
stopped early is not a run to record).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["StopRequest", "sigint_aborts", "stop_on_sigint"]

#: What the first Ctrl-C prints (stderr): what happens now, and how to abort instead.
INTERRUPT_MESSAGE = (
    "torchdrcpi: interrupted: stopping at the next safe point (after the current attempt) "
    "and keeping the best policy so far; press Ctrl-C again to abort at once"
)


class StopRequest:
    """Whether the fit was asked to stop; calling it answers (the loop's ``stop``)."""

    def __init__(self) -> None:
        self.requested = False

    def __call__(self) -> bool:
        return self.requested


def _handler(request: StopRequest, previous: Any) -> Callable[[int, Any], None]:
    def on_sigint(signum: int, frame: Any) -> None:
        if request.requested:  # the second Ctrl-C: abort, as without the library
            signal.signal(signal.SIGINT, previous)
            raise KeyboardInterrupt
        request.requested = True
        print(INTERRUPT_MESSAGE, file=sys.stderr, flush=True)

    return on_sigint


@contextlib.contextmanager
def stop_on_sigint() -> Iterator[StopRequest]:
    """The first SIGINT inside the block sets the request; the second raises
    :class:`KeyboardInterrupt`. The previous handler is back after the block.

    Yields
    ------
    StopRequest
        Never set where no handler could be installed (not the main thread, or SIGINT
        already handled by the caller).
    """
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.default_int_handler:
        yield request  # SIG_IGN, or the caller's own handler: theirs to keep
        return
    signal.signal(signal.SIGINT, _handler(request, previous))
    try:
        yield request
    finally:
        signal.signal(signal.SIGINT, previous)


def _abort(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


@contextlib.contextmanager
def sigint_aborts() -> Iterator[None]:
    """SIGINT raises :class:`KeyboardInterrupt` at once in this block, fits included
    (their :func:`stop_on_sigint` leaves a caller's handler in charge); main thread only.

    Yields
    ------
    None
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.getsignal(signal.SIGINT)
    if previous is not signal.default_int_handler:
        yield  # ignored, or the caller's own: left as it is
        return
    signal.signal(signal.SIGINT, _abort)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
