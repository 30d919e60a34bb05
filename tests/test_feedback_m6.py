"""M6 feedback names the student's actual mistake (blind test D's cases).

Each case is one planted mistake of the blind evaluation: the reference solution with one
exact string replaced. The master's test cells of its exercise run in process, with the
grader's mistake table, and the printed feedback must name what the student did (and must
not name a cause the student did not have).
"""

from __future__ import annotations

import pytest
from _feedback_master import quiet as _quiet
from _feedback_master import run_master as _run_master

from autograder.paths import REPO_ROOT

A = "m6_reward_design"


@pytest.fixture(scope="module")
def master(tmp_path_factory):
    """Run the master once: per exercise the namespace before its first test cell, its test
    cells, the reference source of each solution cell, and the folder it ran in."""
    return _run_master(A, tmp_path_factory.mktemp(A))


def _feedback(master, exercise: str, pairs, monkeypatch) -> tuple[str, str]:
    """The visible and the hidden cell's output for the reference with ``pairs`` replaced."""
    snapshots, tests, solutions, folder = master
    monkeypatch.chdir(folder)
    src = solutions[f"{exercise}__solution"]
    for old, new in pairs:
        assert src.count(old) == 1, old
        src = src.replace(old, new)
    table = REPO_ROOT / "solutions" / A / "fingerprints.json"
    monkeypatch.setenv("COURSE_KIT_FINGERPRINTS", str(table))
    ns = dict(snapshots[exercise])
    _quiet(src, ns, f"{exercise}__solution")
    texts = {gid.rsplit("__", 1)[1]: _quiet(code, ns, gid) for gid, code in tests[exercise]}
    return texts["visible"], texts["hidden"]


#: blind test D's planted mistakes: exercise, the replaced strings
VARIANTS = {
    "cons_shaped_no_gamma": (
        "in_consistent_reward_set",
        [("Q = R + gamma * P @ V", "Q = R + P @ V")],
    ),
    "pgrd_unstable_softmax": (
        "pgrd_gradient",
        [("mu = np.exp(Z - Z.max(axis=1, keepdims=True))", "mu = np.exp(Z)")],
    ),
    "ori_count_fish": (
        "optimal_internal_reward",
        [("w_objective[agent(w, s)].sum()", "(agent(w, s) == 0).sum()")],
    ),
    "pgrd_plain_mean_baseline": (
        "pgrd_gradient",
        [('mean = np.einsum("sa,sak->sk", mu, dQ)', "mean = dQ.mean(axis=1)")],
    ),
    "ell_missing_factor2": (
        "ellipsoid_repeated_irl",
        [("A - 2 / (d + 1) * np.outer(b, b)", "A - 1 / (d + 1) * np.outer(b, b)")],
    ),
    "ell_ignore_centre": (
        "ellipsoid_repeated_irl",
        [("x = X[np.argmax(X @ (R_t + c))]", "x = X[np.argmax(X @ R_t)]")],
    ),
    # the known mistake the dropped gamma was confused with: still diagnosed as itself
    "cons_state_reward_only": (
        "in_consistent_reward_set",
        [
            (
                "    R = np.asarray(R, dtype=float)\n    if R.ndim == 1:",
                "    R = np.asarray(R, dtype=float)\n    if R.ndim == 2:\n"
                "        R = R.mean(axis=1)\n    if R.ndim == 1:",
            )
        ],
    ),
}

#: per variant: texts the visible and the hidden cell must print, and texts neither may print
EXPECTED = {
    # blind round E: one flipped True/False answer named no mistake; round G: the visible cell
    # now has six (S, A) rewards, and the pattern of answers names it there too
    "cons_shaped_no_gamma": (
        ["[known mistake: in_consistent_reward_set/shaped_no_gamma]", "keeps pi*"],
        [
            "match a known mistake: drops the discount",
            "[known mistake: in_consistent_reward_set/shaped_no_gamma]",
        ],
        ["state_reward_only", "averaging over actions"],
    ),
    "cons_state_reward_only": (
        ["[known mistake: in_consistent_reward_set/state_reward_only]"],
        ["match a known mistake: turns an (S, A) reward into a state reward"],
        ["shaped_no_gamma", "drops the discount"],
    ),
    "pgrd_unstable_softmax": (
        ["4 of 4 cases passed"],
        [
            "[known mistake: pgrd_gradient/softmax_without_max_shift]",
            "mu is NaN or infinite in 15 of 30 states, exactly those where max_a Q / tau is "
            "beyond the range of np.exp",
            "subtract each row's max before np.exp",
        ],
        [],
    ),
    # blind round E: the softmax's baseline is the plain mean over the actions
    "pgrd_plain_mean_baseline": (
        ["your baseline is the plain mean of dQ over the actions"],
        [],
        [],
    ),
    # blind round E: the utility counts the fish, without the bait's weight
    "ori_count_fish": (
        ["w = (1.0, 0.0, 0.0) (1 per fish and nothing per bait), not with w_objective"],
        ["w = (1.0, 0.0, 0.0) (1 per fish and nothing per bait), not with w_objective"],
        ["1 per meal"],
    ),
    "ell_missing_factor2": (
        [
            "[known mistake: ellipsoid_repeated_irl/cut_factor_one]",
            "your A is exactly 4/3 (A0 - 1/3 b b^T)",
            "(the factor 2 is missing)",
        ],
        [
            "[known mistake: ellipsoid_repeated_irl/cut_factor_one]",
            "c and A are exactly those of a cut A - 1 / (d + 1) b b^T",
        ],
        ["A differs from the reference", "no_scale", "d^2 / (d^2 - 1) of the shape"],
    ),
    "ell_ignore_centre": (
        [
            "[known mistake: ellipsoid_repeated_irl/proposal_ignores_centre]",
            "in task 2 you proposed arm 0, the best arm for task_rewards[1] = (0.1, 0) alone",
        ],
        [
            "[known mistake: ellipsoid_repeated_irl/proposal_ignores_centre]",
            "exactly those of an agent whose proposal ignores the centre",
        ],
        ["a cut removed it", "check the sign of g", "cut_sign"],
    ),
}


def _lead(text: str) -> str:
    """The diagnosis and the first failed case: what a student reads first."""
    parts = text.split("  FAILED ")
    return "  FAILED ".join(parts[:2])


@pytest.mark.parametrize("name", sorted(VARIANTS))
def test_the_feedback_names_the_planted_mistake(name, master, monkeypatch):
    exercise, pairs = VARIANTS[name]
    in_visible, in_hidden, wrong = EXPECTED[name]
    visible, hidden = _feedback(master, exercise, pairs, monkeypatch)
    for text in in_visible:
        assert text in visible, visible
    for text in in_hidden:
        assert text in hidden, hidden
    for text in wrong:
        assert text not in visible + hidden, visible + hidden
    if in_visible[0].startswith("[known mistake"):
        assert in_visible[0] in _lead(visible).splitlines()[1], visible  # the diagnosis line


def test_the_reference_passes_every_case_of_these_exercises(master, monkeypatch):
    for exercise in sorted({v[0] for v in VARIANTS.values()}):
        visible, hidden = _feedback(master, exercise, [], monkeypatch)
        assert "FAILED" not in visible + hidden, (exercise, visible, hidden)
