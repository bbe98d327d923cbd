"""The memory estimate of a fit follows how its attempts are batched."""

from torchdrcpi import domains


def test_the_memory_estimate_follows_how_attempts_are_batched():
    from torchdrcpi._batching import estimate_memory
    from torchdrcpi.api import resolve_config

    d = domains.make("pendulum")

    def est(algorithm, **kw):
        return estimate_memory(d, resolve_config(d, algorithm, "rbf", {"U": 2000, "L": 4, **kw}))

    # "auto" never batches RCPI's (uniform) attempts: the same rollouts as one at a time
    auto, one, all_ = (est("rcpi", batch_attempts=b) for b in ("auto", False, True))
    assert auto["rollouts"] == one["rollouts"] and all_["rollouts"] == 4 * one["rollouts"]
    # robust acceptance evaluates every candidate with and without the noise
    robust = est("rcpi", batch_attempts=False, acceptance="robust")
    plain = est("rcpi", batch_attempts=False, acceptance="return")
    assert robust["evaluation"] == 2 * plain["evaluation"]
    # DRCPI's directed attempts evaluate together when their probe sets fit in one U
    together = est("drcpi", batch_attempts="auto", M=100, recovery_attempts=0, acceptance="return")
    apart = est("drcpi", batch_attempts=False, M=100, recovery_attempts=0, acceptance="return")
    assert together["evaluation"] == (4 + 1) / 2 * apart["evaluation"]
