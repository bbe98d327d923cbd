"""Several independent runs in one fit (``Config.best_of``): run 0 is the seed's own run, the
kept run is the best on the shared selection episodes, and the others' work is counted."""

import os

import pytest
import torch

import torchdrcpi
from torchdrcpi.acceptance import score
from torchdrcpi.config import Config

SMALL = dict(
    K=4,
    U=30,
    L=2,
    evaluation_episodes=10,
    evaluation_steps=100,
    max_iterations=2,
    batch_attempts=False,
)


def _fit(seed, runs, **kw):
    records = []
    result = torchdrcpi.fit(
        "pendulum", seed=seed, progress=records.append, best_of=runs, **SMALL, **kw
    )
    return result, records


def _split(records):
    """The progress records of consecutive runs: each run starts at iteration 1, attempt 1."""
    starts = [i for i, r in enumerate(records) if (r.iteration, r.attempt) == (1, 1)]
    return [records[a:b] for a, b in zip(starts, [*starts[1:], len(records)], strict=True)]


def _same_records(a, b):
    assert [(r.iteration, r.attempt, r.accepted, r.simulation_steps) for r in a] == [
        (r.iteration, r.attempt, r.accepted, r.simulation_steps) for r in b
    ]
    for x, y in zip(a, b, strict=True):
        assert x.evaluation == y.evaluation
        assert torch.equal(x.probe_states, y.probe_states)


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("seed", [0, 3])
def test_runs_are_independent_the_first_is_the_seeds_own_and_the_best_is_kept(seed):
    one, one_records = _fit(seed, 1)
    three, records = _fit(seed, 3)
    runs = _split(records)
    assert len(runs) == 3
    _same_records(runs[0], one_records)  # run 0 is exactly the fit with runs=1
    assert runs[1][0].evaluation != runs[0][0].evaluation  # another π0, other streams
    # the kept run: the best score on the shared episodes (the first of equals)
    scores = [score(e, three.config.acceptance, False) for e in three.run_selection]
    assert len(scores) == 3 and three.kept_run == scores.index(max(scores))
    _same_records(three.history, runs[three.kept_run])
    # every run's final policy was scored on the same initial states
    assert len({e.episodes for e in three.run_selection}) == 1
    # the work of the other runs is counted, beside the kept run's own
    others = [r for i, run in enumerate(runs) if i != three.kept_run for r in run]
    assert three.other_runs.attempts == len(others)
    assert three.other_runs.simulation_steps == sum(r.simulation_steps for r in others)
    assert three.other_runs.rollouts == sum(r.rollouts for r in others)
    assert three.other_runs.evaluation_steps > sum(r.evaluation_steps for r in others)
    assert three.simulation_steps == sum(r.simulation_steps for r in runs[three.kept_run])
    # reproducible from the seed
    again, _ = _fit(seed, 3)
    assert again.kept_run == three.kept_run and again.run_selection == three.run_selection
    assert again.evaluation == three.evaluation
    # one run: nothing to choose, nothing else spent
    assert one.kept_run == 0 and one.run_selection == () and one.other_runs.attempts == 0
    assert "kept run" in three.summary() and "kept run" not in one.summary()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_fit_of_several_runs_saves_and_loads_its_choice(tmp_path):
    result, _ = _fit(1, 2)
    path = os.path.join(tmp_path, "r.pt")
    result.save(path)
    back = torchdrcpi.load_result(path)
    assert back.kept_run == result.kept_run and back.run_selection == result.run_selection
    assert back.other_runs == result.other_runs and back.config.best_of == 2


def test_bad_runs_are_refused_before_any_work():
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="best_of must be an integer >= 1"):
            Config(best_of=bad)
    with pytest.raises(ValueError, match="best_of must be an integer >= 1"):
        torchdrcpi.fit("pendulum", best_of=0, progress=False)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_result_file_whose_choice_does_not_fit_its_config_is_refused(tmp_path):
    from tests.result_files import tampered as tampered_file

    result, _ = _fit(1, 2)
    path = os.path.join(tmp_path, "r.pt")
    result.save(path)

    def tampered(change):
        return tampered_file(path, os.path.join(tmp_path, "bad.pt"), change)

    def kept_out_of_range(meta):
        meta["runs"]["kept"] = 2

    def more_runs_in_config(meta):
        meta["config"]["best_of"] = 3

    for change in (kept_out_of_range, more_runs_in_config):
        with pytest.raises(ValueError, match=r"runs keeps run .* but config.best_of is"):
            torchdrcpi.load_result(tampered(change))

    def written_before_best_of(meta):  # an older file: no "runs" entry, one run
        del meta["runs"]
        meta["config"].pop("best_of")

    older = torchdrcpi.load_result(tampered(written_before_best_of))
    assert older.kept_run == 0 and older.run_selection == () and older.config.best_of == 1
