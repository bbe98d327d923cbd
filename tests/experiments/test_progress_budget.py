"""A fit's progress gives its budgets (iteration k of at most N, attempt a of L, restarts
used of their budget) and an estimate of the time left; ``progress`` 0/1/2 sets how much."""

from __future__ import annotations

import io
import warnings

import pytest
import torch

import torchdrcpi
from torchdrcpi._progress import FitProgress
from torchdrcpi.config import Config
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.records import AttemptRecord

SMALL = dict(K=8, U=100, M=25, L=3, H=100, evaluation_episodes=10, evaluation_steps=400)


def _evaluation() -> Evaluation:
    return Evaluation(
        mean_return=-50.0, std_return=0.0, success_rate=0.5, mean_steps=300.0, episodes=10,
        steps=3000,
    )  # fmt: skip


def _record(attempt: int, kind: str, seconds: float, accepted: bool = False) -> AttemptRecord:
    return AttemptRecord(
        iteration=1,
        attempt=attempt,
        probe_kind=kind,
        probe_states=torch.zeros(5, 2),
        training_sizes=[(1, 1)],
        support_vectors=[3],
        evaluation=_evaluation(),
        accepted=accepted,
        rollouts=10,
        simulation_steps=100,
        evaluation_steps=100,
        seconds=seconds,
    )


def test_time_left_is_the_iteration_budget_at_the_mean_cost():
    """L = 3 attempts and 4 restarts in reserve; π0's evaluation took 1 s, so the final
    evaluation (noisy and noise-free) is reckoned at 2 s."""
    out = io.StringIO()
    p = FitProgress(
        Config(attempts=3, restarts=4, max_iterations=5), True, 2, stream=out, bar=False
    )
    p.started(_evaluation(), 1.0)
    p.iteration_started(1, restarts_left=4, may_restart=True)
    p.attempt(_record(1, "uniform", 3.0))
    assert p.time_left() == pytest.approx(2 * 3.0 + 4 * 3.0 + 2.0)  # 2 of L left, 4 restarts
    p.attempt(_record(2, "directed", 1.0))
    # the last regular attempt at the mean of all (2 s), restarts at the uniform mean (3 s)
    assert p.time_left() == pytest.approx(1 * 2.0 + 4 * 3.0 + 2.0)
    p.attempt(_record(3, "uniform", 3.0))
    p.attempt(_record(4, "uniform", 5.0))  # the first restart
    uniform = (3.0 + 3.0 + 5.0) / 3
    assert p.time_left() == pytest.approx(3 * uniform + 2.0)
    lines = out.getvalue().splitlines()
    assert lines[0] == "DRCPI: at most 5 iterations of 3 attempts, 4 restarts in reserve"
    assert lines[1].startswith("random initial policy: success 50%")
    assert lines[2].startswith("iteration 1 attempt 1: success 50%")
    assert lines[2].endswith("; at most ~20s left if nothing more improves (estimate)")
    assert "(attempt 4 (restart 1 of 4))" in lines[-1]
    assert lines[-1].endswith(
        f"at most ~{round(3 * uniform + 2.0)}s left if nothing more improves (estimate)"
    )


def test_without_restarts_only_the_attempts_of_l_are_left():
    p = FitProgress(Config(attempts=3, restarts=4), True, 1, stream=io.StringIO(), bar=False)
    p.started(_evaluation(), 0.5)
    p.iteration_started(2, restarts_left=4, may_restart=False)  # a good policy: no restarts
    p.attempt(_record(1, "directed", 2.0))
    assert p.time_left() == pytest.approx(2 * 2.0 + 1.0)


def test_an_iteration_line_says_where_the_run_stands():
    out = io.StringIO()
    p = FitProgress(
        Config(attempts=3, restarts=4, max_iterations=5), True, 1, stream=out, bar=False
    )
    p.started(_evaluation(), 1.0)
    p.iteration_started(1, restarts_left=4, may_restart=True)
    p.attempt(_record(1, "uniform", 3.0))
    p.attempt(_record(2, "uniform", 3.0, accepted=True))
    p.iteration_ended(1, [_record(1, "uniform", 3.0), _record(2, "uniform", 3.0, True)],
                      _record(2, "uniform", 3.0, True), 4, False)  # fmt: skip
    line = out.getvalue().splitlines()[-1]
    assert line.startswith("iteration 1 of at most 5: accepted attempt 2: success 50%")
    assert "discounted return -50.0000" in line and "2 attempts" in line
    assert "restarts 0 of 4 used" in line
    # the next iteration, a good policy's (no restarts): 3 attempts at 3 s and the final 2 s
    assert line.endswith("at most ~11s left if nothing more improves (estimate))")
    assert len(out.getvalue().splitlines()) == 3  # level 1: no line per attempt


def _fit(progress):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return torchdrcpi.fit("mountain_car", seed=3, progress=progress, max_iterations=3, **SMALL)


@pytest.mark.slow  # 5-20 s
def test_levels_of_a_real_fit(capsys):
    result = _fit(1)
    out, err = capsys.readouterr()
    lines = err.splitlines()
    assert lines[0] == "DRCPI: at most 3 iterations of 3 attempts, 8 restarts in reserve"
    iteration_lines = [x for x in lines if x.startswith("iteration ")]
    assert all(" of at most 3: " in x for x in iteration_lines)
    ended = result.iterations + (result.stopped_by != "max_iterations")
    assert len(iteration_lines) == ended  # one per iteration, none per attempt
    assert out.startswith("DRCPI on mountain_car")  # the summary
    detailed = _fit(2)
    _, err2 = capsys.readouterr()
    attempt_lines = [x for x in err2.splitlines() if " attempt " in x and "(estimate)" in x]
    assert len(attempt_lines) >= detailed.attempts
    assert detailed.attempts == result.attempts  # the level changes no outcome
    _fit(0)
    assert capsys.readouterr() == ("", "")


def test_a_tqdm_bar_where_asked():
    tqdm = pytest.importorskip("tqdm")
    assert tqdm
    out = io.StringIO()
    p = FitProgress(Config(attempts=3, restarts=0), True, 1, stream=out, bar=True)
    p.started(_evaluation(), 1.0)
    p.iteration_started(1, restarts_left=0, may_restart=False)
    p.attempt(_record(1, "uniform", 3.0))
    p.finished("no improvement")
    text = out.getvalue()
    assert "iteration 1 of at most 50" in text and "1/3" in text and "(estimate)" in text


@pytest.mark.parametrize("bad", [3, -1, 0.5, "2"])
def test_a_bad_level_is_refused_before_any_work(bad):
    with pytest.raises(ValueError, match="verbosity level 0, 1 or 2"):
        torchdrcpi.fit("mountain_car", progress=bad)
