"""The reader as annotator: an active-learning labelling session on a small gridworld (M3,
section 1).

The reader is shown two trajectories of a coloured gridworld as pictures,
clicks the one they prefer (or "tie"), and an active learner
(:mod:`course_lib.active_reward`) updates its posterior over the reader's
reward weights and picks the next query by expected information gain
(M3-1.3). After every answer the reader sees their reward estimate (the
posterior mean direction ``w_hat``, M3-1.2) as a heat map and the greedy
policy it induces (value iteration on ``R = phi @ w_hat``).

The session is an immutable value: :func:`answer` returns a *new*
:class:`LabellingSession`, so the widget's callbacks are plain functions
of their arguments and can be tested by calling them
(:func:`labelling_widget` returns them). All randomness comes from the
session's seed and the number of answers so far.

World: a ``5 x 5`` grid whose cells have one of four colours (one-hot state
features, :func:`course_lib.envs.gridworld.random_feature_gridworld`); a
trajectory's features ``Phi(tau)`` count the steps spent on each colour.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from course_lib import active_reward, mdp, plotting
from course_lib.envs import gridworld

__all__ = [
    "CHOICES",
    "COLOURS",
    "LabellingSession",
    "answer",
    "draw_estimate",
    "draw_query",
    "estimate",
    "labelling_widget",
    "start_session",
]

CHOICES = {"A": 1.0, "B": 0.0, "tie": 0.5}
COLOURS = ("sand", "grass", "water", "rock")
_CMAP = ("#e9d8a6", "#94d2bd", "#0a9396", "#6c757d")


@dataclass(frozen=True, eq=False)
class LabellingSession:
    """State of one labelling session (immutable; :func:`answer` returns a new one).

    Attributes:
        world: the gridworld. states: ``(N, T)`` trajectory pool. Phi: ``(N, d)`` feature counts.
        pairs: ``(n, 2)`` candidate queries into the pool; psi: ``(n, d)`` their feature
            differences.
        posterior: the current :class:`course_lib.active_reward.SpherePosterior`.
        asked: indices of the answered queries; answers: their labels (1 A, 0 B, 0.5 tie).
        query: index of the query on screen. seed: the session's seed. beta: BT rationality.
    """

    world: gridworld.GridWorld
    states: np.ndarray
    Phi: np.ndarray
    pairs: np.ndarray
    psi: np.ndarray
    posterior: active_reward.SpherePosterior
    asked: tuple[int, ...]
    answers: tuple[float, ...]
    query: int
    seed: int
    beta: float


def _rollouts(world, n: int, T: int, rng) -> np.ndarray:
    """``n`` trajectories of ``T`` steps: uniform random walks from uniformly random start cells."""
    M = world.mdp
    S, A = M.n_states, M.n_actions
    pi = np.full((S, A), 1.0 / A)
    rho0 = np.full(S, 1.0 / S)
    states, _ = mdp.sample_trajectories(M.P, pi, rho0, n, T, rng)
    return states


def start_session(
    seed: int = 0,
    *,
    n_trajectories: int = 40,
    length: int = 8,
    n_candidates: int = 120,
    n_samples: int = 1000,
    beta: float = 1.0,
) -> LabellingSession:
    """A fresh session: world, trajectory pool, candidate queries, prior particles, first query."""
    rng = np.random.default_rng(seed)
    world, _ = gridworld.random_feature_gridworld(5, 5, len(COLOURS), rng, gamma=0.9, slip=0.0)
    states = _rollouts(world, n_trajectories, length, rng)
    colour = world.phi[:, 0, :]  # (S, d) one-hot colours
    Phi = colour[states].sum(axis=1)  # (N, d) steps on each colour
    pairs, psi = active_reward.queries_from_features(Phi, n_candidates, rng)
    keep = np.abs(psi).sum(axis=1) > 0  # a query whose trajectories look the same teaches nothing
    pairs, psi = pairs[keep], psi[keep]
    W = active_reward.sphere_samples(n_samples, len(COLOURS), rng)
    post = active_reward.SpherePosterior(W, np.full(n_samples, 1.0 / n_samples))
    first = active_reward.select_query(post, psi, "information_gain", beta=beta)
    return LabellingSession(
        world, states, Phi, pairs, psi, post, (), (), first, int(seed), float(beta)
    )


def answer(session: LabellingSession, choice: str) -> LabellingSession:
    """The session after the reader answers the query on screen with ``choice`` in
    :data:`CHOICES`."""
    if choice not in CHOICES:
        raise ValueError(f"choice must be one of {sorted(CHOICES)}; got {choice!r}")
    asked = (*session.asked, session.query)
    answers = (*session.answers, CHOICES[choice])
    rng = np.random.default_rng([session.seed, len(answers)])
    post = active_reward.update(
        session.posterior, session.psi[list(asked)], np.array(answers), rng, beta=session.beta
    )
    remaining = session.psi.shape[0] - len(asked)
    query = (
        active_reward.select_query(
            post, session.psi, "information_gain", beta=session.beta, exclude=asked
        )
        if remaining > 0
        else -1
    )
    return replace(session, posterior=post, asked=asked, answers=answers, query=query)


def estimate(session: LabellingSession) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(w_hat (d,), R (S,), pi (S, A))``: the reader's estimated weights, reward map and its
    policy."""
    w_hat = session.posterior.mean_direction
    R = session.world.phi[:, 0, :] @ w_hat
    M = session.world.mdp
    _, pi = mdp.value_iteration(M.P, R, M.gamma)
    return w_hat, R, pi


def _draw_world(session, ax) -> None:
    from matplotlib.colors import ListedColormap

    H, W = session.world.shape
    colour = session.world.phi[:, 0, :].argmax(axis=1).reshape(H, W)
    ax.imshow(colour, cmap=ListedColormap(_CMAP), vmin=-0.5, vmax=len(_CMAP) - 0.5)
    ax.set_xticks([])
    ax.set_yticks([])


def draw_query(session: LabellingSession, axes) -> None:
    """Draw the two trajectories of the current query on ``axes`` (two Axes), as paths on the
    grid."""
    if session.query < 0:
        for ax in axes:
            ax.set_axis_off()
        axes[0].set_title("no queries left")
        return
    H, W = session.world.shape
    for ax, idx, name, col in zip(
        axes, session.pairs[session.query], "AB", ("#d62828", "#3a0ca3"), strict=False
    ):
        _draw_world(session, ax)
        r, c = np.divmod(session.states[idx], W)
        jitter = 0.08 * np.sin(np.arange(r.size))  # revisits stay visible
        ax.plot(c + jitter, r + jitter, "-o", color=col, lw=2.5, ms=5)
        ax.plot(c[0], r[0], "s", color=col, ms=12, mfc="white", mew=2.5)
        ax.plot(c[-1], r[-1], "*", color=col, ms=16)
        counts = ", ".join(f"{k} {int(v)}" for k, v in zip(COLOURS, session.Phi[idx], strict=True))
        ax.set_title(f"trajectory {name}\n({counts})", fontsize=9)


def draw_estimate(session: LabellingSession, axes) -> None:
    """Draw the reader's reward estimate and its greedy policy (left) and the weights (right)."""
    w_hat, R, pi = estimate(session)
    shape = session.world.shape
    plotting.plot_grid_values(
        R,
        shape,
        axes[0],
        cmap="RdYlGn",
        colorbar=False,
        title=f"your reward estimate after {len(session.answers)} answers",
    )
    plotting.plot_policy(pi, shape, axes[0], color="black", edgecolor=None)
    axes[1].bar(COLOURS, w_hat, color=_CMAP, edgecolor="black")
    axes[1].axhline(0, color="black", lw=0.8)
    axes[1].set(ylim=(-1, 1), title=f"w_hat (posterior ESS {session.posterior.ess:.0f})")


@dataclass
class LabellingWidget:
    """The widget and its callbacks. ``session`` is the latest state; ``click(choice)`` answers."""

    widget: object
    click: object
    reset: object
    session: LabellingSession


def labelling_widget(seed: int = 0, **session_kwargs) -> LabellingWidget:
    """Build the ipywidgets labelling widget; its callbacks are closures over one holder.

    ``result.click("A" | "B" | "tie")`` does what the buttons do (the tests and the
    notebook call it directly); ``result.reset()`` starts again with the same seed.
    """
    import ipywidgets as widgets
    import matplotlib.pyplot as plt

    out = widgets.Output()
    status = widgets.HTML()
    holder = LabellingWidget(None, None, None, start_session(seed, **session_kwargs))

    def render():
        s = holder.session
        with out:
            out.clear_output(wait=True)
            fig, axes = plt.subplots(1, 4, figsize=(13, 3.4), layout="constrained")
            draw_query(s, axes[:2])
            draw_estimate(s, axes[2:])
            plt.show()
        status.value = (
            f"<b>{len(s.answers)}</b> answers so far. Which trajectory do you prefer? "
            "The learner picked this pair because it expects to learn most from it."
        )

    def click(choice: str) -> LabellingSession:
        if holder.session.query >= 0:
            holder.session = answer(holder.session, choice)
        render()
        return holder.session

    def reset() -> LabellingSession:
        holder.session = start_session(seed, **session_kwargs)
        render()
        return holder.session

    buttons = []
    for label, choice in (("I prefer A", "A"), ("I prefer B", "B"), ("Tie", "tie")):
        b = widgets.Button(description=label)
        b.on_click(lambda _b, c=choice: click(c))
        buttons.append(b)
    again = widgets.Button(description="Start again")
    again.on_click(lambda _b: reset())
    holder.widget = widgets.VBox([status, widgets.HBox([*buttons, again]), out])
    holder.click, holder.reset = click, reset
    render()
    return holder
