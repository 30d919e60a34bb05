"""A small playroom with salient events (lecture M6, section 2).

A tabular cousin of the playroom of Singh, Barto and Chentanez (2004). Four
objects, a light switch, a coloured block, a ball and a bell, sit at fixed
places. The agent has an eye, a hand and a marker, each resting on one object.

Actions (``A = 7``): ``EYE_TO_SWITCH, EYE_TO_BLOCK, EYE_TO_BALL, EYE_TO_BELL``
(0-3: look at an object), ``HAND_TO_EYE`` (4), ``MARKER_TO_EYE`` (5) and
``OPERATE`` (6), which acts on the object under eye and hand when both are on it:

* switch: toggles the light;
* block: toggles the music, but only when the light is on (colours are visible
  only in the light);
* ball: kicks the ball towards the marker; when the marker is on the bell, the
  bell rings;
* the toy monkey cries out when the bell rings while the music plays in the dark.

State ``s = (((eye * 4 + hand) * 4 + marker) * 2 + light) * 2 + music``, ``S = 256``.
The dynamics are deterministic: ``next_state[s, a]`` ``(S, A)``. The six
**salient events** (``EVENTS``) are changes of light and sound: light on, light
off, music on, music off, bell, monkey; ``events[s, a, e]`` ``(S, A, E)`` says
which of them a transition produces. They build on each other: music needs the
light, the bell needs the marker on it, the monkey needs music, darkness and
the bell, in that order.

Notes: the original has a grid of eye/hand positions, more objects and
stochastic object behaviour; this version keeps the prerequisite structure of
its salient events with 256 states so that the whole experiment runs in seconds.

References:
    Singh, S., Barto, A. G. and Chentanez, N. (2004). Intrinsically motivated
    reinforcement learning. *NeurIPS* 17.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ACTIONS", "EVENTS", "OBJECTS", "Playroom", "playroom"]

SWITCH, BLOCK, BALL, BELL = 0, 1, 2, 3
OBJECTS = ("switch", "block", "ball", "bell")
EYE_TO_SWITCH, EYE_TO_BLOCK, EYE_TO_BALL, EYE_TO_BELL = range(4)
HAND_TO_EYE, MARKER_TO_EYE, OPERATE = 4, 5, 6
ACTIONS = (
    "eye to switch",
    "eye to block",
    "eye to ball",
    "eye to bell",
    "hand to eye",
    "marker to eye",
    "operate",
)
LIGHT_ON, LIGHT_OFF, MUSIC_ON, MUSIC_OFF, BELL_RINGS, MONKEY = range(6)
EVENTS = ("light on", "light off", "music on", "music off", "bell", "monkey")


def _index(eye, hand, marker, light, music) -> int:
    return (((eye * 4 + hand) * 4 + marker) * 2 + light) * 2 + music


@dataclass(frozen=True, eq=False)
class Playroom:
    """The playroom's tables (see the module docstring).

    Attributes:
        start: start state (eye, hand and marker on the switch, dark and silent).
        next_state: ``(S, A)`` int successor table.
        events: ``(S, A, E)`` bool, the salient events of each transition.
        extrinsic: ``(S, A)`` extrinsic reward, 1 for making the monkey cry out.
    """

    start: int = 0
    next_state: np.ndarray = field(init=False, repr=False)
    events: np.ndarray = field(init=False, repr=False)
    extrinsic: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        S, A, E = 256, len(ACTIONS), len(EVENTS)
        nxt = np.empty((S, A), dtype=np.int64)
        ev = np.zeros((S, A, E), dtype=bool)
        for s in range(S):
            eye, hand, marker, light, music = self.decode(s)
            for a in range(A):
                e2, h2, m2, l2, mu2 = eye, hand, marker, light, music
                if a <= EYE_TO_BELL:
                    e2 = a
                elif a == HAND_TO_EYE:
                    h2 = eye
                elif a == MARKER_TO_EYE:
                    m2 = eye
                elif eye == hand:  # OPERATE on the object under eye and hand
                    if eye == SWITCH:
                        l2 = 1 - light
                        ev[s, a, LIGHT_ON if l2 else LIGHT_OFF] = True
                    elif eye == BLOCK and light:
                        mu2 = 1 - music
                        ev[s, a, MUSIC_ON if mu2 else MUSIC_OFF] = True
                    elif eye == BALL and marker == BELL:
                        ev[s, a, BELL_RINGS] = True
                        if music and not light:
                            ev[s, a, MONKEY] = True
                nxt[s, a] = _index(e2, h2, m2, l2, mu2)
        if not 0 <= int(self.start) < S:
            raise ValueError(f"start must be a state index in [0, {S}); got {self.start}")
        extrinsic = ev[:, :, MONKEY].astype(float)
        for name, arr in dict(next_state=nxt, events=ev, extrinsic=extrinsic).items():
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    n_states = 256
    n_actions = len(ACTIONS)
    n_events = len(EVENTS)

    @staticmethod
    def decode(s: int) -> tuple[int, int, int, int, int]:
        """``(eye, hand, marker, light, music)`` of state ``s``."""
        s = int(s)
        if not 0 <= s < 256:
            raise ValueError(f"state must lie in [0, 256); got {s}")
        music, s = s % 2, s // 2
        light, s = s % 2, s // 2
        marker, s = s % 4, s // 4
        hand, eye = s % 4, s // 4
        return eye, hand, marker, light, music

    @staticmethod
    def index(eye: int, hand: int, marker: int, light: int, music: int) -> int:
        """State index of a configuration."""
        for name, v, n in (
            ("eye", eye, 4),
            ("hand", hand, 4),
            ("marker", marker, 4),
            ("light", light, 2),
            ("music", music, 2),
        ):
            if not 0 <= v < n:
                raise ValueError(f"{name} must lie in [0, {n}); got {v}")
        return _index(eye, hand, marker, light, music)

    def describe(self, s: int) -> str:
        eye, hand, marker, light, music = self.decode(s)
        return (
            f"eye on {OBJECTS[eye]}, hand on {OBJECTS[hand]}, marker on {OBJECTS[marker]}, "
            f"light {'on' if light else 'off'}, music {'on' if music else 'off'}"
        )


def playroom() -> Playroom:
    """The default playroom, starting with eye, hand and marker on the switch."""
    return Playroom()
