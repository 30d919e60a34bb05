"""The fish-or-bait world of the optimal reward problem (lecture M6, sections 3 and 4).

A corridor of ``length`` cells with a bait pile in cell 0 and a pond of fish in
the last cell (Singh, Lewis and Barto 2009 use a small grid; a corridor keeps
the same decision: eat the bait now, or carry it to the fish). The agent
observes its cell, its hunger level and whether it carries bait.

* actions: ``LEFT = 0``, ``RIGHT = 1`` (walls at both ends keep it in place),
  ``EAT = 2``, ``CARRY = 3``;
* ``CARRY`` in the bait cell while empty-handed picks up one bait (anywhere
  else it does nothing);
* ``EAT``: in the fish cell *with* bait, catch and eat a fish (the bait is used
  up); otherwise, while carrying, eat the carried bait; otherwise, in the bait
  cell, eat a bait from the pile; otherwise nothing happens;
* hunger after the step: ``NOT_HUNGRY = 0`` for one step after eating a fish,
  ``MEDIUM = 1`` for one step after eating a bait, ``HUNGRY = 2`` otherwise.

The designer's **objective utility** counts what was eaten: 1 per fish and
0.04 per bait, i.e. the objective reward of a step is ``w_O[hunger(s')]`` with
``w_O = (1, 0.04, 0)`` (``OBJECTIVE_WEIGHTS``). An **internal reward**
parametrised by hunger features pays ``w[hunger(s')]`` for any weights ``w`` (3,).

State index ``s = (pos * 3 + hunger) * 2 + carrying``; ``S = 6 * length``. The
dynamics are deterministic: ``next_state[s, a]`` ``(S, A)`` int, and ``P``
``(S, A, S)`` is its one-hot form. Features ``phi[s, a, k] = [hunger(s') = k]``
``(S, A, 3)``, so ``R = phi @ w``.

References:
    Singh, S., Lewis, R. L. and Barto, A. G. (2009). Where do rewards come from?
    *Proceedings of the Annual Conference of the Cognitive Science Society*.
    Sorg, J., Singh, S. and Lewis, R. L. (2010). Internal rewards mitigate agent
    boundedness. *ICML*.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "ACTIONS",
    "CARRY",
    "EAT",
    "HUNGER_LEVELS",
    "LEFT",
    "OBJECTIVE_WEIGHTS",
    "RIGHT",
    "FishBait",
    "fish_or_bait",
]

LEFT, RIGHT, EAT, CARRY = 0, 1, 2, 3
ACTIONS = ("LEFT", "RIGHT", "EAT", "CARRY")
NOT_HUNGRY, MEDIUM, HUNGRY = 0, 1, 2
HUNGER_LEVELS = ("not hungry", "medium hungry", "hungry")
OBJECTIVE_WEIGHTS = np.array([1.0, 0.04, 0.0])  # utility of a fish, of a bait, of nothing


@dataclass(frozen=True, eq=False)
class FishBait:
    """The fish-or-bait world (see the module docstring for the rules).

    Attributes:
        length: number of corridor cells (>= 2); bait in cell 0, fish in cell ``length - 1``.
        start: start state index (default: the middle cell, hungry, empty-handed).
        next_state: ``(S, A)`` int, the deterministic successor of each state-action.
        pos, hunger, carrying: ``(S,)`` int decodings of the state index.
        P: ``(S, A, S)`` one-hot transitions; phi: ``(S, A, 3)`` hunger features of ``s'``.
    """

    length: int = 5
    start: int | None = None
    next_state: np.ndarray = field(init=False, repr=False)
    pos: np.ndarray = field(init=False, repr=False)
    hunger: np.ndarray = field(init=False, repr=False)
    carrying: np.ndarray = field(init=False, repr=False)
    P: np.ndarray = field(init=False, repr=False)
    phi: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        L = int(self.length)
        if L < 2:
            raise ValueError(
                f"length must be >= 2 (a bait cell and a fish cell); got {self.length}"
            )
        S, A = 6 * L, len(ACTIONS)
        idx = np.arange(S)
        carrying, rest = idx % 2, idx // 2
        hunger, pos = rest % 3, rest // 3
        nxt = np.empty((S, A), dtype=np.int64)
        for s in range(S):
            p, c = int(pos[s]), int(carrying[s])
            nxt[s, LEFT] = self.index(max(p - 1, 0), HUNGRY, c)
            nxt[s, RIGHT] = self.index(min(p + 1, L - 1), HUNGRY, c)
            if p == L - 1 and c:
                nxt[s, EAT] = self.index(p, NOT_HUNGRY, 0)  # catch and eat a fish
            elif c:
                nxt[s, EAT] = self.index(p, MEDIUM, 0)  # eat the carried bait
            elif p == 0:
                nxt[s, EAT] = self.index(p, MEDIUM, 0)  # eat a bait from the pile
            else:
                nxt[s, EAT] = self.index(p, HUNGRY, 0)
            nxt[s, CARRY] = self.index(p, HUNGRY, 1 if (p == 0 or c) else 0)
        P = np.zeros((S, A, S))
        P[idx[:, None], np.arange(A)[None, :], nxt] = 1.0
        phi = np.eye(3)[hunger[nxt]]  # (S, A, 3): hunger level of the next state
        start = self.index(L // 2, HUNGRY, 0) if self.start is None else int(self.start)
        if not 0 <= start < S:
            raise ValueError(f"start must be a state index in [0, {S}); got {self.start}")
        for name, arr in dict(
            next_state=nxt, pos=pos, hunger=hunger, carrying=carrying, P=P, phi=phi
        ).items():
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "length", L)
        object.__setattr__(self, "start", start)

    @property
    def n_states(self) -> int:
        return 6 * self.length

    @property
    def n_actions(self) -> int:
        return len(ACTIONS)

    def index(self, pos: int, hunger: int, carrying: int) -> int:
        """State index of ``(pos, hunger, carrying)``."""
        if not (0 <= pos < self.length and 0 <= hunger < 3 and carrying in (0, 1)):
            raise ValueError(
                f"no state (pos={pos}, hunger={hunger}, carrying={carrying}) in a "
                f"corridor of length {self.length}"
            )
        return (int(pos) * 3 + int(hunger)) * 2 + int(carrying)

    def describe(self, s: int) -> str:
        """``"cell 2, hungry, carrying bait"``."""
        s = int(s)
        held = "carrying bait" if self.carrying[s] else "empty-handed"
        return f"cell {self.pos[s]}, {HUNGER_LEVELS[self.hunger[s]]}, {held}"

    def reward(self, w) -> np.ndarray:
        """Internal reward ``R[s, a] = w[hunger(s')]`` ``(S, A)`` for hunger weights ``w`` (3,)."""
        w = np.asarray(w, dtype=np.float64)
        if w.shape != (3,):
            raise ValueError(f"w must hold one weight per hunger level, shape (3,); got {w.shape}")
        return self.phi @ w

    def features(self, kind: str = "hunger") -> np.ndarray:
        """Reward features ``(S, A, K)`` of the next state.

        ``"hunger"``: the 3 hunger levels. ``"hunger+carry"``: the hunger levels and
        one indicator per ``(cell, carrying)`` pair of the next state (``3 + 2 * length``),
        the richer reward space of the PGRD demo.
        """
        if kind == "hunger":
            return self.phi
        if kind == "hunger+carry":
            where = np.eye(2 * self.length)[
                self.pos[self.next_state] * 2 + self.carrying[self.next_state]
            ]  # (S, A, 2L)
            return np.concatenate([self.phi, where], axis=2)
        raise ValueError(f"kind must be 'hunger' or 'hunger+carry'; got {kind!r}")


def fish_or_bait(length: int = 5) -> FishBait:
    """The default world: a corridor of ``length`` cells, start in the middle."""
    return FishBait(length=length)
