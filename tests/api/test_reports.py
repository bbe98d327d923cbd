"""What a fit reports: progress lines that lead with success, figure titles in the log's format,
concise reprs."""

from __future__ import annotations

import torch

from torchdrcpi import _plot_base, _progress
from torchdrcpi._progress import format_record
from torchdrcpi.evaluation import Evaluation
from torchdrcpi.records import AttemptRecord


def _evaluation(**kw):
    base = dict(mean_return=-50.0, std_return=0.01, success_rate=0.48, mean_steps=312.4)
    return Evaluation(**{**base, **kw}, episodes=100, steps=1000)


def _record(evaluation, accepted=True):
    return AttemptRecord(
        iteration=2,
        attempt=1,
        probe_kind="directed",
        probe_states=torch.zeros(50, 4),
        training_sizes=[(3, 4), (5, 6)],
        support_vectors=[7, 8],
        evaluation=evaluation,
        accepted=accepted,
        rollouts=300,
        simulation_steps=3000,
        evaluation_steps=1000,
        seconds=1.25,
    )


def test_progress_lines_lead_with_success_and_steps():
    line = format_record(_record(_evaluation()))
    head = (
        "iteration 2 attempt 1: success 48%, steps to goal 312, discounted return -50.0000 ACCEPTED"
    )
    assert line.startswith(head), line
    assert "balanced steps 312" in format_record(_record(_evaluation()), goal=False)
    assert "no training data" in format_record(_record(None))


def test_figure_titles_use_the_log_format():
    e = _evaluation(mean_return=2.508e-08, success_rate=1.0, mean_steps=3000.0)
    assert (
        _plot_base.perf(e, goal=False)
        == "success 100%, balanced steps 3000, discounted return 0.0000"
    )
    assert "0.0000" in format_record(_record(e), goal=False)
    assert _progress.format_return(-1e-9) == "0.0000"
    assert _progress.format_success(0.995) == "99.5%"


def test_attempt_record_repr_shows_shapes_not_tensors():
    text = repr(_record(_evaluation()))
    assert "tensor(" not in text and "probe_states=<[50, 4]>" in text
    assert "success 48%" in text and len(text) < 400
