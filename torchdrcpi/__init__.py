"""torchdrcpi: classification-based rollout policy iteration with directed exploration."""

from torchdrcpi import domains

__version__ = "0.1.0"

__all__ = ["domains", "__version__"]
