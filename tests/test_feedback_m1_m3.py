"""M1-M3 feedback names the mistake where a case has the evidence (blind test C).

Each entry runs one mistake through its exercise's test cells (visible and hidden) in this
process, as :func:`autograder.qa.fingerprints.build` does, and checks that a failure message
states the measured fact that isolates the mistake (the message, not a hint: hints are shown
only when a fingerprint confirms them). The mistakes are catalogue mutants, plus one that
cannot be a mutant (its one-hot policy at theta = 0 comes from ties broken by rounding).
Some entries check that a fact is *not* claimed for a neighbouring mistake.
"""

from __future__ import annotations

import contextlib
import functools
import io
import linecache
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from autograder.paths import REPO_ROOT, Layout
from autograder.qa import fingerprints
from autograder.qa.mutants import read_catalogue

GREEDY_MAXENT = """
def maxent_irl(P, phi, rho0, mu_E, gamma, horizon=None, lr=0.1, n_iter=200):
    theta = np.zeros(phi.shape[2])
    for _ in range(n_iter):
        R = phi @ theta
        _, Q, _ = soft_value_iteration(P, R, gamma, horizon=horizon)
        pi = (Q == Q.max(axis=-1, keepdims=True)).astype(float)
        pi /= pi.sum(axis=-1, keepdims=True)
        D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
        theta = theta + lr * (mu_E - np.einsum("sa,sak->k", D, phi))
    return theta
"""

MAXENT_THETA_FROM_HALF = """
def maxent_irl(P, phi, rho0, mu_E, gamma, horizon=None, lr=0.1, n_iter=200):
    theta = np.full(phi.shape[2], 0.5)
    for _ in range(n_iter):
        _, _, pi = soft_value_iteration(P, phi @ theta, gamma, horizon=horizon)
        D = state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)
        theta = theta + lr * (mu_E - np.einsum("sa,sak->k", D, phi))
    _, _, pi = soft_value_iteration(P, phi @ theta, gamma, horizon=horizon)
    state_action_visitation(P, pi, rho0, gamma=gamma, horizon=horizon)  # a last forward pass
    return theta
"""

MAX_MARGIN_BEST_SIGN_FLIPPED = """
def max_margin_irl(P, phi, rho0, mu_E, gamma, eps=1e-6, max_iter=50):
    S, A, K = phi.shape

    def mu_of(pi):
        return np.einsum("sa,sak->k", occupancy_measure(P, pi, rho0, gamma), phi)

    mus = [mu_of(np.full((S, A), 1.0 / A))]
    best_theta, best_margin = np.zeros(K), -np.inf
    for _ in range(max_iter):
        G = mu_E - np.array(mus)
        theta, t = cp.Variable(K), cp.Variable()
        cp.Problem(cp.Maximize(t), [G @ theta >= t, cp.norm(theta, 2) <= 1]).solve()
        theta_k = theta.value / max(1.0, np.linalg.norm(theta.value))
        value_iteration(P, phi @ theta_k, gamma)  # planned twice per iteration
        _, pi = value_iteration(P, phi @ theta_k, gamma)
        mu_new = mu_of(pi)
        margin = float(theta_k @ (mu_E - mu_new))
        if margin > best_margin:
            best_theta, best_margin = theta_k, margin
        if margin >= t.value - eps:
            break
        mus.append(mu_new)
    return best_theta, -best_margin  # the best iterate, its margin with the sign flipped
"""

IPO_SIGN_FLIPPED = """
def ipo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    h = (logp_chosen - ref_chosen) - (logp_rejected - ref_rejected)
    diff = h - 1.0 / (2.0 * beta)
    g = -2.0 * diff / h.size
    return float(np.mean(diff ** 2)), g, -g
"""

#: blind round E: every pi taken as time-varying, an IndexError at the stationary pi of the
#: first visible case
VISITATION_ALWAYS_PI_T = """
def state_action_visitation(P, pi, rho0, gamma, horizon=None):
    S, A, _ = P.shape
    n = horizon if horizon is not None else 400
    D = np.zeros((S, A))
    d = np.asarray(rho0, dtype=float)
    for t in range(n):
        x_t = d[:, None] * pi[t]
        D += x_t
        d = gamma * np.einsum("sa,sat->t", x_t, P)
    return D
"""

#: blind round E: the derivative of -log sigmoid(m) as -sigmoid(m)
DPO_SIGMOID_SIGN = """
def dpo_loss(logp_chosen, logp_rejected, ref_chosen, ref_rejected, beta):
    margin = beta * ((logp_chosen - ref_chosen) - (logp_rejected - ref_rejected))
    loss = float(np.mean(np.logaddexp(0.0, -margin)))
    g = -scipy.special.expit(margin) * beta / margin.size
    return loss, g, -g
"""

#: blind round E: the penalty weighted by pi (the KL's summand, not the shaped reward)
SHAPED_PI_WEIGHTED = """
def kl_shaped_reward(r, log_pi, log_pi_ref, beta):
    return r - beta * np.exp(log_pi) * (log_pi - log_pi_ref)
"""

#: blind round E: the policy gradient weighted by pi_ref instead of the current pi_theta
RLHF_PI_REF_WEIGHTS = """
def rlhf_policy_step(theta, phi, pi_ref, rho, F_chosen, F_rejected, beta, lr, l2):
    w = reward_model_weights(F_chosen, F_rejected, l2)
    r = phi @ w
    z = np.log(pi_ref) + phi @ theta
    log_pi = z - scipy.special.logsumexp(z, axis=1, keepdims=True)
    A = kl_shaped_reward(r, log_pi, np.log(pi_ref), beta)
    pi = pi_ref
    phi_bar = np.einsum("xy,xyk->xk", pi, phi)
    grad = -np.einsum("x,xy,xyk->k", rho, pi * A, phi - phi_bar[:, None, :])
    return theta - lr * grad
"""

#: blind round E: the new policy's mu is never added, so every master problem is the first
MAX_MARGIN_NO_APPEND = MAX_MARGIN_BEST_SIGN_FLIPPED.replace(
    "        mus.append(mu_new)\n", ""
).replace("-best_margin  # the best iterate, its margin with the sign flipped", "best_margin")

#: blind round F (M2): beta divides the return difference
BT_BETA_DIVIDES = """
def bt_probability(returns_1, returns_2, beta=1.0):
    d = (np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float)) / beta
    return np.exp(-np.logaddexp(0.0, -d))
"""

#: blind round F (M2): sigma taken as the variance of each return's noise
THURSTONE_VARIANCE = """
def thurstone_probability(returns_1, returns_2, sigma=1.0):
    d = np.asarray(returns_1, dtype=float) - np.asarray(returns_2, dtype=float)
    return scipy.special.ndtr(d / np.sqrt(2.0 * sigma))
"""

#: Mistakes that are not catalogue mutants, by ``exercise#name``.
PLANTED = {
    "bt_probability#beta_divides": BT_BETA_DIVIDES,
    "thurstone_probability#variance": THURSTONE_VARIANCE,
    "max_margin_irl#no_append": MAX_MARGIN_NO_APPEND,
    "dpo_loss#sigmoid_sign": DPO_SIGMOID_SIGN,
    "kl_shaped_reward#pi_weighted": SHAPED_PI_WEIGHTED,
    "rlhf_policy_step#pi_ref_weights": RLHF_PI_REF_WEIGHTS,
    "state_action_visitation#always_pi_t": VISITATION_ALWAYS_PI_T,
    "maxent_irl#greedy": GREEDY_MAXENT,
    "maxent_irl#theta_from_half": MAXENT_THETA_FROM_HALF,
    "max_margin_irl#best_sign_flipped": MAX_MARGIN_BEST_SIGN_FLIPPED,
    "ipo_loss#gradient_sign_flipped": IPO_SIGN_FLIPPED,
}

#: (assignment, mistake, phrase, whether a failure message of its exercise must contain it)
CASES = [
    (
        "m1_mdp_irl",
        "feature_expectations/discount_from_one",
        "yours weights steps t = 0, 1, 2 by 0.5, 0.25, 0.125",
        True,
    ),
    ("m1_mdp_irl", "feature_expectations/discount_from_one", "yours is 0 in every entry", True),
    (
        "m1_mdp_irl",
        "feature_expectations/no_discount",
        "yours weights steps t = 0, 1, 2 by 1, 1, 1",
        True,
    ),
    (
        "m1_mdp_irl",
        "max_margin_irl/returns_last_iterate",
        "the last of the 3 thetas whose rewards your loop handed to value_iteration",
        True,
    ),
    # the best iterate with its margin's sign flipped, planned twice per iteration
    ("m1_mdp_irl", "max_margin_irl#best_sign_flipped", "return the theta with the largest", False),
    ("m1_mdp_irl", "max_margin_irl#no_append", "the answer of the first master problem", True),
    ("m1_mdp_irl", "max_margin_irl#best_sign_flipped", "the first master problem", False),
    (
        "m1_mdp_irl",
        "max_margin_irl#best_sign_flipped",
        "of the 3 thetas whose rewards your loop handed to value_iteration, number 1",
        True,
    ),
    ("m1_mdp_irl", "max_margin_irl#best_sign_flipped", "with theta number 1 of them", True),
    (
        "m1_mdp_irl",
        "max_margin_irl/returns_last_iterate",
        "return the theta with the largest true margin found",
        True,
    ),
    (
        "m1_mdp_irl",
        "soft_value_iteration/hard_max_in_loop",
        "solves the hard Bellman equation",
        True,
    ),
    ("m1_mdp_irl", "soft_value_iteration/hard_max", "is max_a Q, the hard maximum", True),
    (
        "m1_mdp_irl",
        "soft_value_iteration/policy_without_tau",
        "is exp(Q - V) without the / tau",
        True,
    ),
    ("m1_mdp_irl", "soft_value_iteration/ignores_temperature", "without the / tau", False),
    ("m1_mdp_irl", "soft_value_iteration/policy_at_temperature_one", "without the / tau", False),
    ("m1_mdp_irl", "state_action_visitation/mass_stays", "never leaves the start states", True),
    ("m1_mdp_irl", "state_action_visitation/no_gamma", "never leaves the start states", False),
    (
        "m1_mdp_irl",
        "state_action_visitation#always_pi_t",
        "in this call pi has shape (3, 1): index 3 on its axis 0",
        True,
    ),
    (
        "m1_mdp_irl",
        "maxent_irl#greedy",
        "the pi your maxent_irl passed to state_action_visitation",
        True,
    ),
    ("m1_mdp_irl", "maxent_irl/stationary_policy", "the pi your maxent_irl passed", False),
    ("m1_mdp_irl", "maxent_irl#greedy", "has entries equal to 0", True),
    ("m1_mdp_irl", "maxent_irl#greedy", "pass that soft policy on", True),
    # theta starts at 0.5 and a last forward pass runs: the soft policy is passed on unchanged
    ("m1_mdp_irl", "maxent_irl#theta_from_half", "pass that soft policy on", False),
    ("m1_mdp_irl", "maxent_irl#theta_from_half", "the pi your maxent_irl passed", False),
    (
        "m2_reward_learning",
        "davidson_probabilities/no_half",
        "yours is sigmoid(2 beta (R1 - R2))",
        True,
    ),
    ("m2_reward_learning", "davidson_probabilities/slides_two_nu", "sigmoid(2 beta", False),
    (
        "m2_reward_learning",
        "trex_loss/self_pairs_and_ties",
        "every trajectory against itself",
        True,
    ),
    (
        "m2_reward_learning",
        "trex_loss/ties_as_pairs",
        "it counts the tied pairs, in both orders",
        True,
    ),
    ("m2_reward_learning", "trex_loss/sum_over_pairs", "ranks[i] <= ranks[j]", False),
    (
        "m2_reward_learning",
        "fit_reward_from_preferences/ridge_without_half",
        "the ridge term is counted twice",
        True,
    ),
    ("m2_reward_learning", "bt_probability/beta_on_first_only", "beta multiplies R1 only", True),
    ("m2_reward_learning", "bt_probability/beta_ignored", "beta multiplies R1 only", False),
    ("m2_reward_learning", "bt_probability#beta_divides", "beta divides the return", True),
    ("m2_reward_learning", "bt_probability/beta_ignored", "beta divides the return", False),
    ("m2_reward_learning", "thurstone_probability#variance", "not its variance", True),
    (
        "m2_reward_learning",
        "gail_discriminator_step/sigmoid_derivative_twice",
        "the sigmoid's derivative applied twice",
        True,
    ),
    (
        "m2_reward_learning",
        "gail_discriminator_step/not_normalised",
        "the sigmoid's derivative applied twice",
        False,
    ),
    ("m3_rlhf", "ipo_loss/target_beta_over_two", "onto the target 1 (= beta / 2", True),
    ("m3_rlhf", "ipo_loss/target_one_over_beta", "onto the target 0.5 (= 1 / beta", True),
    # h = 0 in every entry: a right loss with a sign-flipped gradient is no other target
    ("m3_rlhf", "ipo_loss#gradient_sign_flipped", "onto the target", False),
    ("m3_rlhf", "ipo_loss/gradient_without_two", "onto the target", False),
    ("m3_rlhf", "kto_loss/undesirable_as_desirable", "responses as desirable", True),
    ("m3_rlhf", "kto_loss/labels_swapped", "responses as desirable", False),
    (
        "m3_rlhf",
        "reward_model_weights/ridge_missing_in_gradient",
        "with l2 = 0 on the same pairs your w is the minimiser",
        True,
    ),
    ("m3_rlhf", "reward_model_weights/sum_not_mean", "with l2 = 0 on the same pairs", True),
    ("m3_rlhf", "reward_model_weights/swapped", "with l2 = 0 on the same pairs", False),
    ("m3_rlhf", "slic_hf_loss/regulariser_sign_flipped_in_loss", "enters with a plus sign", True),
    ("m3_rlhf", "slic_hf_loss/margin_flipped", "enters with a plus sign", False),
    ("m3_rlhf", "dpo_loss#sigmoid_sign", "grad_chosen is -beta sigmoid(m) / B", True),
    ("m3_rlhf", "ipo_loss#gradient_sign_flipped", "grad_chosen is -beta sigmoid(m) / B", False),
    ("m3_rlhf", "kl_shaped_reward#pi_weighted", "your A is r - beta pi (log pi", True),
    ("m3_rlhf", "kl_shaped_reward/forward_kl", "your A is r - beta pi (log pi", False),
    ("m3_rlhf", "rlhf_policy_step#pi_ref_weights", "the step with pi_ref's weights", True),
]


@functools.cache
def _snapshots(assignment: str):
    """The master's cells, per exercise the namespace before its first test cell, the folder
    the cells run in (the assignment's files next to them) and the reference's failures."""
    from course_lib import _diagnosis

    folder = Path(tempfile.mkdtemp(prefix="feedback-m1-m3-"))
    files = Layout(REPO_ROOT).files(assignment)
    for f in files.glob("*") if files.is_dir() else ():
        if f.is_file() and f.name != fingerprints.VISIBLE_FILE:
            shutil.copy(f, folder / f.name)
    cells = fingerprints._cells(assignment, REPO_ROOT)
    ns: dict = {"__name__": "__main__"}
    snapshots: dict[str, dict] = {}
    reports: list = []
    with _inside(folder):
        for gid, kind, source in cells:
            ex = fingerprints._test_exercise(gid, kind)
            if ex is not None and ex not in snapshots:
                snapshots[ex] = dict(ns)
            _diagnosis.RECORDER = reports
            try:
                fingerprints._exec(source, ns, f"<{gid}>")
            finally:
                _diagnosis.RECORDER = None
    failed = [f"{r.exercise}: {label}" for r in reports for label, _ in r.failed]
    return cells, snapshots, folder, failed


@contextlib.contextmanager
def _inside(folder: Path):
    cwd, env = os.getcwd(), os.environ.pop("COURSE_KIT_FINGERPRINTS", None)
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            yield
    finally:
        os.chdir(cwd)
        if env is not None:
            os.environ["COURSE_KIT_FINGERPRINTS"] = env


def _messages(assignment: str, name: str) -> list[str]:
    """The failure messages of ``name``'s exercise with ``name`` in its solution cell."""
    from course_lib import _diagnosis

    if "#" in name:
        exercise, code = name.split("#")[0], PLANTED[name]
        cell = f"{exercise}__solution"
    else:
        mutant = {m.name: m for m in read_catalogue(assignment, REPO_ROOT).mutants}[name]
        exercise, code, cell = name.split("/")[0], mutant.code, mutant.cell
    cells, snapshots, folder, _ = _snapshots(assignment)
    ns = dict(snapshots[exercise])
    reports: list = []
    with _inside(folder):
        _diagnosis.RECORDER = reports
        try:
            # as when graded, the student's code is a notebook cell whose lines are in linecache
            # (IPython puts them there), so a message may quote one
            # (:func:`course_lib.grading.index_error_note` needs it)
            where = f"<cell-{cell}>"
            linecache.cache[where] = (len(code), None, code.splitlines(True), where)
            fingerprints._exec(code, ns, where)
            for gid, kind, source in cells:
                if fingerprints._test_exercise(gid, kind) == exercise:
                    fingerprints._exec(source, ns, f"<{gid}>")
        finally:
            _diagnosis.RECORDER = None
    return [msg for r in reports if r.exercise == exercise for _, msg in r.failed]


@pytest.mark.parametrize(
    ("assignment", "name", "phrase", "present"),
    CASES,
    ids=[f"{c[1]}:{'has' if c[3] else 'not'}" for c in CASES],
)
def test_feedback_states_the_measured_fact(assignment, name, phrase, present):
    messages = _messages(assignment, name)
    assert messages, f"{name} failed no case of its exercise"
    found = any(phrase in m for m in messages)
    shown = "\n".join(m[:300] for m in messages[:8])
    assert found == present, f"{phrase!r} {'missing from' if present else 'in'}:\n{shown}"


@pytest.mark.parametrize("assignment", sorted({c[0] for c in CASES}))
def test_the_reference_fails_no_case(assignment):
    assert _snapshots(assignment)[3] == []
