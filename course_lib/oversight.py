"""Scalable oversight as toy models: recursive reward modelling, IDA and debate (lecture M4, §3).

Three small, seeded models of the question "how can a limited overseer
supervise a task it cannot evaluate well as a whole?":

1. **Recursive reward modelling** (Leike et al. 2018): the task reward is a sum
   of sub-rewards, ``R(x) = sum_i R_i(x_i)`` (M4b-3.1). A limited overseer labels
   one sub-task at a time (a noisy number per label); each ``R_i`` is learned by
   ridge least squares from its own labels and the model is ``sum_i R_i_hat``.
   The baseline learns ``R`` directly from the same number of overseer labels
   of whole tasks, with a model that does not know the decomposition
   (:func:`make_rrm_task`, :func:`fit_decomposed_reward`,
   :func:`fit_direct_reward`, :func:`rrm_experiment`).
2. **Iterated distillation and amplification** (Christiano et al. 2018):
   ``x_{k+1} = D(A(x_k))`` (M4b-3.3) with an amplification ``A`` that is a
   contraction with factor ``c < 1`` in the sup-norm (a Bellman-like operator
   ``A(x) = r + c M x``, ``M`` with absolute row sums at most one, (M4b-3.2)) and a
   distillation ``D`` that is off by at most ``eps`` (seeded uniform noise or a
   lossy rounding). The fixed-point error obeys (M4b-3.4),
   ``||x_k - x*|| <= c^k ||x_0 - x*|| + eps (1 - c^k) / (1 - c)``
   (:func:`ida_iterate`, :func:`ida_error_bound`).
3. **Debate** (Irving et al. 2018) as a zero-sum game with a noisy judge: the
   honest side's certificate has ``T`` atomic claims; the judge checks each one
   and errs independently with probability ``q < 1/2``; the honest debater wins
   only with a strict majority of correct checks (a tie counts as a judge
   error). The error probability ``P(Bin(T, q) >= T/2)`` (M4b-3.5) decays
   exponentially: ``<= exp(-2 T (1/2 - q)^2)`` (Hoeffding, (M4b-3.6)) and
   ``<= (4 q (1 - q))^(T/2)`` (Chernoff, (M4b-3.7)). A second judge model, spot
   checks that find the dishonest side's flawed step with probability ``p``
   each, errs with probability exactly ``(1 - p)^T`` (M4b-3.8)
   (:func:`debate_error_rate`, :func:`spot_check_error_rate`).

All randomness comes from an explicit ``numpy.random.Generator``.

References:
    Leike, J., Krueger, D., Everitt, T., Martic, M., Maini, V. and Legg, S.
    (2018). Scalable agent alignment via reward modeling: a research direction.
    arXiv:1811.07871.
    Christiano, P., Shlegeris, B. and Amodei, D. (2018). Supervising strong
    learners by amplifying weak experts. arXiv:1810.08575.
    Irving, G., Christiano, P. and Amodei, D. (2018). AI safety via debate.
    arXiv:1805.00899.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg, stats

__all__ = [
    "RRMResult",
    "RRMTask",
    "amplify",
    "chernoff_bound",
    "debate_error_exact",
    "debate_error_rate",
    "debate_game_value",
    "distill",
    "fit_decomposed_reward",
    "fit_direct_reward",
    "fixed_point_errors",
    "hoeffding_bound",
    "ida_error_bound",
    "ida_fixed_point",
    "ida_iterate",
    "make_contraction",
    "make_rrm_task",
    "overseer_sub_labels",
    "overseer_task_labels",
    "predict_decomposed",
    "predict_direct",
    "quadratic_features",
    "reward_model_scores",
    "rrm_experiment",
    "sample_tasks",
    "spot_check_error_rate",
    "sub_rewards",
    "task_reward",
]


def _check_rng(rng) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
    return rng


# =========================================================================== #
# 1. Recursive reward modelling                                               #
# =========================================================================== #
def quadratic_features(Z) -> np.ndarray:
    """Quadratic features ``[1, z, z_j z_k (j <= k)]`` of each row of ``Z``.

    Args:
        Z: ``(n, d)`` inputs.

    Returns:
        ``(n, 1 + d + d (d + 1) / 2)`` features.
    """
    Z = np.asarray(Z, dtype=np.float64)
    if Z.ndim != 2:
        raise ValueError(f"Z must have shape (n, d); got {Z.shape}")
    n, d = Z.shape
    j, k = np.triu_indices(d)
    return np.concatenate([np.ones((n, 1)), Z, Z[:, j] * Z[:, k]], axis=1)


@dataclass(frozen=True)
class RRMTask:
    """A task whose reward is a sum of ``m`` quadratic sub-rewards (M4b-3.1).

    ``R_i(x_i) = quadratic_features(x_i) @ weights[i]`` for the ``d``-dimensional
    part ``x_i`` of a task ``x`` of shape ``(m, d)``.

    Attributes:
        weights: ``(m, F)`` true sub-reward weights, ``F = 1 + d + d(d+1)/2``.
        dim: ``d``.
        sub_noise: sd of the overseer's label of one sub-task.
        task_noise: sd of the overseer's label of a whole task.
    """

    weights: np.ndarray
    dim: int
    sub_noise: float
    task_noise: float

    def __post_init__(self) -> None:
        w = np.asarray(self.weights, dtype=np.float64)
        n_feat = 1 + self.dim + self.dim * (self.dim + 1) // 2
        if w.ndim != 2 or w.shape[1] != n_feat:
            raise ValueError(
                f"weights must have shape (m, {n_feat}) for dim={self.dim}; got {w.shape}"
            )
        if self.sub_noise < 0 or self.task_noise < 0:
            raise ValueError("sub_noise and task_noise must be >= 0")
        object.__setattr__(self, "weights", w)

    @property
    def n_components(self) -> int:
        return self.weights.shape[0]


def make_rrm_task(
    n_components: int = 5,
    dim: int = 3,
    *,
    sub_noise: float = 0.5,
    task_noise: float | None = None,
    rng: np.random.Generator,
) -> RRMTask:
    """A random decomposable task (M4b-3.1) with sub-rewards of variance about one.

    Args:
        n_components: ``m``, the number of sub-tasks.
        dim: ``d``, the size of each sub-task's input.
        sub_noise: sd of one sub-task label.
        task_noise: sd of one whole-task label; default ``sub_noise * sqrt(m)``,
            i.e. the overseer's judgement of the whole task is as noisy as the
            sum of ``m`` independent sub-task judgements (no worse).
        rng: the generator.
    """
    _check_rng(rng)
    n_feat = 1 + dim + dim * (dim + 1) // 2
    weights = rng.normal(size=(n_components, n_feat)) / np.sqrt(n_feat)
    if task_noise is None:
        task_noise = sub_noise * np.sqrt(n_components)
    return RRMTask(weights, dim, float(sub_noise), float(task_noise))


def sample_tasks(task: RRMTask, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` random task inputs ``X`` of shape ``(n, m, d)`` (standard normal)."""
    return _check_rng(rng).normal(size=(n, task.n_components, task.dim))


def _check_tasks(task: RRMTask, X) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 3 or X.shape[1:] != (task.n_components, task.dim):
        raise ValueError(
            f"X must have shape (n, m, d) = (n, {task.n_components}, {task.dim}); got {X.shape}"
        )
    return X


def sub_rewards(task: RRMTask, X) -> np.ndarray:
    """True sub-rewards ``R_i(x_i)`` (M4b-3.1), shape ``(n, m)``, of tasks ``X`` ``(n, m, d)``."""
    X = _check_tasks(task, X)
    n, m, d = X.shape
    feats = quadratic_features(X.reshape(n * m, d)).reshape(n, m, -1)  # (n, m, F)
    return np.einsum("nmf,mf->nm", feats, task.weights)


def task_reward(task: RRMTask, X) -> np.ndarray:
    """True task reward ``R(x) = sum_i R_i(x_i)`` (M4b-3.1), shape ``(n,)``."""
    return sub_rewards(task, X).sum(axis=1)


def overseer_sub_labels(task: RRMTask, X, component: int, rng: np.random.Generator):
    """The limited overseer's noisy labels of sub-task ``component`` of each task, ``(n,)``."""
    r = sub_rewards(task, X)[:, component]
    return r + task.sub_noise * _check_rng(rng).normal(size=r.shape)


def overseer_task_labels(task: RRMTask, X, rng: np.random.Generator) -> np.ndarray:
    """The overseer's noisy labels of whole tasks, ``(n,)``."""
    r = task_reward(task, X)
    return r + task.task_noise * _check_rng(rng).normal(size=r.shape)


def _ridge(F: np.ndarray, y: np.ndarray, ridge: float) -> np.ndarray:
    """``argmin_w ||F w - y||^2 + ridge ||w||^2``: the normal equations, solved by Cholesky.

    ``ridge > 0`` makes ``F^T F + ridge I`` positive definite, also when ``n < F``.
    """
    if ridge <= 0:
        raise ValueError(f"ridge must be > 0; got {ridge}")
    G = F.T @ F + ridge * np.eye(F.shape[1])  # (F, F)
    return linalg.cho_solve(linalg.cho_factor(G), F.T @ y)


def fit_decomposed_reward(
    task: RRMTask, budget: int, rng: np.random.Generator, *, ridge: float = 1.0
) -> np.ndarray:
    """Recursive reward modelling: learn each ``R_i`` from its own overseer labels.

    The ``budget`` labels are split as evenly as possible over the ``m``
    sub-tasks (the first ``budget % m`` get one more); each label is one
    overseer evaluation of one sub-task of a fresh random task.

    Returns:
        ``(m, F)`` learned weights; the model is ``R_hat(x) = sum_i R_i_hat(x_i)``
        (:func:`predict_decomposed`).
    """
    _check_rng(rng)
    m = task.n_components
    counts = np.full(m, budget // m) + (np.arange(m) < budget % m)
    W = np.zeros_like(task.weights)
    for i, n_i in enumerate(counts):  # m small ridge fits
        X = sample_tasks(task, int(n_i), rng)
        y = overseer_sub_labels(task, X, i, rng)
        W[i] = _ridge(quadratic_features(X[:, i, :]), y, ridge)
    return W


def fit_direct_reward(
    task: RRMTask, budget: int, rng: np.random.Generator, *, ridge: float = 1.0
) -> np.ndarray:
    """Baseline: learn ``R`` from ``budget`` labels of whole tasks.

    The model is a quadratic function of the whole input (``m d`` numbers), which
    contains the true reward but does not know that it decomposes.

    Returns:
        weights of shape ``(1 + md + md(md+1)/2,)`` (:func:`predict_direct`).
    """
    X = sample_tasks(task, budget, rng)
    y = overseer_task_labels(task, X, rng)
    return _ridge(quadratic_features(X.reshape(budget, -1)), y, ridge)


def predict_decomposed(task: RRMTask, W, X) -> np.ndarray:
    """``sum_i R_i_hat(x_i)`` for learned sub-reward weights ``W`` ``(m, F)``; ``(n,)``."""
    return task_reward(RRMTask(W, task.dim, task.sub_noise, task.task_noise), X)


def predict_direct(task: RRMTask, w, X) -> np.ndarray:
    """The direct model's reward of tasks ``X`` ``(n, m, d)``; ``(n,)``."""
    X = _check_tasks(task, X)
    return quadratic_features(X.reshape(len(X), -1)) @ np.asarray(w, dtype=np.float64)


def reward_model_scores(predicted, true) -> tuple[float, float]:
    """``(pair_accuracy, normalised_mse)`` of a learned reward on held-out tasks.

    ``pair_accuracy``: the fraction of held-out pairs (consecutive tasks
    ``(0, 1), (2, 3), ...``) that the learned reward orders like the true one;
    ``normalised_mse = mean((R_hat - R)^2) / var(R)``.
    """
    predicted, true = np.asarray(predicted, float), np.asarray(true, float)
    n = len(true) // 2 * 2
    same = np.sign(predicted[0:n:2] - predicted[1:n:2]) == np.sign(true[0:n:2] - true[1:n:2])
    return float(same.mean()), float(np.mean((predicted - true) ** 2) / np.var(true))


@dataclass(frozen=True)
class RRMResult:
    """Mean held-out scores over repeats, each ``(len(budgets),)``."""

    budgets: np.ndarray
    accuracy_decomposed: np.ndarray
    accuracy_direct: np.ndarray
    nmse_decomposed: np.ndarray
    nmse_direct: np.ndarray


def rrm_experiment(
    task: RRMTask,
    budgets,
    rng: np.random.Generator,
    *,
    n_repeats: int = 5,
    n_test: int = 2000,
    ridge: float = 1.0,
) -> RRMResult:
    """Decomposed vs direct reward learning for each label budget (same budget for both).

    Both models are scored on the same ``n_test`` held-out tasks per repeat
    (:func:`reward_model_scores`).
    """
    _check_rng(rng)
    budgets = np.asarray(budgets, dtype=int)
    out = np.zeros((4, len(budgets), n_repeats))
    for rep in range(n_repeats):
        X_test = sample_tasks(task, n_test, rng)
        R_test = task_reward(task, X_test)
        for b, budget in enumerate(budgets):
            W = fit_decomposed_reward(task, int(budget), rng, ridge=ridge)
            w = fit_direct_reward(task, int(budget), rng, ridge=ridge)
            acc_d, mse_d = reward_model_scores(predict_decomposed(task, W, X_test), R_test)
            acc_f, mse_f = reward_model_scores(predict_direct(task, w, X_test), R_test)
            out[:, b, rep] = acc_d, acc_f, mse_d, mse_f
    mean = out.mean(axis=2)
    return RRMResult(budgets, *mean)


# =========================================================================== #
# 2. Iterated distillation and amplification                                  #
# =========================================================================== #
def _check_contraction(r, M, c):
    r = np.asarray(r, dtype=np.float64)
    M = np.asarray(M, dtype=np.float64)
    if r.ndim != 1:
        raise ValueError(f"r must have shape (n,); got {r.shape}")
    n = r.shape[0]
    if M.shape != (n, n):
        raise ValueError(f"M must have shape (n, n) = ({n}, {n}); got {M.shape}")
    row = np.abs(M).sum(axis=1)
    if row.max() > 1 + 1e-9:
        i = int(row.argmax())
        raise ValueError(
            f"M must have absolute row sums <= 1 (so that A is a c-contraction in "
            f"the sup-norm); row {i} sums to {row[i]:.6g}"
        )
    c = float(c)
    if not 0.0 <= c < 1.0:
        raise ValueError(f"c must lie in [0, 1) (a contraction factor); got {c}")
    return r, M, c


def make_contraction(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A random ``(r, M)``: ``r`` ``(n,)`` standard normal, ``M`` ``(n, n)`` row-stochastic."""
    _check_rng(rng)
    return rng.normal(size=n), rng.dirichlet(np.ones(n), size=n)


def amplify(x, r, M, c) -> np.ndarray:
    """Amplification ``A(x) = r + c M x`` (M4b-3.2), a ``c``-contraction in the sup-norm.

    Like a policy-evaluation Bellman backup (``M = P_pi``, ``c = gamma``): with
    ``sum_j |M_ij| <= 1``, ``||A x - A y||_inf <= c ||x - y||_inf``.

    Args:
        x: ``(n,)`` current overseer (e.g. a value vector).
        r: ``(n,)``; M: ``(n, n)``; c: factor in ``[0, 1)``.

    Returns:
        ``(n,)``.
    """
    r, M, c = _check_contraction(r, M, c)
    return r + c * M @ np.asarray(x, dtype=np.float64)


def distill(
    y, eps: float, rng: np.random.Generator | None = None, *, kind: str = "noise"
) -> np.ndarray:
    """Distillation ``D(y)`` with error ``||D(y) - y||_inf <= eps`` (M4b-3.3).

    ``kind="noise"``: ``y + e`` with ``e ~ Uniform[-eps, eps]^n`` drawn from ``rng``
    (one call ``rng.uniform(-eps, eps, size=n)``); ``kind="round"``: a lossy
    deterministic projection onto the grid ``2 eps Z`` (nearest point);
    ``kind="bias"``: the worst case ``y + eps`` (every student errs by ``+eps``),
    for which the bound (M4b-3.4) holds with equality when ``M`` is row-stochastic.
    """
    y = np.asarray(y, dtype=np.float64)
    eps = float(eps)
    if eps < 0:
        raise ValueError(f"eps must be >= 0; got {eps}")
    if kind == "noise":
        return y + _check_rng(rng).uniform(-eps, eps, size=y.shape)
    if kind == "round":
        return y if eps == 0 else 2 * eps * np.round(y / (2 * eps))
    if kind == "bias":
        return y + eps
    raise ValueError(f"kind must be 'noise', 'round' or 'bias'; got {kind!r}")


def ida_iterate(
    r,
    M,
    c,
    x0,
    n_iter: int,
    eps: float,
    rng: np.random.Generator | None = None,
    *,
    kind: str = "noise",
) -> np.ndarray:
    """IDA iterates ``x_{k+1} = D(A(x_k))`` (M4b-3.3): amplify first, then distil.

    Args:
        r, M, c: the amplification ``A(x) = r + c M x`` (M4b-3.2).
        x0: ``(n,)`` the initial overseer.
        n_iter: number of amplify-distil rounds ``K``.
        eps: distillation error bound (see :func:`distill`).
        rng: generator for ``kind="noise"`` (one ``rng.uniform(-eps, eps, size=n)``
            per round, in order).
        kind: ``"noise"``, ``"round"`` or ``"bias"`` (:func:`distill`).

    Returns:
        ``(K + 1, n)``: ``x_0, x_1, ..., x_K``.

    References:
        Christiano, Shlegeris and Amodei (2018); the deck's assumption
        "contraction amplification, bounded distillation".
    """
    r, M, c = _check_contraction(r, M, c)
    x = np.asarray(x0, dtype=np.float64)
    if x.shape != r.shape:
        raise ValueError(f"x0 must have shape {r.shape}; got {x.shape}")
    if int(n_iter) < 0:
        raise ValueError(f"n_iter must be >= 0; got {n_iter}")
    xs = [x]
    for _ in range(int(n_iter)):
        x = distill(r + c * M @ x, eps, rng, kind=kind)
        xs.append(x)
    return np.array(xs)


def ida_fixed_point(r, M, c) -> np.ndarray:
    """The fixed point ``x* = A(x*)``, i.e. ``(I - c M) x* = r``; shape ``(n,)``."""
    r, M, c = _check_contraction(r, M, c)
    return np.linalg.solve(np.eye(len(r)) - c * M, r)


def fixed_point_errors(iterates, x_star) -> np.ndarray:
    """``||x_k - x*||_inf`` for each row of ``iterates`` ``(K + 1, n)``; shape ``(K + 1,)``."""
    return np.abs(np.asarray(iterates, float) - np.asarray(x_star, float)).max(axis=-1)


def ida_error_bound(e0: float, c: float, eps: float, n_iter: int) -> np.ndarray:
    """The fixed-point error bound (M4b-3.4) for ``k = 0..K``; shape ``(K + 1,)``.

    ``||x_k - x*|| <= c^k e0 + eps (1 - c^k) / (1 - c)``, from
    ``||x_{k+1} - x*|| <= ||D(A x_k) - A x_k|| + ||A x_k - A x*|| <= eps + c ||x_k - x*||``
    unrolled; it tends to ``eps / (1 - c)``.
    """
    if not 0.0 <= c < 1.0:
        raise ValueError(f"c must lie in [0, 1); got {c}")
    ck = float(c) ** np.arange(int(n_iter) + 1)
    return ck * float(e0) + float(eps) * (1 - ck) / (1 - c)


# =========================================================================== #
# 3. Debate with a noisy judge                                                #
# =========================================================================== #
def _check_T(T_values) -> np.ndarray:
    T = np.atleast_1d(np.asarray(T_values))
    if T.ndim != 1 or not np.issubdtype(T.dtype, np.integer) or (T < 1).any():
        raise ValueError(f"T_values must be positive integers (claims checked); got {T_values!r}")
    return T.astype(int)


def _check_prob(q: float, name: str, *, below_half: bool = False) -> float:
    q = float(q)
    hi = 0.5 if below_half else 1.0
    if not (0.0 <= q <= hi) or (below_half and q == 0.5):
        where = "[0, 1/2)" if below_half else "[0, 1]"
        raise ValueError(f"{name} must lie in {where}; got {q}")
    return q


def debate_error_rate(T_values, q: float, n_trials: int, rng: np.random.Generator) -> np.ndarray:
    """Monte-Carlo judge error rate of debate with ``T`` checked claims (M4b-3.5).

    In each of ``n_trials`` simulated debates the judge checks ``T`` claims and
    gets each one wrong independently with probability ``q``
    (``rng.random((n_trials, T)) < q``); the judge errs (the dishonest debater
    wins the zero-sum game) when the wrong checks are at least half,
    ``2 * n_wrong >= T`` (a tie counts as an error).

    Args:
        T_values: ``(L,)`` positive integers.
        q: per-check judge error probability in ``[0, 1]`` (the bounds need ``q < 1/2``).
        n_trials: number of debates per ``T``.
        rng: the generator (used in the order of ``T_values``).

    Returns:
        ``(L,)`` simulated error rates.
    """
    T_values = _check_T(T_values)
    q = _check_prob(q, "q")
    _check_rng(rng)
    out = np.empty(len(T_values))
    for i, T in enumerate(T_values):
        wrong = (rng.random((int(n_trials), T)) < q).sum(axis=1)  # (n_trials,)
        out[i] = np.mean(2 * wrong >= T)
    return out


def debate_error_exact(T_values, q: float) -> np.ndarray:
    """Exact judge error ``P(Bin(T, q) >= T/2)`` (M4b-3.5), shape ``(L,)``."""
    T = _check_T(T_values)
    q = _check_prob(q, "q")
    return stats.binom.sf(np.ceil(T / 2) - 1, T, q)


def hoeffding_bound(T_values, q: float) -> np.ndarray:
    """Hoeffding bound (M4b-3.6) ``P(error) <= exp(-2 T (1/2 - q)^2)``, ``(L,)``; ``q < 1/2``."""
    T = _check_T(T_values)
    q = _check_prob(q, "q", below_half=True)
    return np.exp(-2.0 * T * (0.5 - q) ** 2)


def chernoff_bound(T_values, q: float) -> np.ndarray:
    """Chernoff bound (M4b-3.7) ``P(error) <= exp(-T KL(1/2 || q)) = (4 q (1 - q))^(T/2)``.

    An exponential decay ``c^T`` at the rate ``c = 2 sqrt(q (1 - q)) < 1`` (about
    ``2 sqrt q`` for small ``q``), tighter than Hoeffding. It is not of the deck's form
    ``C (c' q)^T``: that bound would fall faster than ``q^T``, and the majority judge's
    error is of order ``q^(T/2)`` (lecture M4b section 3.3). Shape ``(L,)``; needs
    ``q < 1/2`` and independent checks.
    """
    T = _check_T(T_values)
    q = _check_prob(q, "q", below_half=True)
    return (4.0 * q * (1.0 - q)) ** (T / 2.0)


def spot_check_error_rate(
    T_values, p: float, n_trials: int, rng: np.random.Generator
) -> np.ndarray:
    """Monte-Carlo error rate of a judge spot-checking ``T`` claims of a flawed argument (M4b-3.8).

    Each check finds the dishonest argument's flawed step with probability ``p``
    (``rng.random((n_trials, T)) < p``); the judge errs if no check finds it,
    which has probability exactly ``(1 - p)^T``. Returns ``(L,)``.
    """
    T_values = _check_T(T_values)
    p = _check_prob(p, "p")
    _check_rng(rng)
    return np.array([np.mean(~(rng.random((int(n_trials), T)) < p).any(axis=1)) for T in T_values])


def debate_game_value(T_values, q: float) -> np.ndarray:
    """Value of the zero-sum debate game for the honest debater, ``1 - 2 P(error)``.

    The payoff is +1 to the honest side when the judge is right and -1 when it
    is wrong; the dishonest side gets the negative. Shape ``(L,)``.
    """
    return 1.0 - 2.0 * debate_error_exact(T_values, q)
