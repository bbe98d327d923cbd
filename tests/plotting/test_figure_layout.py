"""Figures read well: panel titles overlap neither each other nor other panels, the
cart-pole's maps show the pole, and legends name what is drawn (the mountain car's goal and
start region, support vectors in the action colours they are drawn in)."""

import functools
import itertools

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import pytest

import torchdrcpi

FAST = {"K": 6, "U": 60, "M": 20, "L": 2, "evaluation_episodes": 5, "max_iterations": 3}


@functools.cache
def _fit(domain):
    return torchdrcpi.fit(domain, seed=0, progress=False, **FAST)


@pytest.fixture(params=["cartpole", "mountain_car"])
def fitted(request):
    return _fit(request.param)


def _boxes(fig):
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    panels = [ax for ax in fig.axes if ax.images]
    titles = [ax.title.get_window_extent(renderer) for ax in panels]
    frames = [ax.get_window_extent(renderer) for ax in panels]
    return panels, titles, frames


@pytest.mark.parametrize("columns", [4, 2])
def test_panel_titles_overlap_nothing(fitted, columns):
    fig = fitted.plot(columns=columns)
    panels, titles, frames = _boxes(fig)
    assert len(panels) >= 2
    for (a, ta), (b, tb) in itertools.combinations(enumerate(titles), 2):
        assert not ta.overlaps(tb), f"titles of panels {a} and {b} overlap"
    for k, t in enumerate(titles):
        for j, f in enumerate(frames):
            assert not t.overlaps(f), f"the title of panel {k} covers panel {j}"
        assert t.x0 >= 0 and t.x1 <= fig.bbox.width, f"the title of panel {k} is cut off"
    plt.close(fig)


def test_cartpole_maps_show_the_pole():
    result = torchdrcpi.fit("cartpole", seed=0, progress=False, **{**FAST, "max_iterations": 1})
    fig = result.plot()
    (ax, *_) = [a for a in fig.axes if a.images]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("theta", "theta_dot")
    assert "at x = 0.00, x_dot = 0.00" in ax.get_title()
    fig = result.plot(dims=(0, 1))  # the cart's slice, when asked for
    (ax, *_) = [a for a in fig.axes if a.images]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "x_dot")
    plt.close("all")


def test_mountain_car_legend_names_what_is_drawn():
    fitted = _fit("mountain_car")
    fig = fitted.plot()
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels[:3] == ["left", "none", "right"]
    assert "goal (x ≥ 0.5)" in labels and "start states" in labels
    any_sv = any(sum(r.support_vectors) for r in fitted.history if r.accepted)
    assert ("support vectors (in their action's colour)" in labels) == any_sv
    panel = next(a for a in fig.axes if a.images)
    # the goal band starts at x = goal; the start region is D's box: x in [-0.6, -0.4], v = 0
    assert panel.get_xlim()[1] > 0.5
    (start,) = [p for p in panel.patches if p.get_linestyle() == "--"]
    assert (start.get_x(), start.get_width(), start.get_height()) == pytest.approx((-0.6, 0.2, 0))
    plt.close(fig)
