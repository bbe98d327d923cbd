"""The run's random streams: one per purpose, derived from the seed by ``SeedSequence``."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["Streams"]


class Streams:
    """Independent random streams derived from the run's seed by ``numpy.SeedSequence``.

    A stream is named by its purpose and, for per-attempt streams, by the iteration and
    the attempt, so changing one (e.g. K, or batching) leaves every other stream alone.

    Parameters
    ----------
    seed : int
    device : torch.device
        Where the generators live (unless asked for on the CPU).
    """

    PURPOSES = (
        "initial_policy",
        "simulation",
        "directed",
        "evaluation",
        "final",
        "probes",
        "visited",
        "runs",
        "selection",
        "critic",
    )

    def __init__(self, seed: int, device: torch.device) -> None:
        self.seed, self.device = int(seed), device

    def seed_of(self, purpose: str, *key: int) -> int:
        """The seed of one stream.

        Parameters
        ----------
        purpose : str
            One of :attr:`PURPOSES`.
        *key : int
            The iteration, the attempt, … where the stream is per attempt.

        Returns
        -------
        int
            A non-negative 63-bit integer.
        """
        ss = np.random.SeedSequence(self.seed, spawn_key=(self.PURPOSES.index(purpose), *key))
        # 63 bits: manual_seed takes any uint64, other consumers want a non-negative int64
        return int(ss.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))

    def generator(self, purpose: str, *key: int, cpu: bool = False) -> torch.Generator:
        """A fresh generator of one stream (the same draws every time it is asked for).

        Parameters
        ----------
        purpose : str
        *key : int
        cpu : bool
            On the CPU rather than the run's device.

        Returns
        -------
        torch.Generator
        """
        device = torch.device("cpu") if cpu else self.device
        return torch.Generator(device=device).manual_seed(self.seed_of(purpose, *key))
