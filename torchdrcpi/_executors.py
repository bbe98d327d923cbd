"""Where a sweep's runs execute: this process, spawned worker processes, or Ray tasks.

Both executors yield each run's record as it finishes and never raise for a run: a run
whose worker process (or Ray node) died comes back as a failed record, which the next
sweep on the same records file retries.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from typing import TYPE_CHECKING, Any

from torchdrcpi._install import install_hint
from torchdrcpi._records_file import Job, failed_record

if TYPE_CHECKING:
    # One run: a job and its fit() parameters to its record (experiments.run_job).
    Run = Callable[[Job, dict[str, Any]], dict[str, Any]]

EXECUTORS = ("local", "ray")
RAY_INSTALL_HINT = install_hint("ray")


def check_executor(executor: str, address: str | None, workers: int = 1) -> None:
    """Raise ``ValueError`` for an unknown executor, or an address it cannot use.

    Parameters
    ----------
    executor : str
        ``"local"`` or ``"ray"``.
    address : str or None
        Ray cluster address: None, ``"auto"``, ``"host:port"`` or ``"ray://host:port"``.
    workers : int
        Local worker processes; more than 1 is refused with ``executor="ray"``.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {executor!r}")
    if executor == "local":
        if address is not None:
            raise ValueError(f"address is for executor='ray' only, got address={address!r}")
        return
    if workers != 1:
        raise ValueError(
            "workers sets the local executor's processes; with executor='ray' every CPU of "
            "the Ray cluster is used (to use fewer, start Ray with ray.init(num_cpus=N) or "
            "ray start --num-cpus N)"
        )
    if address is None or address == "auto":
        return
    if not isinstance(address, str):
        raise ValueError(f"address must be a string or None, got {address!r}")
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not (sep and host and port.isdigit() and 0 < int(port) < 65536) or "/" in host:
        raise ValueError(
            f"address must be 'auto', 'host:port' or 'ray://host:port', got {address!r}"
        )


MAIN_GUARD_MESSAGE = (
    "sweep() was called again by a spawned worker process: each worker starts by running "
    "the script that started the sweep, and this script calls sweep() at its top level. "
    'Put the sweep under `if __name__ == "__main__":` (see docs/cluster.md, "Sweeps from '
    'a script")'
)
# Set while a driver starts its workers: where a worker that re-ran the sweep says so.
_GUARD_ENV = "TORCHDRCPI_SWEEP_GUARD_MARKER"


def check_not_spawning() -> None:
    """End a spawned worker that re-runs the driver's script up to a sweep (no guard).

    A spawned worker imports the main script before it takes any work; a script without
    ``if __name__ == "__main__":`` then calls ``sweep()`` again, which would meet the
    driver's records lock or start workers of its own. The worker leaves a mark for the
    driver (which raises :data:`MAIN_GUARD_MESSAGE`) and exits.
    """
    if not getattr(multiprocessing.current_process(), "_inheriting", False):
        return
    marker = os.environ.get(_GUARD_ENV)
    if marker:
        with contextlib.suppress(OSError):
            open(marker, "w").close()
        raise SystemExit(1)  # the driver explains, once
    raise SystemExit(MAIN_GUARD_MESSAGE)


@contextlib.contextmanager
def _guard_marker() -> Iterator[str]:
    """A path the workers started in this block can mark (see :func:`check_not_spawning`)."""
    folder = tempfile.mkdtemp(prefix="torchdrcpi-sweep-")
    marker = os.path.join(folder, "unguarded")
    before = os.environ.get(_GUARD_ENV)
    os.environ[_GUARD_ENV] = marker
    try:
        yield marker
    finally:
        if before is None:
            os.environ.pop(_GUARD_ENV, None)
        else:
            os.environ[_GUARD_ENV] = before
        shutil.rmtree(folder, ignore_errors=True)


def local_runs(run: Run, todo: list[Job], params: dict[str, Any], workers: int) -> Iterator[dict]:
    """Records of ``todo`` as they finish, from this process or spawned worker processes.

    ``run`` is a module-level function: the workers import it by name.
    """
    if workers == 1 or len(todo) <= 1:
        for job in todo:
            yield run(job, params)
        return
    # spawn: workers start clean (no inherited torch thread pools or CUDA state), so the
    # domains registered here are registered there again
    from torchdrcpi import domains

    user = domains.registered_by_user()
    try:
        pickle.dumps(user)
    except Exception as exc:
        raise ValueError(
            f"the registered domains {sorted(user)} cannot reach worker processes "
            f"(workers={workers}): define their classes at a module's top level ({exc})"
        ) from None
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=get_context("spawn"),
        initializer=_start_worker,
        initargs=(os.getpid(), user),
    )
    with _guard_marker() as marker:
        try:
            with _sigint_ignored():  # Ctrl-C is the driver's alone (workers inherit SIG_IGN)
                futures = {pool.submit(run, job, params): job for job in todo}
            for fut in as_completed(futures):
                try:
                    record = fut.result()
                except Exception as exc:  # the worker process died (OOM, signal, ...)
                    if isinstance(exc, BrokenProcessPool) and os.path.exists(marker):
                        raise RuntimeError(MAIN_GUARD_MESSAGE) from None
                    error = f"worker died: {type(exc).__name__}: {exc}"
                    record = failed_record(futures[fut], params, error)
                yield record
        except BaseException:  # Ctrl-C, or the driver stopped early: abandon the runs
            _abandon(pool)
            raise
        pool.shutdown(wait=True)


@contextlib.contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored in this block (main thread only), so the processes it spawns ignore
    it: a Ctrl-C to the terminal's whole group reaches the driver only, which stops them."""
    import signal

    try:
        before = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)


def _abandon(pool: ProcessPoolExecutor) -> None:
    """Stop ``pool`` without waiting for its running runs: their workers are terminated.

    The pool cancels its queued runs itself (``cancel_futures``), so its manager thread
    never sets a result on a future cancelled here (``InvalidStateError`` in 3.11).
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    time.sleep(0.05)  # let the manager thread drop the queued runs first
    for p in processes:
        with contextlib.suppress(Exception):
            p.terminate()


_PR_SET_PDEATHSIG = 1  # from <linux/prctl.h>
_PARENT_POLL_S = 1.0


def _register(user_domains: dict[str, Any]) -> None:
    """Register the driver's domains in this (worker) process."""
    from torchdrcpi import domains

    for name, cls in user_domains.items():
        domains.register(name, cls, overwrite=True)


def _start_worker(parent: int, user_domains: dict[str, Any]) -> None:
    """Worker initializer: the driver's registered domains, and an end with the driver."""
    _register(user_domains)
    _exit_with_parent(parent)


def _exit_with_parent(parent: int) -> None:
    """Worker initializer: end this worker when the sweep's driver process ``parent`` dies.

    A driver killed with SIGKILL runs no cleanup, and its idle workers would otherwise
    wait for work for as long as they live. On Linux the kernel sends SIGTERM on the
    parent's death (``prctl(PR_SET_PDEATHSIG)``); everywhere, a daemon thread also checks
    once a second whether the worker has been re-parented, and exits if so.
    """
    import signal
    import threading

    if sys.platform.startswith("linux"):
        with contextlib.suppress(Exception):  # best effort: the thread below still runs
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
    if os.getppid() != parent:  # the parent died before the line above took effect
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(_PARENT_POLL_S)
            if os.getppid() != parent:
                os._exit(1)  # nothing to flush: only the driver writes records

    threading.Thread(target=watch, name="torchdrcpi-parent-watch", daemon=True).start()


def ray_available() -> bool:
    """Whether ``executor="ray"`` can run here (the ``ray`` extra is installed).

    Returns
    -------
    bool
    """
    try:
        import_ray()
    except ImportError:
        return False
    return True


def import_ray():
    """Ray, imported on first use only: it is an optional extra."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(
            f"executor='ray' needs Ray, which is not installed: {RAY_INSTALL_HINT}"
        ) from exc
    return ray


def _is_cuda(device: Any) -> bool:
    return device is not None and str(device).startswith("cuda")


def check_ray_device(params: dict[str, Any]) -> None:
    """Refuse a device Ray cannot honour: a CUDA run must ask for plain ``"cuda"``."""
    device = params.get("device")
    if _is_cuda(device) and str(device) != "cuda":
        # Ray hides every GPU but the one it gives a task: that one is always "cuda".
        raise ValueError(
            f"with executor='ray' use device='cuda' (Ray assigns each run its GPU), got {device!r}"
        )


def ray_resources(params: dict[str, Any]) -> dict[str, Any]:
    """What one run asks of Ray: a CPU, plus a GPU for a CUDA run; never retried by Ray."""
    resources: dict[str, Any] = {"num_cpus": 1, "max_retries": 0}
    if _is_cuda(params.get("device")):
        resources["num_gpus"] = 1
    return resources


def _ray_task(
    run: Run, job: Job, params: dict[str, Any], user_domains: dict[str, Any]
) -> dict[str, Any]:
    """The body of one Ray task (a worker's title names it): exactly the local run, with the
    driver's registered domains (a Ray worker is a fresh interpreter too)."""
    _register(user_domains)
    return run(job, params)


def ray_runs(
    run: Run, todo: list[Job], params: dict[str, Any], address: str | None
) -> Iterator[dict]:
    """Records of ``todo`` as they finish, one Ray task per run, each ``run(job, params)``.

    ``max_retries=0``: a task whose worker process or node dies comes back as a failed
    record at once, which the next sweep on the same records file retries, as with the
    local executor. A Ray instance this function starts is shut down when it ends; one the
    caller initialised is left running.
    """
    ray = import_ray()
    from ray import exceptions as ray_exceptions

    own = not ray.is_initialized()
    if own:
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no usage reports sent out
        if address is None:
            # A private local instance on this machine: no dashboard to serve.
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    pending: dict[Any, Job] = {}
    try:
        task = ray.remote(**ray_resources(params))(_ray_task)
        from torchdrcpi import domains

        user = domains.registered_by_user()
        pending = {task.remote(run, job, params, user): job for job in todo}
        while pending:
            (ref,), _ = ray.wait(list(pending), num_returns=1)
            job = pending.pop(ref)
            try:
                record = ray.get(ref)
            except ray_exceptions.RayError as exc:  # worker crashed, node died, task lost
                error = f"ray task died: {type(exc).__name__}: {_first_line(exc)}"
                record = failed_record(job, params, error)
            yield record
    finally:
        for ref in pending:  # the driver stopped early: don't leave runs burning CPUs
            with contextlib.suppress(Exception):  # best effort: the cluster may be gone
                ray.cancel(ref, force=True)
        if own:
            ray.shutdown()


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""
