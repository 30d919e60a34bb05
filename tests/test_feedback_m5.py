"""M5 feedback names a cause only when the grader has evidence for it.

Each case is the reference solution with exact strings replaced; the master's test cells of its
exercise run in process with the grader's mistake table (as in ``test_feedback_m4.py``).
"""

from __future__ import annotations

import pytest
from _feedback_master import quiet as _quiet
from _feedback_master import run_master as _run_master

from autograder.paths import REPO_ROOT

M5 = "m5_imitation"


@pytest.fixture(scope="module")
def master(tmp_path_factory):
    """M5's master, run once: per exercise the namespace before its first test cell, its test
    cells, the reference source of each solution cell, and the folder it ran in."""
    return _run_master(M5, tmp_path_factory.mktemp(M5))


def _feedback(master, exercise: str, pairs, monkeypatch) -> tuple[str, str]:
    """The visible and the hidden cell's output for the reference with ``pairs`` replaced."""
    snapshots, tests, solutions, folder = master
    monkeypatch.chdir(folder)
    src = solutions[f"{exercise}__solution"]
    for old, new in pairs:
        assert src.count(old) == 1, old
        src = src.replace(old, new)
    monkeypatch.setenv(
        "COURSE_KIT_FINGERPRINTS", str(REPO_ROOT / "solutions" / M5 / "fingerprints.json")
    )
    ns = dict(snapshots[exercise])
    _quiet(src, ns, f"{exercise}__solution")
    texts = {gid.rsplit("__", 1)[1]: _quiet(code, ns, gid) for gid, code in tests[exercise]}
    return texts["visible"], texts["hidden"]


def test_float_roles_are_told_to_be_ints(master, monkeypatch):
    """Roles in a float array (np.zeros((T, K)) filled in) with right models: the check for
    missing smoothing neither crashes on them nor runs when no model holds -inf, and every
    case (visible and hidden) says the roles should be an int array, as the header asks,
    instead of failing to index with them (IndexError)."""
    visible, hidden = _feedback(
        master,
        "assign_roles",
        [
            ("roles = np.empty((T, K), dtype=np.int64)", "roles = np.zeros((T, K))"),
            ("(roles.ravel(), obs.ravel()", "(roles.ravel().astype(int), obs.ravel()"),
        ],
        monkeypatch,
    )
    assert "Laplace smoothing" not in visible + hidden, visible + hidden
    assert "IndexError" not in visible + hidden, visible + hidden
    told = "roles is a float64 array; its rows are permutations of 0..2, but roles should be an int"
    assert told in visible and told in hidden, visible + hidden
    assert "could not be checked" not in visible + hidden, visible + hidden


def test_a_reported_mass_of_zero_is_not_named_a_step(master, monkeypatch):
    """h accumulates from 0: a reported 0 matches h[0, j] for a candidate away from the start,
    which is no evidence that the student read an early row of the accrual."""
    visible, hidden = _feedback(
        master,
        "greedy_constraint_inference",
        [("masses.append(float(m[k]))", "masses.append(0.0 if len(chosen) > 1 else float(m[k]))")],
        monkeypatch,
    )
    assert "[stage: mass] step 1: you report mass 0.00000" in visible + hidden, visible
    assert "is its mass by step" not in visible + hidden, visible + hidden


def test_a_mass_read_from_an_early_row_is_still_named(master, monkeypatch):
    """The clause stays for the mistake it is for: the mass read at a row where it rises."""
    visible, hidden = _feedback(
        master,
        "greedy_constraint_inference",
        [("masks[eligible])[-1]", "masks[eligible])[5]")],
        monkeypatch,
    )
    assert "is its mass by step 5 (row 5 of constraint_violation_mass)" in visible + hidden, (
        visible + hidden
    )


@pytest.mark.parametrize(
    ("factor", "said"),
    [
        ("phi", "(x_E - x_old phi / phi_old) phi F exactly: d log sigmoid(z) / dz is 1 - sigmoid"),
        ("(1.0 - phi_old)", "(1 - phi_old) F exactly: the factor 1 - phi belongs at the current w"),
    ],
)
def test_an_icrl_gradient_with_a_wrong_factor_is_named_by_its_formula(
    factor, said, master, monkeypatch
):
    """Blind round E: the derivative of log sigmoid taken as phi, or its (1 - phi) at w_old; a
    missing importance weight (a catalogue mistake) does not get either sentence."""
    old = "per_pair = (x_E - x_old * weight) * (1.0 - phi)"
    visible, _ = _feedback(
        master,
        "icrl_feasibility_step",
        [(old, f"per_pair = (x_E - x_old * weight) * {factor}")],
        monkeypatch,
    )
    assert said in visible, visible
    visible, _ = _feedback(
        master,
        "icrl_feasibility_step",
        [("weight = phi / phi_old", "weight = 1.0")],
        monkeypatch,
    )
    assert "exactly: d log sigmoid" not in visible and "belongs at the current w" not in visible
