"""Where a computation ran, in a few strings.

A fit is reproducible from its seed on one platform, not across processors: the kernels
torch and its BLAS pick for a CPU round sums differently, and a rollout can then take the
other action at a near-tie. So a fit records what its numbers depend on, and a comparison
of two runs can first check that they ran in the same place.
"""

from __future__ import annotations

import os
import platform
import sys

import torch

from torchdrcpi._version import __version__

# environment variables that change which kernels run, or how they round
NUMERIC_VARIABLES = (
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "MKL_ENABLE_INSTRUCTIONS",
    "OMP_NUM_THREADS",
)


def _cpu_model() -> str:
    """The processor's name, with its family and model where Linux gives them: virtual
    machines often name only the vendor's line ("AMD EPYC"), which spans generations
    whose kernels round differently."""
    if sys.platform.startswith("linux"):
        fields: dict[str, str] = {}
        try:
            with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
                for line in f:
                    key, sep, value = line.partition(":")
                    if not sep:
                        if fields:
                            break  # the first processor's block is enough
                        continue
                    fields.setdefault(key.strip(), value.strip())
        except OSError:
            fields = {}
        name = fields.get("model name")
        if name:
            ids = [f"{k} {fields[k]}" for k in ("cpu family", "model", "stepping") if k in fields]
            return f"{name} ({', '.join(ids)})" if ids else name
    return platform.processor() or platform.machine() or "unknown"


def describe(device: torch.device | str) -> dict[str, str]:
    """The platform a computation on ``device`` runs on, now.

    Parameters
    ----------
    device : torch.device or str
        The device the computation uses.

    Returns
    -------
    dict of str to str
        ``torchdrcpi``, ``torch``, ``python``: versions; ``os``; ``cpu``: the processor's
        model name; ``cpu_capability``: the vector instructions torch's CPU kernels use
        (e.g. ``"AVX512"``); ``blas``: ``"mkl"`` or ``"other"``; ``threads``: torch's
        intra-op threads; ``device``, with the GPU's name and CUDA version on a GPU; and
        every one of :data:`NUMERIC_VARIABLES` that is set, under its own name.
    """
    device = torch.device(device)
    where = str(device)
    if device.type == "cuda":
        where += f" ({torch.cuda.get_device_name(device)}, CUDA {torch.version.cuda})"
    info = {
        "torchdrcpi": __version__,
        "torch": torch.__version__,
        "python": platform.python_version(),
        "os": platform.platform(terse=True),
        "cpu": _cpu_model(),
        "cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
        "blas": "mkl" if torch.backends.mkl.is_available() else "other",
        "threads": str(torch.get_num_threads()),
        "device": where,
    }
    info.update({k: os.environ[k] for k in NUMERIC_VARIABLES if k in os.environ})
    return info
