"""Tests of course_lib.plotting: what each helper draws, on the Agg backend."""

from __future__ import annotations

import io
import os

os.environ.setdefault("MPLBACKEND", "Agg")  # never open a window

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.quiver import Quiver

from course_lib import plotting

SHAPE = (3, 4)  # H, W


@pytest.fixture(autouse=True)
def _no_show_no_save_and_close(monkeypatch):
    """Helpers must never show or save a figure; every figure is closed afterwards."""

    def forbidden(*args, **kwargs):
        raise AssertionError("a plot helper called show() or savefig()")

    monkeypatch.setattr(plt, "show", forbidden)
    monkeypatch.setattr(Figure, "savefig", forbidden)
    yield
    plt.close("all")


def _quiver(ax) -> Quiver:
    (q,) = [c for c in ax.collections if isinstance(c, Quiver)]
    return q


def test_grid_values_image_layout_and_colorbar():
    """The image is values reshaped row-major with row 0 at the top, plus a colorbar."""
    values = np.arange(12.0)
    ax = plotting.plot_grid_values(values, SHAPE, title="V")
    assert len(ax.images) == 1
    np.testing.assert_array_equal(ax.images[0].get_array(), values.reshape(SHAPE))
    assert ax.yaxis_inverted() and ax.get_ylim() == (2.5, -0.5)  # row 0 at the top
    assert ax.get_title() == "V"
    assert len(ax.figure.axes) == 2, "expected the heatmap and its colorbar"
    assert len(ax.texts) == 0


def test_grid_values_on_a_given_axes_with_walls_and_annotations():
    """Drawn on the caller's Axes; walls are masked out and not annotated; fmt is used."""
    fig, ax = plt.subplots()
    walls = np.zeros(12, bool)
    walls[[5, 6]] = True
    out = plotting.plot_grid_values(
        np.linspace(0, 1, 12), SHAPE, ax, annotate=True, walls=walls, colorbar=False, fmt=".1f"
    )
    assert out is ax and len(fig.axes) == 1
    image = ax.images[0].get_array()
    np.testing.assert_array_equal(np.ma.getmaskarray(image).ravel(), walls)
    assert len(ax.texts) == 10
    assert ax.texts[0].get_text() == "0.0" and ax.texts[-1].get_text() == "1.0"
    assert ax.texts[0].get_position() == (0, 0) and ax.texts[-1].get_position() == (3, 2)


def test_grid_values_corner_annotations_leave_the_centre_free():
    """annotate="corner" puts the numbers in the top-left corner of each cell."""
    ax = plotting.plot_grid_values(np.zeros(12), SHAPE, annotate="corner")
    x, y = ax.texts[5].get_position()  # cell (1, 1)
    assert x < 1 - 0.3 and y < 1 - 0.3


def test_grid_values_rejects_wrong_size():
    """A values vector of the wrong length is refused with the expected shape in the message."""
    with pytest.raises(ValueError, match=r"\(S,\) = \(12,\) for the 3x4 grid"):
        plotting.plot_grid_values(np.zeros(10), SHAPE)


def test_policy_arrow_count_direction_and_length():
    """One arrow per (s, a) with pi >= min_prob; length 0.45 * pi; DOWN points down the rows."""
    pi = np.zeros((12, 4))
    pi[:, 2] = 1.0  # RIGHT everywhere ...
    pi[0] = [0.5, 0.5, 0.0, 0.0]  # ... except state 0: half LEFT, half DOWN
    pi[1] = [0.02, 0.0, 0.98, 0.0]  # a tiny LEFT below min_prob
    terminal = np.zeros(12, bool)
    terminal[11] = True
    ax = plotting.plot_policy(pi, SHAPE, terminal=terminal)
    q = _quiver(ax)
    assert q.N == 1 + 1 + 1 + 9  # two arrows in state 0, none in the terminal state 11
    U, V = np.asarray(q.U), np.asarray(q.V)
    np.testing.assert_allclose(U[:2], [-0.225, 0.0])  # state 0: LEFT, DOWN (halves)
    np.testing.assert_allclose(V[:2], [0.0, 0.225])  # DOWN = +1 row in data coordinates
    np.testing.assert_allclose(U[2], 0.45 * 0.98)
    assert ax.yaxis_inverted()
    np.testing.assert_array_equal(q.get_offsets()[0], [0, 0])
    np.testing.assert_array_equal(q.get_offsets()[-1], [2, 2])  # state 10 = (2, 2): x=c, y=r


def test_policy_over_a_heatmap_and_shape_check():
    """Arrows go on the same Axes as a heatmap; a wrongly shaped pi is refused."""
    ax = plotting.plot_grid_values(np.zeros(12), SHAPE)
    out = plotting.plot_policy(np.full((12, 4), 0.25), SHAPE, ax, color="red")
    assert out is ax and len(ax.images) == 1 and _quiver(ax).N == 48
    with pytest.raises(ValueError, match=r"\(S, A\) = \(12, 4\)"):
        plotting.plot_policy(np.full((4, 12), 0.25), SHAPE)


def test_reward_comparison_normalises_each_map():
    """Scaling and shifting the learned reward changes nothing: both maps span [0, 1]."""
    rng = np.random.default_rng(0)
    true_R = rng.normal(size=12)
    ax_true, ax_learned = plotting.plot_reward_comparison(true_R, 3.0 * true_R - 7.0, SHAPE)
    a, b = ax_true.images[0].get_array(), ax_learned.images[0].get_array()
    np.testing.assert_allclose(a, b)
    assert a.min() == 0.0 and a.max() == 1.0
    assert "normalised" in ax_true.get_title() and "corr 1.00" in ax_learned.get_title()
    _, flipped = plotting.plot_reward_comparison(true_R, -true_R, SHAPE)
    assert "corr -1.00" in flipped.get_title()


def test_reward_comparison_constant_map_and_given_axes():
    """A constant learned reward is drawn as zeros (no division by zero) on the caller's axes."""
    fig, axes = plt.subplots(1, 2)
    out = plotting.plot_reward_comparison(np.arange(12.0), np.ones(12), SHAPE, axes)
    assert out[0] is axes[0] and out[1] is axes[1]
    np.testing.assert_array_equal(out[1].images[0].get_array(), 0.0)
    assert "constant" in out[1].get_title()


def test_learning_curve_dict_band_and_log_scale():
    """A dict gives one labelled line each and a legend; a band adds one shaded region."""
    y = {"MaxEnt": np.linspace(1, 0.1, 20), "Max-Margin": np.linspace(2, 0.5, 20)}
    band = {"MaxEnt": (y["MaxEnt"] * 0.8, y["MaxEnt"] * 1.2)}
    ax = plotting.plot_learning_curve(y, band=band, logy=True, ylabel="EVD")
    assert [line.get_label() for line in ax.lines] == ["MaxEnt", "Max-Margin"]
    np.testing.assert_array_equal(ax.lines[1].get_ydata(), y["Max-Margin"])
    assert sum(isinstance(c, PolyCollection) for c in ax.collections) == 1
    assert ax.get_yscale() == "log" and ax.get_xlabel() == "iteration"
    assert ax.get_ylabel() == "EVD" and ax.get_legend() is not None


def test_learning_curve_single_array_with_band():
    """A bare array gives one line, no legend; a (low, high) band must match its length."""
    y = np.arange(5.0)
    ax = plotting.plot_learning_curve(y, band=(y - 1, y + 1), xlabel="step")
    assert len(ax.lines) == 1 and ax.get_legend() is None and ax.get_xlabel() == "step"
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), np.arange(5))
    assert ax.get_yscale() == "linear"
    with pytest.raises(ValueError, match="band"):
        plotting.plot_learning_curve(y, band=(y[:3], y[:3]))


def test_frozen_lake_tiles_and_letters():
    """One image whose tile codes follow the map; S, H and G cells are lettered."""
    desc = ["SFFF", "FHFH", "FFFH", "HFFG"]
    ax = plotting.plot_frozen_lake(desc)
    codes = ax.images[0].get_array()
    chars = np.array([list(row) for row in desc])
    for letter in "SFHG":
        assert len(np.unique(codes[chars == letter])) == 1, f"{letter} tiles differ in colour"
    assert len(np.unique(codes)) == 4
    texts = sorted(t.get_text() for t in ax.texts)
    assert texts == ["G", "H", "H", "H", "H", "S"]
    ax_bytes = plotting.plot_frozen_lake(np.asarray(desc, dtype="c"))  # gymnasium's byte map
    np.testing.assert_array_equal(ax_bytes.images[0].get_array(), codes)
    with pytest.raises(ValueError, match="SFHG"):
        plotting.plot_frozen_lake(["SX", "FG"])


def test_every_helper_renders(monkeypatch):
    """Drawing each figure to PNG works (catches errors that only appear at draw time)."""
    monkeypatch.undo()  # allow savefig to a memory buffer here
    ax = plotting.plot_grid_values(np.arange(12.0), SHAPE, annotate=True)
    plotting.plot_policy(np.full((12, 4), 0.25), SHAPE, ax)
    figures = [
        ax.figure,
        plotting.plot_reward_comparison(np.arange(12.0), np.ones(12), SHAPE)[0].figure,
        plotting.plot_learning_curve({"a": [1, 2, 3]}, band={"a": ([0, 1, 2], [2, 3, 4])}).figure,
        plotting.plot_frozen_lake(["SF", "HG"]).figure,
    ]
    for fig in figures:
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png")
        assert buffer.getvalue()[:4] == b"\x89PNG"
    plt.close("all")


def test_annotation_colour_follows_cell_luminance():
    """Pale middle cells of a diverging map get black text."""
    ax = plotting.plot_grid_values(
        np.array([-1.0, 0.0, 1.0]), (1, 3), cmap="RdYlGn", annotate=True, colorbar=False
    )
    colours = [t.get_color() for t in ax.texts]
    assert colours[1] == "black"  # the pale yellow middle
    plt.close(ax.figure)
