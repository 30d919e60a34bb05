"""FrozenLake as a tabular MDP, converted from gymnasium's own table (lecture M1, demo).

Gymnasium's ``FrozenLakeEnv`` stores its dynamics as a dict
``env.unwrapped.P[s][a] = [(prob, next_state, reward, terminated), ...]``.
:func:`frozen_lake_mdp` turns that table into the kit's arrays
(:mod:`course_lib.arrays`): ``P[s, a, s']`` ``(S, A, S)``, ``R[s, a]`` and
``rho0[s]``, all float64.

Layout (gymnasium's, kept as is):

* state index ``s = row * ncol + col`` (row-major, row 0 is the top row of the map);
* actions ``LEFT = 0, DOWN = 1, RIGHT = 2, UP = 3``;
* tiles ``S`` start, ``F`` frozen, ``H`` hole, ``G`` goal; holes and the goal end the episode.

Two details of the gymnasium table matter for the conversion:

1. **Duplicates at walls.** On a slippery lake each action lists three moves
   (intended and the two perpendicular ones); a move into the border keeps the
   agent in place, so the same next state can be listed two or three times
   (state 0, action LEFT: ``[(1/3, 0), (1/3, 0), (1/3, 4)]``). The entries must be
   *accumulated*, ``P[s, a, s'] += prob``; assigning would give ``P[0, 0, 0] = 1/3``
   and a row that sums to 2/3.
2. **Terminal states.** Gymnasium 1.x lists ``(1.0, s, 0, True)`` for every action
   in a hole or at the goal: absorbing, zero reward. That is already the kit's
   convention; we enforce it anyway (overwrite those rows) so that the arrays
   never depend on this implementation detail. The goal reward is paid on
   *entering* ``G``: ``R[s, a] = sum prob * reward`` over the listed moves.

References:
    Farama Foundation, Gymnasium ``gymnasium/envs/toy_text/frozen_lake.py``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium
import numpy as np

from course_lib import arrays
from course_lib.mdp import TabularMDP

__all__ = ["ACTIONS", "DOWN", "LEFT", "RIGHT", "UP", "FrozenLake", "frozen_lake", "frozen_lake_mdp"]

LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3
ACTIONS = ("LEFT", "DOWN", "RIGHT", "UP")
TERMINAL_TILES = "HG"


def _make_env(map_name, is_slippery, desc, success_rate, reward_schedule):
    """The unwrapped gymnasium env; optional parameters are only passed when given."""
    if desc is None and map_name is None:
        raise ValueError(
            "map_name=None with desc=None would make gymnasium draw an unseeded random map; "
            "pass desc=generate_random_map(size, seed=...) instead (from "
            "gymnasium.envs.toy_text.frozen_lake)"
        )
    extra = {}
    if success_rate is not None:
        extra["success_rate"] = float(success_rate)
    if reward_schedule is not None:
        extra["reward_schedule"] = tuple(reward_schedule)
    if desc is not None:
        extra["desc"] = [str(row) if isinstance(row, str) else "".join(row) for row in desc]
    env = gymnasium.make("FrozenLake-v1", map_name=map_name, is_slippery=is_slippery, **extra)
    return env.unwrapped


def _desc_chars(env) -> np.ndarray:
    """Gymnasium's byte map ``(H, W)`` as an array of one-character strings."""
    return np.asarray(env.desc).astype("U1")


def _convert(env) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(P, R, rho0)`` from an unwrapped ``FrozenLakeEnv`` (see :func:`frozen_lake_mdp`)."""
    S, A = int(env.observation_space.n), int(env.action_space.n)
    P = np.zeros((S, A, S))
    R = np.zeros((S, A))
    for s in range(S):
        for a in range(A):
            for prob, s_next, reward, _terminated in env.P[s][a]:
                P[s, a, s_next] += prob  # accumulate: walls repeat the same s'
                R[s, a] += prob * reward
    ends = np.flatnonzero(np.isin(_desc_chars(env).ravel(), list(TERMINAL_TILES)))
    P[ends] = 0.0
    P[ends, :, ends] = 1.0  # the index arrays pair up: P[s, :, s] = 1 for each terminal s
    R[ends] = 0.0
    rho0 = np.asarray(env.initial_state_distrib, dtype=np.float64).copy()
    return arrays.as_transitions(P), R, arrays.check_distribution(rho0, S)


def frozen_lake_mdp(
    map_name: str | None = "4x4",
    is_slippery: bool = True,
    *,
    desc: list[str] | None = None,
    success_rate: float | None = None,
    reward_schedule: tuple[float, float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Convert gymnasium's ``FrozenLake-v1`` transition table to ``(P, R, rho0)`` (M1, ex. 1).

    Args:
        map_name: ``"4x4"`` or ``"8x8"`` (ignored when ``desc`` is given).
        is_slippery: if True, each move goes in the intended direction with
            probability ``success_rate`` (gymnasium's default 1/3) and in each
            perpendicular direction with half the rest.
        desc: optional custom map, a list of equal-length strings over ``"SFHG"``.
        success_rate: passed to gymnasium if given (slippery lakes only).
        reward_schedule: passed to gymnasium if given: rewards for reaching
            ``(G, H, F)``, gymnasium's default ``(1, 0, 0)``.

    Returns:
        ``P`` ``(S, A, S)``, ``R`` ``(S, A)`` and ``rho0`` ``(S,)``, float64, with
        ``S = nrow * ncol`` (row-major) and ``A = 4`` (LEFT, DOWN, RIGHT, UP).
        ``R[s, a]`` is the expected immediate reward, ``sum prob * reward`` over the
        moves listed for ``(s, a)``. Holes and the goal are absorbing with zero
        reward.

    Notes:
        Listed moves with the same next state are accumulated (see the module
        docstring); the terminal rows are overwritten with ``P[s, a, s] = 1``,
        ``R[s, a] = 0``, which is what gymnasium 1.x lists anyway.
    """
    env = _make_env(map_name, is_slippery, desc, success_rate, reward_schedule)
    return _convert(env)


@dataclass(frozen=True, eq=False)
class FrozenLake:
    """FrozenLake as a :class:`~course_lib.mdp.TabularMDP` plus its map and IRL features.

    Attributes:
        mdp: the MDP; ``mdp.terminal`` marks holes and the goal.
        desc: the map, an ``(H, W)`` array of one-character strings ``"S", "F", "H", "G"``.
        phi: features ``(S, A, K)``; by default one-hot of the state (``K = S``).
        feature_names: ``K`` labels, e.g. ``"(0, 1) F"`` for one-hot features.
        shape: ``(H, W)``, derived from ``desc``.
    """

    mdp: TabularMDP
    desc: np.ndarray
    phi: np.ndarray
    feature_names: tuple[str, ...]
    shape: tuple[int, int] = field(init=False)

    def __post_init__(self):
        desc = np.array(self.desc, dtype="U1")
        if desc.ndim != 2 or desc.size != self.mdp.n_states:
            raise ValueError(
                f"desc must be an (H, W) map with H * W = S = {self.mdp.n_states} cells; "
                f"got shape {desc.shape}"
            )
        phi = arrays.check_features(self.phi, self.mdp.n_states, self.mdp.n_actions)
        if len(self.feature_names) != phi.shape[2]:
            raise ValueError(f"{len(self.feature_names)} feature_names for K={phi.shape[2]}")
        arrays.freeze(self, desc=desc, phi=phi, feature_names=tuple(self.feature_names))
        object.__setattr__(self, "shape", desc.shape)

    def index(self, r: int, c: int) -> int:
        """State index of cell ``(r, c)``: ``r * W + c``."""
        return int(r) * self.shape[1] + int(c)

    def coords(self, s: int) -> tuple[int, int]:
        """Cell ``(r, c)`` of state ``s``."""
        r, c = divmod(int(s), self.shape[1])
        return r, c


def frozen_lake(
    map_name: str | None = "4x4",
    is_slippery: bool = True,
    gamma: float = 0.95,
    *,
    desc: list[str] | None = None,
    features: str | np.ndarray = "onehot",
    success_rate: float | None = None,
    reward_schedule: tuple[float, float, float] | None = None,
) -> FrozenLake:
    """FrozenLake bundled for the lectures: MDP (with terminal mask), map and features.

    Args:
        map_name, is_slippery, desc, success_rate, reward_schedule: as in
            :func:`frozen_lake_mdp`.
        gamma: discount of the returned MDP.
        features: ``"onehot"`` (``phi[s, a, k] = [s == k]``) or an ``(H, W, K)``
            array of state features, broadcast over actions.

    Returns:
        A :class:`FrozenLake`.
    """
    env = _make_env(map_name, is_slippery, desc, success_rate, reward_schedule)
    P, R, rho0 = _convert(env)
    chars = _desc_chars(env)
    H, W = chars.shape
    S, A = H * W, P.shape[1]
    if isinstance(features, str):
        if features != "onehot":
            raise ValueError(f'features must be "onehot" or an (H, W, K) array; got {features!r}')
        state_phi = np.eye(S)
        names = tuple(f"({r}, {c}) {chars[r, c]}" for r in range(H) for c in range(W))
    else:
        features = np.array(features, dtype=np.float64)  # a copy: phi must not alias input
        if features.ndim != 3 or features.shape[:2] != (H, W):
            raise ValueError(
                f"features must have shape (H, W, K) = ({H}, {W}, K); got {features.shape}"
            )
        state_phi = features.reshape(S, -1)
        names = tuple(f"f{k}" for k in range(state_phi.shape[1]))
    phi = np.broadcast_to(state_phi[:, None, :], (S, A, state_phi.shape[1]))  # (S, A, K) view
    terminal = np.isin(chars.ravel(), list(TERMINAL_TILES))
    name = "FrozenLake " + (f"{H}x{W} custom" if desc is not None else str(map_name))
    name += " slippery" if is_slippery else ""
    mdp = TabularMDP(P, R, rho0, gamma, terminal, name=name)
    return FrozenLake(mdp=mdp, desc=chars, phi=phi, feature_names=names)
