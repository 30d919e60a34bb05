"""Plot helpers for the lectures: value / reward heatmaps, policy arrows, learning curves.

Every helper takes ``ax=None`` (a new figure is made if ``None``) and returns the
``Axes`` it drew on; none of them calls ``show``, ``savefig`` or ``matplotlib.use``.
Grids are drawn like the maps are printed: row 0 at the top, state
``s = r * W + c`` (row-major), actions ``LEFT, DOWN, RIGHT, UP`` (gymnasium's
FrozenLake order, also :mod:`course_lib.envs.gridworld`'s).
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import ListedColormap

__all__ = [
    "plot_frozen_lake",
    "plot_grid_values",
    "plot_learning_curve",
    "plot_policy",
    "plot_reward_comparison",
]

ARROWS = np.array([[-1.0, 0.0], [0.0, 1.0], [1.0, 0.0], [0.0, -1.0]])  # (A, 2): (dx, d_row)
TILE_COLOURS = {"S": "#9ecae1", "F": "#deebf7", "H": "#08306b", "G": "#fdae6b"}


def _axes(ax):
    """``ax``, or the Axes of a new figure."""
    if ax is None:
        _, ax = plt.subplots(figsize=(4.5, 4), layout="constrained")
    return ax


def _as_grid(values, shape, name: str) -> np.ndarray:
    """``values`` ``(S,)`` (or already ``(H, W)``) as a float64 ``(H, W)`` array."""
    H, W = (int(n) for n in shape)
    values = np.asarray(values, dtype=np.float64)
    if values.size != H * W or values.ndim not in (1, 2):
        raise ValueError(
            f"{name} must have shape (S,) = ({H * W},) for the {H}x{W} grid; got {values.shape}"
        )
    return values.reshape(H, W)


def _mask(mask, shape, name: str) -> np.ndarray:
    """A boolean ``(S,)`` or ``(H, W)`` mask as ``(H, W)``; ``None`` is all False."""
    if mask is None:
        return np.zeros(shape, dtype=bool)
    return _as_grid(mask, shape, name).astype(bool)


def _grid_frame(ax, shape) -> None:
    """Cell-centred integer ticks, thin cell borders, row 0 at the top, square cells."""
    H, W = shape
    ax.set_xlim(-0.5, W - 0.5)
    ax.set_ylim(H - 0.5, -0.5)
    ax.set_aspect("equal")
    step_c, step_r = max(1, W // 10), max(1, H // 10)
    ax.set_xticks(np.arange(0, W, step_c))
    ax.set_yticks(np.arange(0, H, step_r))
    if max(H, W) <= 30:
        ax.set_xticks(np.arange(-0.5, W), minor=True)
        ax.set_yticks(np.arange(-0.5, H), minor=True)
        ax.grid(which="minor", color="white", linewidth=0.5, alpha=0.6)
    ax.tick_params(which="minor", length=0)
    ax.set_xlabel("column")
    ax.set_ylabel("row")


def _annotate(ax, grid, wall, norm, fmt: str, *, corner: bool, cmap) -> None:
    """Write each non-wall value in its cell, white on dark colours, black on light ones.

    "Light" is judged by the luminance of the cell's colour, so it also works for
    diverging colour maps whose middle is pale.
    """
    dx, ha, va, size = (-0.45, "left", "top", 6.5) if corner else (0.0, "center", "center", 8)
    for (r, c), v in np.ndenumerate(grid):
        if wall[r, c]:
            continue
        red, green, blue, _ = cmap(norm(v)) if np.isfinite(norm(v)) else (1, 1, 1, 1)
        light = 0.299 * red + 0.587 * green + 0.114 * blue >= 0.5
        colour = "black" if light else "white"
        ax.text(c + dx, r + dx, format(v, fmt), ha=ha, va=va, fontsize=size, color=colour)


def plot_grid_values(
    values,
    shape,
    ax=None,
    *,
    title: str | None = None,
    cmap: str = "viridis",
    annotate: bool | str = False,
    colorbar: bool = True,
    walls=None,
    fmt: str = ".2f",
    vmin: float | None = None,
    vmax: float | None = None,
):
    """Heatmap of a state quantity (values ``V``, a state reward, visitation counts).

    Args:
        values: ``(S,)`` array, drawn on the ``(H, W)`` grid, row 0 at the top.
        shape: ``(H, W)``.
        ax: Axes to draw on (``None``: a new figure).
        title: Axes title.
        cmap: matplotlib colormap name.
        annotate: write each value in its cell (with ``fmt``): ``True`` centred,
            ``"corner"`` small in the top-left corner, out of the way of
            :func:`plot_policy` arrows drawn on top.
        colorbar: add a colorbar.
        walls: optional boolean mask ``(S,)``; wall cells are drawn dark grey and
            left out of the colour range.
        fmt: format of the annotations.
        vmin, vmax: colour range (default: range of the non-wall values).

    Returns:
        The Axes (its single image is ``ax.images[0]``).
    """
    ax = _axes(ax)
    grid = _as_grid(values, shape, "values")
    wall = _mask(walls, grid.shape, "walls")
    data = np.ma.masked_array(grid, mask=wall)
    colours = plt.get_cmap(cmap).with_extremes(bad="0.25")
    im = ax.imshow(data, cmap=colours, vmin=vmin, vmax=vmax, interpolation="nearest")
    _grid_frame(ax, grid.shape)
    if annotate:
        _annotate(ax, grid, wall, im.norm, fmt, corner=annotate == "corner", cmap=im.cmap)
    if colorbar:
        ax.figure.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    if title is not None:
        ax.set_title(title)
    return ax


def plot_policy(
    pi,
    shape,
    ax=None,
    *,
    color: str = "white",
    edgecolor: str | None = "black",
    min_prob: float = 0.05,
    walls=None,
    terminal=None,
):
    """Policy arrows: from each cell, one arrow per action with length ``0.45 * pi[s, a]`` cells.

    Draws on top of whatever ``ax`` holds (e.g. a :func:`plot_grid_values` heatmap).

    Args:
        pi: policy ``(S, A)`` with ``A = 4`` in the order LEFT, DOWN, RIGHT, UP.
        shape: ``(H, W)``.
        ax: Axes to draw on (``None``: a new figure).
        color: arrow colour.
        edgecolor: outline colour (keeps white arrows visible on light cells); ``None``: none.
        min_prob: actions with ``pi[s, a] < min_prob`` get no arrow.
        walls, terminal: optional boolean masks ``(S,)``; no arrows there.

    Returns:
        The Axes; the arrows are a single ``Quiver`` in ``ax.collections``.
    """
    ax = _axes(ax)
    H, W = (int(n) for n in shape)
    pi = np.asarray(pi, dtype=np.float64)
    if pi.shape != (H * W, len(ARROWS)):
        raise ValueError(
            f"pi must have shape (S, A) = ({H * W}, {len(ARROWS)}) for the {H}x{W} grid; "
            f"got {pi.shape}"
        )
    skip = (_mask(walls, (H, W), "walls") | _mask(terminal, (H, W), "terminal")).ravel()
    s, a = np.nonzero((pi >= min_prob) & ~skip[:, None])  # one arrow per kept (s, a)
    r, c = np.divmod(s, W)
    length = 0.45 * pi[s, a]
    ax.quiver(
        c,
        r,
        ARROWS[a, 0] * length,
        ARROWS[a, 1] * length,
        color=color,
        edgecolor=edgecolor,
        linewidth=0.6 if edgecolor is not None else 0.0,
        angles="xy",
        scale_units="xy",
        scale=1,
        width=0.006,
        headwidth=4,
        headlength=4,
        headaxislength=3.5,
        pivot="tail",
    )
    _grid_frame(ax, (H, W))
    return ax


def plot_reward_comparison(true_R, learned_R, shape, axes=None, *, cmap="viridis", walls=None):
    """True and learned state rewards side by side, each min-max normalised to ``[0, 1]``.

    IRL recovers a reward only up to positive scaling and a constant shift (and,
    more generally, potential-based shaping), so the two maps are compared after
    normalising each to its own range; the learned panel's title reports their
    correlation over the non-wall cells.

    Args:
        true_R, learned_R: state rewards ``(S,)``.
        shape: ``(H, W)``.
        axes: two Axes (``None``: a new 1x2 figure).
        cmap: colormap.
        walls: optional boolean mask ``(S,)``.

    Returns:
        ``(ax_true, ax_learned)``.
    """
    if axes is None:
        _, axes = plt.subplots(1, 2, figsize=(8.5, 3.8), layout="constrained")
    ax_true, ax_learned = axes
    wall = _mask(walls, shape, "walls").ravel()
    grids = []
    for name, R in (("true_R", true_R), ("learned_R", learned_R)):
        R = _as_grid(R, shape, name).ravel()
        lo, hi = R[~wall].min(), R[~wall].max()
        grids.append((R - lo) / (hi - lo) if hi > lo else np.zeros_like(R))
    a, b = grids[0][~wall], grids[1][~wall]
    corr_text = f"corr {np.corrcoef(a, b)[0, 1]:.2f}" if a.std() > 0 and b.std() > 0 else "constant"
    titles = ("true reward (normalised)", f"learned reward (normalised), {corr_text}")
    for ax, grid, title in zip((ax_true, ax_learned), grids, titles, strict=True):
        plot_grid_values(
            grid,
            shape,
            ax,
            title=title,
            cmap=cmap,
            walls=walls,
            vmin=0,
            vmax=1,
            colorbar=ax is ax_learned,
        )
    return ax_true, ax_learned


def plot_learning_curve(
    y,
    ax=None,
    *,
    xlabel: str = "iteration",
    ylabel: str | None = None,
    logy: bool = False,
    band=None,
):
    """Line plot of one or several training curves, optionally with a shaded band.

    Args:
        y: a 1-D array, or a dict ``{label: 1-D array}`` (one line each, with a legend).
        ax: Axes to draw on (``None``: a new figure).
        xlabel, ylabel: axis labels.
        logy: logarithmic y axis (e.g. for a gradient norm or a residual).
        band: spread over seeds, ``(low, high)`` arrays for a single curve, or a dict
            ``{label: (low, high)}`` matching ``y``'s labels.

    Returns:
        The Axes; one ``Line2D`` per curve, one ``PolyCollection`` per band.
    """
    ax = _axes(ax)
    curves = dict(y) if isinstance(y, dict) else {None: y}
    if band is not None and not isinstance(band, dict):
        band = {next(iter(curves)): band}
    for label, values in curves.items():
        values = np.asarray(values, dtype=np.float64)
        if values.ndim != 1:
            raise ValueError(f"curve {label!r} must be 1-D; got shape {values.shape}")
        x = np.arange(values.size)
        (line,) = ax.plot(x, values, label=label)
        if band is not None and label in band:
            low, high = (np.asarray(b, dtype=np.float64) for b in band[label])
            if low.shape != values.shape or high.shape != values.shape:
                raise ValueError(
                    f"band for {label!r} must be two arrays of shape {values.shape}; got "
                    f"{low.shape} and {high.shape}"
                )
            ax.fill_between(x, low, high, color=line.get_color(), alpha=0.25, linewidth=0)
    if logy:
        ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    if ylabel is not None:
        ax.set_ylabel(ylabel)
    if isinstance(y, dict):
        ax.legend()
    ax.grid(alpha=0.3)
    return ax


def plot_frozen_lake(desc, ax=None):
    """The FrozenLake map: start ``S``, frozen ``F``, hole ``H`` and goal ``G`` tiles.

    Tiles are coloured by type; ``S``, ``H`` and ``G`` are also lettered.

    Args:
        desc: the map as a list of strings (gymnasium's ``desc``, bytes are fine) or an
            ``(H, W)`` array of characters.
        ax: Axes to draw on (``None``: a new figure).

    Returns:
        The Axes (one image, one text per non-``F`` cell).
    """
    ax = _axes(ax)
    chars = np.array(
        [[ch.decode() if isinstance(ch, bytes) else str(ch) for ch in row] for row in desc]
    )
    letters = list(TILE_COLOURS)
    unknown = set(np.unique(chars)) - set(letters)
    if chars.ndim != 2 or unknown:
        raise ValueError(f"desc must be a rectangular map over 'SFHG'; got unknown tiles {unknown}")
    codes = np.vectorize(letters.index)(chars)  # (H, W) ints
    ax.imshow(
        codes,
        cmap=ListedColormap(list(TILE_COLOURS.values())),
        vmin=-0.5,
        vmax=len(letters) - 0.5,
        interpolation="nearest",
    )
    for (r, c), ch in np.ndenumerate(chars):
        if ch != "F":  # plain ice stays unlettered, so policy arrows drawn on top stay visible
            colour = "white" if ch == "H" else "black"
            ax.text(
                c, r, ch, ha="center", va="center", fontsize=12, fontweight="bold", color=colour
            )
    _grid_frame(ax, chars.shape)
    return ax
