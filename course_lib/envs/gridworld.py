"""Gridworlds as tabular MDPs, dense or sparse (lecture M1 demos, M5 constraint inference).

Layout (the same as :mod:`course_lib.envs.frozen_lake`):

* state index ``s = r * W + c`` (row-major, row 0 at the top);
* actions ``LEFT = 0, DOWN = 1, RIGHT = 2, UP = 3``;
* moving off the grid or into a wall keeps the agent in place;
* with probability ``slip`` a uniformly random action (any of the four,
  the intended one included) is executed instead of the intended one, so the
  intended move happens with probability ``1 - slip + slip / 4``;
* walls are states that are never reached: absorbing, zero reward, zero
  initial mass (they stay in the state space so that ``s = r * W + c`` holds);
* terminal cells are absorbing with zero reward (the kit's convention).

Rewards are a state map ``rewards[r, c]``, broadcast to ``R[s, a]``, with one
addition: the reward written on a *terminal* cell is paid on entering it, like
FrozenLake's goal, ``R[s, a] += sum_{s' terminal} P[s, a, s'] rewards[s']``.
Without rewarded terminal cells, ``R[s, a] = rewards[s]`` exactly.

With ``sparse=True`` the transitions are built directly as a CSR matrix of shape
``(S*A, S)`` (row ``s*A + a``) from index arrays, without a per-state loop and
without the dense ``(S, A, S)`` array, so a 100x100 grid builds in milliseconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from course_lib import arrays
from course_lib.mdp import TabularMDP

__all__ = [
    "ACTIONS",
    "DOWN",
    "LEFT",
    "RIGHT",
    "UP",
    "GridWorld",
    "make_gridworld",
    "random_feature_gridworld",
]

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
ACTIONS = ("LEFT", "DOWN", "RIGHT", "UP")
MOVES = np.array([[0, -1], [1, 0], [0, 1], [-1, 0]])  # (A, 2): (d_row, d_col) per action
ONEHOT_MAX_ENTRIES = 50_000_000  # S * A * S above this: one-hot features are refused


@dataclass(frozen=True, eq=False)
class GridWorld:
    """A gridworld MDP with its layout and features.

    Attributes:
        mdp: the MDP (dense or sparse ``P``); ``mdp.terminal`` marks terminal cells.
        shape: ``(H, W)``; ``S = H * W``.
        phi: features ``(S, A, K)`` (a read-only view broadcast over actions).
        feature_names: ``K`` labels for the features.
        walls: boolean mask ``(S,)`` of wall cells.
    """

    mdp: TabularMDP
    shape: tuple[int, int]
    phi: np.ndarray
    feature_names: tuple[str, ...]
    walls: np.ndarray

    def __post_init__(self):
        H, W = (int(n) for n in self.shape)
        S, A = self.mdp.n_states, self.mdp.n_actions
        if H * W != S:
            raise ValueError(f"shape {self.shape} has {H * W} cells but the MDP has S={S} states")
        phi = arrays.check_features(self.phi, S, A)
        if len(self.feature_names) != phi.shape[2]:
            raise ValueError(f"{len(self.feature_names)} feature_names for K={phi.shape[2]}")
        walls = np.array(self.walls, dtype=bool)
        if walls.shape != (S,):
            raise ValueError(f"walls must be a mask of shape (S,) = ({S},); got {walls.shape}")
        arrays.freeze(
            self, shape=(H, W), phi=phi, walls=walls, feature_names=tuple(self.feature_names)
        )

    def index(self, r: int, c: int) -> int:
        """State index of cell ``(r, c)``: ``r * W + c``."""
        H, W = self.shape
        if not (0 <= r < H and 0 <= c < W):
            raise ValueError(f"cell ({r}, {c}) is outside the {H}x{W} grid")
        return int(r) * W + int(c)

    def coords(self, s: int) -> tuple[int, int]:
        """Cell ``(r, c)`` of state ``s``."""
        if not 0 <= s < self.mdp.n_states:
            raise ValueError(f"state {s} is outside [0, {self.mdp.n_states})")
        r, c = divmod(int(s), self.shape[1])
        return r, c

    def tiles(self) -> np.ndarray:
        """The map as an ``(H, W)`` array of characters: ``#`` wall, ``T`` terminal,
        ``S`` start (cells with ``rho0 > 0``, when there is a single one), ``.`` free."""
        tiles = np.full(self.mdp.n_states, ".", dtype="U1")
        if np.count_nonzero(self.mdp.rho0) == 1:
            tiles[self.mdp.rho0 > 0] = "S"
        tiles[self.mdp.terminal] = "T"
        tiles[self.walls] = "#"
        return tiles.reshape(self.shape)


# --------------------------------------------------------------------------- #
# Building blocks (vectorised over all states)                                #
# --------------------------------------------------------------------------- #
def _cell_mask(cells, shape: tuple[int, int], name: str) -> np.ndarray:
    """Boolean ``(S,)`` mask of a list of ``(r, c)`` cells, each checked to lie in the grid."""
    H, W = shape
    mask = np.zeros(H * W, dtype=bool)
    for cell in cells:
        if len(cell) != 2:
            raise ValueError(f"{name} must be a list of (row, col) pairs; got {cell!r}")
        r, c = (int(v) for v in cell)
        if not (0 <= r < H and 0 <= c < W):
            raise ValueError(f"{name} contains ({r}, {c}), which is outside the {H}x{W} grid")
        mask[r * W + c] = True
    return mask


def _next_states(shape: tuple[int, int], walls: np.ndarray, absorbing: np.ndarray) -> np.ndarray:
    """Deterministic successor ``N[s, b]`` of executing action ``b`` in ``s``, shape ``(S, A)``."""
    H, W = shape
    s = np.arange(H * W)
    r, c = np.divmod(s, W)
    r2 = r[:, None] + MOVES[:, 0]  # (S, A)
    c2 = c[:, None] + MOVES[:, 1]  # (S, A)
    inside = (r2 >= 0) & (r2 < H) & (c2 >= 0) & (c2 < W)
    N = np.where(inside, r2 * W + c2, s[:, None])  # off the grid: stay
    N = np.where(walls[N], s[:, None], N)  # into a wall: stay
    N[absorbing] = s[absorbing, None]  # walls and terminal cells: absorbing
    return N


def _transition_entries(N: np.ndarray, slip: float, absorbing: np.ndarray):
    """Non-zero entries ``(rows, cols, probs)`` of ``P`` as a ``(S*A, S)`` matrix.

    ``P[s, a, s'] = sum_b w[a, b] [N[s, b] = s']`` with the slip kernel
    ``w = (1 - slip) I + slip / A``. Coinciding successors (e.g. two moves
    into the same wall) are summed here, once, so that the dense and the sparse
    builds hold bit-identical numbers. Absorbing states use ``w = I`` (all their
    successors are ``s`` anyway), so that ``P[s, a, s]`` is exactly 1 there.
    ``rows`` and ``cols`` come out sorted.
    """
    S, A = N.shape
    w = (1.0 - slip) * np.eye(A) + slip / A  # (A, A): intended a -> executed b
    rows = np.broadcast_to((np.arange(S)[:, None] * A + np.arange(A))[:, :, None], (S, A, A))
    cols = np.broadcast_to(N[:, None, :], (S, A, A))  # (S, A, A): successor of (s, a, b)
    probs = np.where(absorbing[:, None, None], np.eye(A), w)  # (S, A, A)
    keep = probs > 0
    keys = rows[keep] * S + cols[keep]  # flat index into (S*A, S)
    unique_keys, inverse = np.unique(keys, return_inverse=True)
    summed = np.bincount(inverse, weights=probs[keep])
    return unique_keys // S, unique_keys % S, summed


def _state_features(features, shape, S: int, A: int):
    """``(S, K)`` state features and their names, from ``"onehot"`` or an ``(H, W, K)`` array."""
    H, W = shape
    if isinstance(features, str):
        if features != "onehot":
            raise ValueError(f'features must be "onehot" or an (H, W, K) array; got {features!r}')
        if S * A * S > ONEHOT_MAX_ENTRIES:
            raise ValueError(
                f"one-hot features for a {H}x{W} grid would be (S, A, S) = ({S}, {A}, {S}), "
                f"{S * A * S:.3g} entries (> {ONEHOT_MAX_ENTRIES:.0e}); one-hot is for small "
                "grids: pass features as an (H, W, K) array with small K instead"
            )
        return np.eye(S), tuple(f"cell ({r}, {c})" for r in range(H) for c in range(W))
    features = np.array(features, dtype=np.float64)  # a copy: phi must not alias the input
    if features.ndim != 3 or features.shape[:2] != (H, W):
        raise ValueError(
            f"features must have shape (H, W, K) = ({H}, {W}, K); got {features.shape}"
        )
    if not np.all(np.isfinite(features)):
        raise ValueError("features contain NaN or inf")
    return features.reshape(S, -1), tuple(f"f{k}" for k in range(features.shape[2]))


def _reward_map(rewards, shape) -> np.ndarray:
    """The ``(H, W)`` reward map as float64 (zeros if ``None``), checked."""
    r_map = np.zeros(shape) if rewards is None else np.asarray(rewards, dtype=np.float64)
    if r_map.shape != tuple(shape):
        raise ValueError(f"rewards must be an (H, W) = {tuple(shape)} map; got {r_map.shape}")
    if not np.all(np.isfinite(r_map)):
        raise ValueError("rewards contain NaN or inf")
    return r_map


def _reward_table(r, terminal, absorbing, rows, cols, probs) -> np.ndarray:
    """``R[s, a] = r[s]`` (0 on absorbing cells) ``+ sum_{s' terminal} P[s, a, s'] r[s']``.

    ``P`` is given by its entries ``(rows, cols, probs)`` with ``row = s * A + a``.
    """
    S, A = r.size, len(ACTIONS)
    r_state = np.where(absorbing, 0.0, r)  # (S,)
    r_entry = np.where(terminal, r, 0.0)  # (S,): paid on entering a terminal cell ...
    paid = probs * r_entry[cols] * ~absorbing[rows // A]  # ... from outside, not while in it
    return r_state[:, None] + np.bincount(rows, paid, minlength=S * A).reshape(S, A)


def _initial_distribution(start, shape, walls: np.ndarray, terminal: np.ndarray) -> np.ndarray:
    """``rho0``: a point mass on ``start``, or uniform over the non-wall, non-terminal cells."""
    S = walls.size
    if start is None:
        free = ~walls & ~terminal
        if not free.any():
            raise ValueError("every cell is a wall or terminal: there is no cell to start in")
        return free / free.sum()
    s0 = np.flatnonzero(_cell_mask([start], shape, "start"))[0]
    for mask, what in ((walls, "a wall"), (terminal, "a terminal cell")):
        if mask[s0]:
            raise ValueError(f"start {tuple(start)} is {what}; choose a free cell")
    rho0 = np.zeros(S)
    rho0[s0] = 1.0
    return rho0


# --------------------------------------------------------------------------- #
# Public constructors                                                         #
# --------------------------------------------------------------------------- #
def make_gridworld(
    height: int,
    width: int,
    *,
    rewards=None,
    walls=(),
    terminal=(),
    slip: float = 0.0,
    start: tuple[int, int] | None = None,
    gamma: float = 0.9,
    features="onehot",
    feature_names: tuple[str, ...] | None = None,
    sparse: bool = False,
) -> GridWorld:
    """Build a gridworld MDP (see the module docstring for the dynamics).

    Args:
        height, width: grid size ``H, W``; ``S = H * W`` states, ``A = 4`` actions.
        rewards: ``(H, W)`` state-reward map (default all zero). Entries on wall
            cells are ignored; entries on terminal cells are paid on entering them.
        walls: ``(r, c)`` cells the agent cannot enter.
        terminal: ``(r, c)`` cells that are absorbing with zero reward.
        slip: probability in ``[0, 1]`` of executing a uniformly random action.
        start: ``(r, c)`` start cell; ``None`` is uniform over non-wall, non-terminal cells.
        gamma: discount.
        features: ``"onehot"`` (``phi[s, a, k] = [s == k]``, small grids only: refused
            above ``S * A * S = 5e7`` entries) or an ``(H, W, K)`` array of state features.
        feature_names: ``K`` labels (default ``"cell (r, c)"`` or ``"f{k}"``).
        sparse: build ``P`` as a CSR matrix ``(S*A, S)`` instead of a dense ``(S, A, S)`` array.

    Returns:
        A :class:`GridWorld`. Dense and sparse builds hold identical numbers.
    """
    H, W = int(height), int(width)
    if H < 1 or W < 1:
        raise ValueError(f"height and width must be >= 1; got {height} x {width}")
    S, A = H * W, len(ACTIONS)
    slip = float(slip)
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip is a probability and must lie in [0, 1]; got {slip}")
    wall = _cell_mask(walls, (H, W), "walls")
    term = _cell_mask(terminal, (H, W), "terminal")
    if (both := np.flatnonzero(wall & term)).size:
        raise ValueError(f"cell {divmod(int(both[0]), W)} is both a wall and terminal")
    r_map = _reward_map(rewards, (H, W))
    state_phi, names = _state_features(features, (H, W), S, A)
    rho0 = _initial_distribution(start, (H, W), wall, term)

    absorbing = wall | term
    N = _next_states((H, W), wall, absorbing)  # (S, A)
    rows, cols, probs = _transition_entries(N, slip, absorbing)
    if sparse:
        P = sp.csr_matrix((probs, (rows, cols)), shape=(S * A, S))
    else:
        P = np.zeros(S * A * S)
        P[rows * S + cols] = probs  # entries are unique: assignment is safe here
        P = P.reshape(S, A, S)
    R = _reward_table(r_map.ravel(), term, absorbing, rows, cols, probs)  # (S, A)
    mdp = TabularMDP(P, R, rho0, gamma, term, name=f"GridWorld {H}x{W}")
    phi = np.broadcast_to(state_phi[:, None, :], (S, A, state_phi.shape[1]))  # (S, A, K) view
    if feature_names is not None:
        names = tuple(feature_names)
    return GridWorld(mdp=mdp, shape=(H, W), phi=phi, feature_names=names, walls=wall)


def random_feature_gridworld(
    height: int,
    width: int,
    n_features: int,
    rng: np.random.Generator,
    *,
    gamma: float = 0.9,
    slip: float = 0.1,
    sparse: bool = False,
) -> tuple[GridWorld, np.ndarray]:
    """A gridworld of randomly coloured cells with a linear true reward (M1 IRL demos).

    Each cell gets one of ``K = n_features`` colours uniformly at random, encoded
    as one-hot features ``phi[s, a, k] = [colour(s) = k]``; the true reward is
    ``R = phi @ theta_true`` with ``theta_true ~ Uniform(-1, 1)^K``. No walls, no
    terminal cells, uniform start.

    Args:
        height, width: grid size.
        n_features: number of colours ``K >= 1``.
        rng: a ``numpy.random.Generator``; the same state gives the same world.
        gamma, slip, sparse: as in :func:`make_gridworld`.

    Returns:
        ``(world, theta_true)`` with ``theta_true`` of shape ``(K,)``.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(0)")
    K = int(n_features)
    if K < 1:
        raise ValueError(f"n_features must be >= 1; got {n_features}")
    colours = rng.integers(K, size=(height, width))  # (H, W)
    features = np.eye(K)[colours]  # (H, W, K)
    theta_true = rng.uniform(-1.0, 1.0, size=K)
    world = make_gridworld(
        height,
        width,
        rewards=features @ theta_true,
        slip=slip,
        gamma=gamma,
        features=features,
        feature_names=tuple(f"colour {k}" for k in range(K)),
        sparse=sparse,
    )
    return world, theta_true
