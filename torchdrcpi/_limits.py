"""Up-front checks of devices and memory, so that bad requests fail before any work.

:func:`check_device` (defined with the argument vocabulary in ``_validate``) turns every
way of naming an unusable device (a CUDA device on a CPU-only build, ``"meta"``,
``"cpu:1"``, a misspelling) into one ``ValueError`` that lists the devices this machine
has. :func:`check_memory` compares an estimate with the memory available on
the device and refuses work that cannot fit, with the estimate in the message.
"""

from __future__ import annotations

import os

import torch

from torchdrcpi._validate import available_devices, check_device

__all__ = ["available_devices", "available_memory", "check_device", "check_memory"]


def available_memory(device: torch.device) -> int | None:
    """Bytes free for new tensors on ``device`` (None if unknown).

    Parameters
    ----------
    device : torch.device

    Returns
    -------
    int or None
        On the CPU, ``MemAvailable`` of ``/proc/meminfo`` (else the free physical pages); on
        CUDA, the free memory reported by the driver.
    """
    if device.type == "cuda":
        try:
            return int(torch.cuda.mem_get_info(device)[0])
        except Exception:  # no driver answer: do not guess
            return None
    if device.type != "cpu":
        return None
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def _format_bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


_FIT_SIZES = (
    "n_rollouts K, n_uniform U, n_directed M, attempts L, evaluation_episodes, "
    "initial_resolution, horizon H, evaluation_steps"
)


def check_memory(estimate: dict[str, int], device: torch.device, sizes: str = _FIT_SIZES) -> None:
    """Raise ``ValueError`` if the largest item of ``estimate`` cannot fit on ``device``.

    Parameters
    ----------
    estimate : dict of str to int
        Bytes of the large allocations of the work, by what they are for (they are not all
        alive at once: the largest has to fit).
    device : torch.device
    sizes : str
        The parameters that set the sizes, as the message names them (default: ``fit``'s).

    Raises
    ------
    ValueError
        With every item of the estimate and the memory available.
    """
    if not estimate:
        return
    name, peak = max(estimate.items(), key=lambda kv: kv[1])
    free = available_memory(device)
    # Beyond 2^62 bytes nothing fits anywhere, even where the free memory is unknown.
    if (free is not None and peak > free) or peak > 1 << 62:
        items = ", ".join(f"{k} {_format_bytes(v)}" for k, v in estimate.items())
        have = "unknown" if free is None else _format_bytes(free)
        raise ValueError(
            f"this run needs about {_format_bytes(peak)} for {name} at once, more than the "
            f"{have} available on {device} (estimate: {items}); lower the sizes "
            f"({sizes})"
        )


def check_rows(rows: int, row_bytes: int, what: str, device: torch.device, sizes: str) -> None:
    """:func:`check_memory` for ``rows`` rows of ``row_bytes`` bytes each, skipped (no
    look at the free memory) below 64 MiB, which always fits.

    Parameters
    ----------
    rows, row_bytes : int
        The work's rows (e.g. episodes in one batch) and the bytes each holds at once.
    what : str
        What they are, for the message.
    device : torch.device
    sizes : str
        The parameters that set ``rows``, as the message names them.
    """
    need = rows * row_bytes
    if need >= 1 << 26:
        check_memory({what: need}, device, sizes)
