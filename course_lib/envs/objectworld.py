"""ObjectWorld: a gridworld whose true reward is a non-linear function of its features (lecture M2).

The benchmark of Levine et al. (2011) and Wulfmeier et al. (2015) for IRL with
non-linear rewards:

* an ``N x N`` grid, state ``s = r * N + c`` (row-major, row 0 at the top, as in
  :mod:`course_lib.envs.gridworld`);
* ``A = 5`` actions ``LEFT = 0, DOWN = 1, RIGHT = 2, UP = 3, STAY = 4`` (the four
  moves come first and in gridworld order, so ``pi[:, :4]`` can be drawn with
  :func:`course_lib.plotting.plot_policy`); moving off the grid keeps the agent
  in place; with probability ``slip`` (0.3 in the papers) a uniformly random
  action (any of the five) is executed instead of the intended one;
* ``n_objects`` objects on distinct random cells, each with an **inner** and an
  **outer** colour drawn from ``C = n_colours`` colours;
* **continuous features** (``K = 2C``): the Euclidean distance from the cell to
  the nearest object of each outer colour (columns ``0..C-1``) and each inner
  colour (columns ``C..2C-1``);
* **discrete features** (``K = 2CN``): the binary indicators "the nearest object
  of outer (inner) colour ``c`` is within distance ``d``", ``d = 1..N``
  (column ``c * N + d - 1`` for outer colours, ``C * N + c * N + d - 1`` for inner);
* the **true reward** (eq. M2-1.1): ``+1`` in cells within distance 3 of outer
  colour 0 *and* within distance 2 of outer colour 1; ``-1`` in cells within
  distance 3 of outer colour 0 only; ``0`` elsewhere. It depends on the
  features through an AND of two thresholds, which no linear function of the
  continuous features can express.

No terminal states; ``rho0`` is uniform over all cells; ``R[s, a] = r(s)`` is the
state reward broadcast over the actions.

Importing this module registers ``"course_lib/ObjectWorld-v0"`` with gymnasium
(a :class:`course_lib.envs.gym_envs.TabularEnv` of the world; ``size``,
``n_objects``, ``n_colours``, ``seed`` and the other keywords of
:func:`make_objectworld` are its arguments).

References:
    Levine, S., Popovic, Z. and Koltun, V. (2011). Nonlinear inverse
    reinforcement learning with Gaussian processes. *NeurIPS*, section 6.
    Wulfmeier, M., Ondruska, P. and Posner, I. (2015). Maximum entropy deep
    inverse reinforcement learning. arXiv:1507.04888, section 4.

Notes:
    Deviation from the papers: to keep every seeded world informative, the
    first ``n_colours`` objects get the outer colours ``0, ..., C-1`` (so that
    colours 0 and 1, which define the reward, are always present); the other
    objects get uniformly random outer colours. Inner colours are uniform.
    A colour with no object has distance ``inf`` replaced by ``2N`` (farther
    than any cell), so all features are finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium
import numpy as np
import scipy.sparse as sp

from course_lib import arrays
from course_lib.envs.gridworld import _transition_entries
from course_lib.envs.gym_envs import TabularEnv
from course_lib.mdp import TabularMDP

__all__ = [
    "ACTIONS",
    "ENV_ID",
    "STAY",
    "ObjectWorld",
    "ObjectWorldEnv",
    "make_objectworld",
    "objectworld_features",
    "objectworld_reward",
]

LEFT, DOWN, RIGHT, UP, STAY = 0, 1, 2, 3, 4
ACTIONS = ("LEFT", "DOWN", "RIGHT", "UP", "STAY")
MOVES = np.array([[0, -1], [1, 0], [0, 1], [-1, 0], [0, 0]])  # (A, 2): (d_row, d_col)
ENV_ID = "course_lib/ObjectWorld-v0"


@dataclass(frozen=True, eq=False)
class ObjectWorld:
    """An ObjectWorld MDP with its objects and both feature sets.

    Attributes:
        mdp: the MDP (dense ``(S, A, S)`` or sparse ``(S*A, S)`` ``P``, ``A = 5``).
        shape: ``(N, N)``; ``S = N * N``.
        objects: int array ``(M, 4)``, one row ``(row, col, inner, outer)`` per object.
        n_colours: ``C``.
        reward: the true state reward ``(S,)`` of eq. (M2-1.1) (``mdp.R`` broadcasts it).
        continuous: continuous state features ``(S, 2C)`` (distances).
        discrete: binary state features ``(S, 2CN)`` (distance thresholds).
        feature_type: ``"continuous"`` or ``"discrete"``, the set returned by
            :attr:`features` and :attr:`phi`.
    """

    mdp: TabularMDP
    shape: tuple[int, int]
    objects: np.ndarray
    n_colours: int
    reward: np.ndarray
    continuous: np.ndarray
    discrete: np.ndarray
    feature_type: str = "continuous"

    def __post_init__(self):
        if self.feature_type not in ("continuous", "discrete"):
            raise ValueError(
                f'feature_type must be "continuous" or "discrete"; got {self.feature_type!r}'
            )
        S = self.mdp.n_states
        for name, arr, ndim in (
            ("reward", self.reward, 1),
            ("continuous", self.continuous, 2),
            ("discrete", self.discrete, 2),
            ("objects", self.objects, 2),
        ):
            arr = np.array(arr)
            if arr.ndim != ndim or (name != "objects" and arr.shape[0] != S):
                raise ValueError(f"{name} must have {ndim} axes and S={S} rows; got {arr.shape}")
            arrays.freeze(self, **{name: arr})

    # Short-cuts to the MDP's arrays (the array convention of course_lib.arrays).
    @property
    def P(self):
        """Transitions, dense ``(S, A, S)`` or sparse ``(S*A, S)``."""
        return self.mdp.P

    @property
    def R(self) -> np.ndarray:
        """True reward ``R[s, a] = reward[s]``, ``(S, A)``."""
        return self.mdp.R

    @property
    def rho0(self) -> np.ndarray:
        """Uniform initial distribution ``(S,)``."""
        return self.mdp.rho0

    @property
    def features(self) -> np.ndarray:
        """State features ``(S, K)`` of :attr:`feature_type`."""
        return self.continuous if self.feature_type == "continuous" else self.discrete

    @property
    def phi(self) -> np.ndarray:
        """The same features broadcast over actions, ``(S, A, K)`` (a read-only view)."""
        f = self.features
        return np.broadcast_to(f[:, None, :], (f.shape[0], self.mdp.n_actions, f.shape[1]))

    def with_features(self, feature_type: str) -> ObjectWorld:
        """The same world with the other feature set selected."""
        return ObjectWorld(
            self.mdp,
            self.shape,
            self.objects,
            self.n_colours,
            self.reward,
            self.continuous,
            self.discrete,
            feature_type,
        )


# --------------------------------------------------------------------------- #
# Features and reward (vectorised over cells and objects)                     #
# --------------------------------------------------------------------------- #
def _check_objects(objects, shape, n_colours: int) -> np.ndarray:
    objects = np.asarray(objects)
    if objects.ndim != 2 or objects.shape[1] != 4 or not np.issubdtype(objects.dtype, np.integer):
        raise ValueError(
            f"objects must be an int array (M, 4) of rows (row, col, inner, outer); got "
            f"{objects.dtype} {objects.shape}"
        )
    H, W = shape
    if objects.size and not (
        (0 <= objects[:, 0]).all()
        and (objects[:, 0] < H).all()
        and (0 <= objects[:, 1]).all()
        and (objects[:, 1] < W).all()
    ):
        raise ValueError(f"objects contain a cell outside the {H}x{W} grid")
    if objects.size and not ((0 <= objects[:, 2:]).all() and (objects[:, 2:] < n_colours).all()):
        raise ValueError(f"object colours must lie in [0, {n_colours})")
    return objects.astype(np.int64)


def _nearest_distances(shape, objects: np.ndarray, n_colours: int) -> np.ndarray:
    """``dist[s, j]``: distance to the nearest object of outer (j < C) / inner (j >= C) colour."""
    H, W = shape
    r, c = np.divmod(np.arange(H * W), W)
    d = np.hypot(r[:, None] - objects[:, 0], c[:, None] - objects[:, 1])  # (S, M)
    out = np.full((H * W, 2 * n_colours), 2.0 * max(H, W))  # "no such object": farther than all
    for j, (column, colour) in enumerate(
        [(3, k) for k in range(n_colours)] + [(2, k) for k in range(n_colours)]
    ):
        has = objects[:, column] == colour
        if has.any():
            out[:, j] = d[:, has].min(axis=1)
    return out


def objectworld_features(shape, objects, n_colours: int, kind: str = "continuous") -> np.ndarray:
    """ObjectWorld state features (Levine et al. 2011, section 6), shape ``(S, K)``.

    Args:
        shape: grid shape ``(H, W)``.
        objects: int array ``(M, 4)`` of rows ``(row, col, inner, outer)``.
        n_colours: ``C``.
        kind: ``"continuous"``: ``K = 2C`` Euclidean distances to the nearest object
            of each outer colour, then of each inner colour; ``"discrete"``:
            ``K = 2C * max(H, W)`` indicators ``distance <= d`` for ``d = 1, ..., max(H, W)``
            (outer colours first, ``d`` fastest).

    Returns:
        float64 array ``(S, K)``.
    """
    shape = tuple(int(n) for n in shape)
    objects = _check_objects(objects, shape, n_colours)
    dist = _nearest_distances(shape, objects, n_colours)  # (S, 2C)
    if kind == "continuous":
        return dist
    if kind == "discrete":
        d = np.arange(1, max(shape) + 1)  # (N,)
        return (dist[:, :, None] <= d).reshape(dist.shape[0], -1).astype(np.float64)  # (S, 2C*N)
    raise ValueError(f'kind must be "continuous" or "discrete"; got {kind!r}')


def objectworld_reward(shape, objects, n_colours: int) -> np.ndarray:
    """The true ObjectWorld reward (eq. M2-1.1), a state reward ``(S,)``.

    ``+1`` within distance 3 of outer colour 0 and within distance 2 of outer
    colour 1; ``-1`` within distance 3 of outer colour 0 but not within 2 of
    outer colour 1; ``0`` elsewhere (Levine et al. 2011; Wulfmeier et al. 2015).
    """
    shape = tuple(int(n) for n in shape)
    objects = _check_objects(objects, shape, n_colours)
    if n_colours < 2:
        raise ValueError(f"the ObjectWorld reward needs n_colours >= 2; got {n_colours}")
    dist = _nearest_distances(shape, objects, n_colours)
    near0, near1 = dist[:, 0] <= 3.0, dist[:, 1] <= 2.0
    return np.where(near0 & near1, 1.0, np.where(near0, -1.0, 0.0))


# --------------------------------------------------------------------------- #
# Constructor                                                                 #
# --------------------------------------------------------------------------- #
def _random_objects(size: int, n_objects: int, n_colours: int, rng) -> np.ndarray:
    cells = rng.choice(size * size, size=n_objects, replace=False)
    rows, cols = np.divmod(cells, size)
    inner = rng.integers(n_colours, size=n_objects)
    outer = rng.integers(n_colours, size=n_objects)
    outer[: min(n_colours, n_objects)] = np.arange(min(n_colours, n_objects))  # every colour once
    return np.stack([rows, cols, inner, outer], axis=1).astype(np.int64)


def make_objectworld(
    size: int,
    n_objects: int,
    n_colours: int,
    rng: np.random.Generator,
    *,
    slip: float = 0.3,
    gamma: float = 0.9,
    feature_type: str = "continuous",
    sparse: bool = False,
) -> ObjectWorld:
    """Build a seeded ObjectWorld (see the module docstring; eq. M2-1.1 for the reward).

    Args:
        size: grid side ``N``; ``S = N^2`` states, ``A = 5`` actions.
        n_objects: number of objects ``M`` (``n_colours <= M <= N^2``).
        n_colours: number of colours ``C >= 2``.
        rng: a ``numpy.random.Generator``; the same state gives the same world.
        slip: probability in ``[0, 1]`` of executing a uniformly random action.
        gamma: discount stored in the MDP.
        feature_type: ``"continuous"`` or ``"discrete"`` (both are computed).
        sparse: build ``P`` as a CSR matrix ``(S*A, S)`` (use it for ``N >= 32``).

    Returns:
        An :class:`ObjectWorld`. Dense and sparse builds hold identical numbers.
    """
    if not isinstance(rng, np.random.Generator):
        raise TypeError("rng must be a numpy.random.Generator, e.g. np.random.default_rng(0)")
    N, M, C = int(size), int(n_objects), int(n_colours)
    if N < 2:
        raise ValueError(f"size must be >= 2; got {size}")
    if C < 2:
        raise ValueError(f"n_colours must be >= 2 (the reward uses outer colours 0 and 1); got {C}")
    if not C <= M <= N * N:
        raise ValueError(f"n_objects must lie in [n_colours, size^2] = [{C}, {N * N}]; got {M}")
    slip = float(slip)
    if not 0.0 <= slip <= 1.0:
        raise ValueError(f"slip is a probability and must lie in [0, 1]; got {slip}")
    objects = _random_objects(N, M, C, rng)

    S, A = N * N, len(ACTIONS)
    r, c = np.divmod(np.arange(S), N)
    r2 = np.clip(r[:, None] + MOVES[:, 0], 0, N - 1)  # (S, A): off the grid -> stay
    c2 = np.clip(c[:, None] + MOVES[:, 1], 0, N - 1)
    successor = r2 * N + c2  # (S, A)
    rows, cols, probs = _transition_entries(successor, slip, np.zeros(S, bool))
    if sparse:
        P = sp.csr_matrix((probs, (rows, cols)), shape=(S * A, S))
    else:
        P = np.zeros(S * A * S)
        P[rows * S + cols] = probs  # entries are unique after _transition_entries
        P = P.reshape(S, A, S)
    reward = objectworld_reward((N, N), objects, C)
    mdp = TabularMDP(P, reward, np.full(S, 1.0 / S), gamma, name=f"ObjectWorld {N}x{N}")
    return ObjectWorld(
        mdp=mdp,
        shape=(N, N),
        objects=objects,
        n_colours=C,
        reward=reward,
        continuous=objectworld_features((N, N), objects, C, "continuous"),
        discrete=objectworld_features((N, N), objects, C, "discrete"),
        feature_type=feature_type,
    )


# --------------------------------------------------------------------------- #
# gymnasium                                                                   #
# --------------------------------------------------------------------------- #
class ObjectWorldEnv(TabularEnv):
    """The registered ``"course_lib/ObjectWorld-v0"``: a :class:`TabularEnv` of an ObjectWorld.

    Args:
        size, n_objects, n_colours: as in :func:`make_objectworld` (default 10, 15, 2).
        seed: seed of the world's layout (``numpy.random.default_rng(seed)``);
            the episode randomness is seeded separately by ``reset(seed=...)``.
        render_mode: ``None`` or ``"ansi"``.
        **kwargs: ``slip``, ``gamma``, ``feature_type``, ``sparse``.

    The :class:`ObjectWorld` is kept as ``self.world``.
    """

    def __init__(
        self,
        size: int = 10,
        n_objects: int = 15,
        n_colours: int = 2,
        *,
        seed: int = 0,
        render_mode=None,
        **kwargs,
    ):
        self.world = make_objectworld(
            size, n_objects, n_colours, np.random.default_rng(seed), **kwargs
        )
        tiles = np.full(self.world.shape, ".")
        for row, col, _inner, outer in self.world.objects:
            tiles[row, col] = str(outer % 10)
        super().__init__(
            self.world.mdp, shape=self.world.shape, tiles=tiles, render_mode=render_mode
        )


def _register() -> None:
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="course_lib.envs.objectworld:ObjectWorldEnv",
            max_episode_steps=100,
        )


_register()
