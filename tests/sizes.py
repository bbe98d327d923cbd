"""Small fit sizes that several test files share: a fit of seconds, not minutes.

A size used by one file only stays in that file.
"""

from __future__ import annotations

# one iteration of one attempt on a few rollouts: enough to reach every check of a fit
TINY = dict(
    K=4, U=20, L=1, evaluation_episodes=5, evaluation_steps=50, max_iterations=1, progress=False
)
# the same as ``--set`` items of the CLI
TINY_ITEMS = [f"{k}={v}" for k, v in TINY.items() if k != "progress"]
# the smallest sweep parameters (no ``progress``: a sweep's params are a run's config)
TINY_SWEEP = dict(K=2, U=20, L=1, max_iterations=1, evaluation_episodes=5, evaluation_steps=50)
# one attempt of a few short rollouts: nothing much is learned, every output is produced
ONE_ATTEMPT = dict(K=4, U=20, H=20, attempts=1, evaluation_episodes=5, evaluation_steps=50)


def set_options(items: list[str] = TINY_ITEMS) -> list[str]:
    """``items`` as CLI options: ``["--set", "K=4", "--set", ...]``."""
    return [x for item in items for x in ("--set", item)]


TINY_SET = set_options()
