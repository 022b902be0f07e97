"""Squared-exponential ARD Gaussian processes, one per feature (dissertation ch. 2).

Pure numerical functions on arrays, used by
:class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer`. Every function
works on ``m`` independent scalar GPs (one per feature, dissertation section 2.2) that
share the training positions: the distance stacks are computed once, and each
feature's ``(n, n)`` matrices are formed in work arrays reused from feature to
feature (see :class:`_SEARDEvaluator`); on at most ``BATCH_MAX_SAMPLES``
positions the features' matrices are stacked and evaluated at once instead
(:class:`_BatchedSEARDEvaluator`).

Parametrisation. The hyperparameters of feature ``rho`` are
``(sigma_f, sigma_eps, l_1, ..., l_d)`` (the dissertation's eqs. (2.2)-(2.3)); the optimiser
works on ``theta = log(sigma_f, sigma_eps, l_1, ..., l_d)``, one row per feature.
The covariance of the noisy observations is

``R = sigma_f**2 * exp(-0.5 * sum_l (s_l - s'_l)**2 / l_l**2) + (sigma_eps**2 + jitter) I``

(the dissertation's eqs. (2.2)-(2.3)); ``jitter`` plays the role of scikit-learn's
``alpha``.
"""

from typing import NamedTuple

import numpy as np
from joblib import Parallel, delayed, effective_n_jobs
from scipy.linalg import blas, lapack

from ..utils._progress import ThrottledReporter
from ..utils._threadpool import single_threaded_blas

LOG_2PI = np.log(2.0 * np.pi)
# second-round starts more than this many nats below the first round's optimum
# are not run (the user guide gives the margin the benchmark's fields needed)
RERUN_MARGIN = 2.0
# bytes of scratch memory one block of work (features or positions) may use.
# Kept well below glibc's largest mmap threshold (32 MiB): larger arrays are
# mapped afresh at every allocation, and their first-touch page faults cost more
# than the arithmetic on this kind of machine.
_CHUNK_BYTES = 8 * 2**20


def as_reporter(report, verbose, name="GPFieldLocalizer"):
    """``report`` if given, else a :class:`ThrottledReporter` of ``name`` at ``verbose``."""
    return ThrottledReporter(name, verbose) if report is None else report


def squared_differences(S1, S2):
    """Per-dimension squared differences ``(d, n1, n2)`` of two position sets."""
    S1 = np.asarray(S1, dtype=float)
    S2 = np.asarray(S2, dtype=float)
    return (S1.T[:, :, None] - S2.T[:, None, :]) ** 2


# below this order LAPACK's trtri inverts a triangle directly; above it the
# blocked recursion of _lower_triangular_inverse, whose work is in trmm (faster
# than OpenBLAS's single-threaded trtri at the orders of these fits)
_TRTRI_BLOCK = 64


def _lower_triangular_inverse(L):
    """``L^-1`` (F-contiguous, zeros above the diagonal) of a lower triangle.

    ``L`` is lower triangular with zeros above the diagonal (e.g. ``potrf``
    with ``clean=1``); it is not modified. Recursion on the 2 x 2 block form
    ``[[A, 0], [X, C]]^-1 = [[A^-1, 0], [-C^-1 X A^-1, C^-1]]``: two triangular
    matrix products per level.
    """
    n = L.shape[0]
    if n <= _TRTRI_BLOCK:
        inverse, _ = lapack.dtrtri(L, lower=1)
        return inverse
    k = n // 2
    A_inv = _lower_triangular_inverse(L[:k, :k])
    C_inv = _lower_triangular_inverse(L[k:, k:])
    X = blas.dtrmm(1.0, A_inv, L[k:, :k], side=1, lower=1)  # X A^-1
    X = blas.dtrmm(-1.0, C_inv, X, side=0, lower=1, overwrite_b=1)  # -C^-1 X A^-1
    inverse = np.empty((n, n), order="F")
    inverse[:k, :k] = A_inv
    inverse[k:, k:] = C_inv
    inverse[k:, :k] = X
    inverse[:k, k:] = 0.0
    return inverse


def _inverse_from_cholesky(factor, out):
    """``R^-1`` into ``out`` (full, symmetric) from the lower Cholesky factor of ``R``.

    ``factor`` (F-contiguous, zeros above the diagonal) is not modified:
    ``R^-1 = L^-T L^-1`` by :func:`_lower_triangular_inverse` and LAPACK
    ``lauum``, which fills the lower triangle; the upper one is its transpose.
    (The same as ``potri``, in less time at the orders of these fits.) False when
    ``lauum`` fails.
    """
    n = out.shape[0]
    product, info = lapack.dlauum(
        _lower_triangular_inverse(factor), lower=1, overwrite_c=1
    )
    if info != 0:  # pragma: no cover - lauum of a valid triangle
        return False
    np.add(product, product.T, out=out)  # the filled triangle + its transpose
    out.reshape(n * n)[:: n + 1] *= 0.5
    return True


class _SEARDEvaluator:
    """Log marginal likelihood of one SE-ARD GP and its derivatives, buffers reused.

    One evaluator per thread: the distance stacks are computed once for the
    training positions, and every evaluation writes into the same work arrays,
    so a fit allocates no ``(n, n)`` array per iteration (fresh large arrays
    cost page faults that exceed the arithmetic at these sizes). Every
    ``(n, n)`` quantity is formed once and products with it are BLAS calls:

    - the exponent of the kernel is one matrix-vector product with the stack
      ``[1, D_1, ..., D_d]`` of squared differences;
    - with ``W = (alpha alpha^T - R^-1) o Kf`` (``o`` the elementwise product),
      the gradient and the second-derivative terms of the Hessian are the sums
      ``sum(W)``, ``sum(W o D_l)`` and ``sum(W o D_a o D_b)``: one
      matrix-vector product with the stack ``[1, D_l, D_a o D_b]``;
    - the only ``O(n^3)`` work besides the Cholesky factorisation and the
      inverse is ``B_l = R^-1 (Kf o D_l)`` for the Hessian's trace terms
      ``tr(R^-1 R_i R^-1 R_j)``; the noise and signal-variance entries follow
      from ``R^-1 Kf = I - sigma_n^2 R^-1`` in closed form.

    Parameters
    ----------
    S : ndarray of shape (n, d)
        Training positions.
    jitter : float
        Added to the diagonal, not differentiated.
    n_sums : int or None, default=None
        Rows of the stack of squared differences to keep; ``d + 1`` suffices for
        :meth:`value` and the factorisation (the derivatives need them all).
    """

    def __init__(self, S, jitter, n_sums=None):
        S = np.asarray(S, dtype=float)
        n, d = S.shape
        self.n, self.d, self.jitter = n, d, float(jitter)
        D = squared_differences(S, S)  # (d, n, n)
        self.pairs = [(a, b) for a in range(d) for b in range(a, d)]
        # [1, D_1..D_d, D_a o D_b (a <= b)]: its first d + 1 rows give the
        # kernel exponent, all of them the derivative sums (``n_sums=d + 1``
        # keeps only the former: enough for factorisations and values)
        rows = 1 + d + len(self.pairs) if n_sums is None else n_sums
        self.D_sums = np.empty((rows, n * n))
        self.D_sums[0] = 1.0
        self.D_sums[1 : 1 + d] = D.reshape(d, n * n)
        for k, (a, b) in enumerate(self.pairs[: max(0, rows - 1 - d)]):
            np.multiply(D[a], D[b], out=self.D_sums[1 + d + k].reshape(n, n))
        self.D = self.D_sums[1 : 1 + d].reshape(d, n, n)
        self.sums = np.empty(self.D_sums.shape[0])
        self.coef = np.empty(d + 1)
        # work arrays (np.empty: memory is only touched when first used)
        self.Kf = np.empty((n, n))
        self.R = np.empty((n, n), order="F")  # factorised in place by LAPACK
        self.R_inv = np.empty((n, n))
        self.W = np.empty((n, n))
        self.G = np.empty((d, n, n))
        self.B = np.empty((d, n, n))
        self.Bt = np.empty((d, n, n))
        self._state = None  # what hessian() needs from the last evaluation

    def _factorise(self, theta):
        """Kernel ``Kf`` and the Cholesky factor of ``R`` (in place); False if not PD."""
        n, d = self.n, self.d
        self._state = None  # the work arrays are about to change
        # exponent log sigma_f^2 - 0.5 sum_l D_l / l_l^2
        self.coef[0] = 2.0 * theta[0]
        self.coef[1:] = -0.5 * np.exp(-2.0 * theta[2:])
        Kf = self.Kf
        np.dot(self.coef, self.D_sums[: d + 1], out=Kf.reshape(n * n))
        np.exp(Kf, out=Kf)
        noise = np.exp(2.0 * theta[1]) + self.jitter
        R_c = self.R.T  # C-contiguous view of the same memory; Kf is symmetric
        np.copyto(R_c, Kf)
        R_c.reshape(n * n)[:: n + 1] += noise
        L, info = lapack.dpotrf(self.R, lower=1, clean=1, overwrite_a=1)
        return (L if info == 0 else None), noise

    def value(self, theta, z):
        """Log marginal likelihood only (Cholesky factorisation and one solve)."""
        L, _ = self._factorise(theta)
        if L is None:
            return -np.inf
        v, _ = lapack.dtrtrs(L, z, lower=1)
        logdet = 2.0 * np.log(np.diagonal(L)).sum()
        return -0.5 * v @ v - 0.5 * logdet - 0.5 * self.n * LOG_2PI

    def __call__(self, theta, z, eval_hessian):
        """``(lml, grad, hess)`` at ``theta`` (``hess`` None without ``eval_hessian``).

        Without ``eval_hessian`` the work arrays keep this evaluation's state,
        and :meth:`hessian` gives its Hessian afterwards (before the next
        evaluation) at the cost of the Hessian's part alone.
        """
        n, d = self.n, self.d
        p = d + 2
        L, noise = self._factorise(theta)
        if L is None:
            return -np.inf, np.zeros(p), (np.zeros((p, p)) if eval_hessian else None)
        logdet = 2.0 * np.log(np.diagonal(L)).sum()
        R_inv = self.R_inv
        if not _inverse_from_cholesky(L, R_inv):  # pragma: no cover
            return -np.inf, np.zeros(p), (np.zeros((p, p)) if eval_hessian else None)
        alpha = R_inv @ z
        lml = -0.5 * (z @ alpha) - 0.5 * logdet - 0.5 * n * LOG_2PI
        se2 = np.exp(2.0 * theta[1])
        inv_l2 = np.exp(-2.0 * theta[2:])
        Kf, W = self.Kf, self.W
        np.multiply(alpha[:, None], alpha[None, :], out=W)
        W -= R_inv
        W *= Kf
        np.dot(self.D_sums, W.reshape(n * n), out=self.sums)
        s_all = self.sums[0]
        s_lin = self.sums[1 : 1 + d]
        aa = alpha @ alpha
        tr_inv = np.trace(R_inv)
        grad = np.empty(p)
        grad[0] = s_all
        grad[1] = se2 * (aa - tr_inv)
        grad[2:] = 0.5 * inv_l2 * s_lin
        self._state = (alpha, noise, se2, inv_l2, aa, tr_inv)
        return lml, grad, (self.hessian() if eval_hessian else None)

    def hessian(self):
        """The Hessian at the point of the last :meth:`__call__` (its work arrays)."""
        if self._state is None:  # pragma: no cover - guarded by the callers
            raise RuntimeError("hessian() needs a successful evaluation first")
        alpha, noise, se2, inv_l2, aa, tr_inv = self._state
        n, d = self.n, self.d
        p = d + 2
        R_inv, Kf = self.R_inv, self.Kf
        s_all = self.sums[0]
        s_lin = self.sums[1 : 1 + d]
        s_quad = self.sums[1 + d :]
        # 0.5 a^T R_ij a - 0.5 tr(R^-1 R_ij) = 0.5 sum((a a^T - R^-1) o R_ij)
        H = np.zeros((p, p))
        H[0, 0] = 2.0 * s_all
        H[1, 1] = 2.0 * se2 * (aa - tr_inv)
        H[0, 2:] = H[2:, 0] = inv_l2 * s_lin
        for k, (a, b) in enumerate(self.pairs):
            H[2 + a, 2 + b] = H[2 + b, 2 + a] = 0.5 * inv_l2[a] * inv_l2[b] * s_quad[k]
            if a == b:
                H[2 + a, 2 + a] -= inv_l2[a] * s_lin[a]
        # - (R_i a)^T R^-1 (R_j a)
        G = self.G
        np.multiply(Kf[None], self.D, out=G)  # Kf o D_l
        V = np.empty((p, n))
        V[0] = 2.0 * (Kf @ alpha)
        V[1] = 2.0 * se2 * alpha
        V[2:] = inv_l2[:, None] * (G.reshape(d * n, n) @ alpha).reshape(d, n)
        H -= V @ (R_inv @ V.T)
        # + 0.5 tr(A_i A_j), A_i = R^-1 R_i: A_0 = 2 (I - noise R^-1),
        # A_1 = 2 se2 R^-1, A_l = inv_l2_l B_l with B_l = R^-1 (Kf o D_l)
        B, Bt = self.B, self.Bt
        np.matmul(R_inv[None], G, out=B)
        np.copyto(Bt, B.transpose(0, 2, 1))
        fro = np.vdot(R_inv, R_inv)
        tr_B = np.trace(B, axis1=1, axis2=2)
        tr_inv_B = B.reshape(d, n * n) @ R_inv.reshape(n * n)
        T = np.empty((p, p))
        T[0, 0] = 4.0 * (n - 2.0 * noise * tr_inv + noise**2 * fro)
        T[0, 1] = T[1, 0] = 4.0 * se2 * (tr_inv - noise * fro)
        T[1, 1] = 4.0 * se2**2 * fro
        T[0, 2:] = T[2:, 0] = 2.0 * inv_l2 * (tr_B - noise * tr_inv_B)
        T[1, 2:] = T[2:, 1] = 2.0 * se2 * inv_l2 * tr_inv_B
        T[2:, 2:] = (B.reshape(d, n * n) @ Bt.reshape(d, n * n).T) * np.outer(
            inv_l2, inv_l2
        )
        H += 0.5 * T
        return 0.5 * (H + H.T)


# up to this many positions the searches evaluate the GPs of all features at
# once (:class:`_BatchedSEARDEvaluator`): for such small matrices a LAPACK
# call per feature costs far more in interpreter overhead than in arithmetic
BATCH_MAX_SAMPLES = 16


class _BatchedSEARDEvaluator:
    """:class:`_SEARDEvaluator` for a batch of small GPs at once (few positions).

    The same log marginal likelihood (2.4), gradient (2.5) and exact Hessian,
    with every ``(n, n)`` quantity of ``k`` problems stacked into ``(k, n, n)``
    arrays and NumPy's batched linear algebra; each problem is computed on its
    own (no quantity mixes problems), so a problem's result does not depend on
    the others in the batch. The batch is cut into chunks of about
    ``_CHUNK_BYTES`` of ``(k, d, n, n)`` work arrays.

    Parameters
    ----------
    S, jitter
        The training positions ``(n, d)`` and the diagonal jitter, as for
        :class:`_SEARDEvaluator`.
    """

    def __init__(self, S, jitter):
        # the stacks of squared differences of the per-feature evaluator
        single = _SEARDEvaluator(S, jitter)
        self.n, self.d, self.jitter = single.n, single.d, single.jitter
        self.pairs, self.D_sums, self.D = single.pairs, single.D_sums, single.D
        n, d = self.n, self.d
        self.chunk = max(1, _CHUNK_BYTES // (8 * max(d, 1) * n * n))

    def _chunks(self, k):
        return [slice(lo, min(lo + self.chunk, k)) for lo in range(0, k, self.chunk)]

    def _factorise(self, theta):
        """``Kf``, the Cholesky factors of ``R`` (identity where not PD), ``ok``, noise."""
        n, d = self.n, self.d
        coef = np.empty((theta.shape[0], d + 1))
        coef[:, 0] = 2.0 * theta[:, 0]
        coef[:, 1:] = -0.5 * np.exp(-2.0 * theta[:, 2:])
        Kf = np.exp(coef @ self.D_sums[: d + 1]).reshape(-1, n, n)
        noise = np.exp(2.0 * theta[:, 1]) + self.jitter
        R = Kf.copy()
        R.reshape(-1, n * n)[:, :: n + 1] += noise[:, None]
        ok = np.ones(theta.shape[0], dtype=bool)
        try:
            L = np.linalg.cholesky(R)
        except np.linalg.LinAlgError:  # some problem is not positive definite
            L = np.empty_like(R)
            for i in range(R.shape[0]):
                try:
                    L[i] = np.linalg.cholesky(R[i])
                except np.linalg.LinAlgError:
                    L[i], ok[i] = np.eye(n), False
        return Kf, L, ok, noise

    def value(self, theta, Z):
        """Log marginal likelihood of each problem: ``theta`` (k, p), ``Z`` (k, n)."""
        out = np.empty(theta.shape[0])
        for rows in self._chunks(theta.shape[0]):
            _, L, ok, _ = self._factorise(theta[rows])
            v = np.linalg.solve(L, Z[rows][:, :, None])[:, :, 0]
            logdet = 2.0 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
            lml = -0.5 * np.einsum("kn,kn->k", v, v) - 0.5 * logdet
            out[rows] = np.where(ok, lml - 0.5 * self.n * LOG_2PI, -np.inf)
        return out

    def __call__(self, theta, Z, need_hessian):
        """``(lml, grad, hess)`` of each problem; ``hess`` rows only where needed.

        ``need_hessian(index, f, g)`` gets the rows of the feasible problems
        with their negated values and gradients (``-lml``, ``-grad``) and
        returns a boolean mask over them (or one bool), as
        :func:`batched_minimize`'s lazy predicate; the Hessian rows it leaves
        out (and those of infeasible problems) are zero.
        """
        k, p = theta.shape[0], self.d + 2
        lml = np.full(k, -np.inf)
        grad = np.zeros((k, p))
        hess = np.zeros((k, p, p))
        states = []
        for rows in self._chunks(k):
            state = self._gradient(theta[rows], Z[rows])
            lml[rows], grad[rows] = state["lml"], state["grad"]
            states.append((rows, state))
        feasible = np.isfinite(lml)
        need = np.zeros(k, dtype=bool)
        if feasible.any():
            index = np.flatnonzero(feasible)
            need[index] = np.broadcast_to(
                need_hessian(index, -lml[index], -grad[index]), index.shape
            )
        for rows, state in states:
            mask = need[rows]
            if mask.any():
                hess[rows][mask] = self._hessian(state, mask)
        return lml, grad, hess

    def _gradient(self, theta, Z):
        n, d = self.n, self.d
        Kf, L, ok, noise = self._factorise(theta)
        logdet = 2.0 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(axis=1)
        L_inv = np.linalg.inv(L)
        R_inv = np.matmul(L_inv.transpose(0, 2, 1), L_inv)
        alpha = np.matmul(R_inv, Z[:, :, None])[:, :, 0]
        lml = -0.5 * np.einsum("kn,kn->k", Z, alpha) - 0.5 * logdet
        lml = np.where(ok, lml - 0.5 * n * LOG_2PI, -np.inf)
        se2 = np.exp(2.0 * theta[:, 1])
        inv_l2 = np.exp(-2.0 * theta[:, 2:])
        W = (alpha[:, :, None] * alpha[:, None, :] - R_inv) * Kf
        sums = W.reshape(-1, n * n) @ self.D_sums.T  # (k, rows)
        aa = np.einsum("kn,kn->k", alpha, alpha)
        tr_inv = np.trace(R_inv, axis1=1, axis2=2)
        grad = np.empty((theta.shape[0], d + 2))
        grad[:, 0] = sums[:, 0]
        grad[:, 1] = se2 * (aa - tr_inv)
        grad[:, 2:] = 0.5 * inv_l2 * sums[:, 1 : 1 + d]
        grad[~ok] = 0.0
        return {
            "lml": lml,
            "grad": grad,
            "Kf": Kf,
            "R_inv": R_inv,
            "alpha": alpha,
            "noise": noise,
            "se2": se2,
            "inv_l2": inv_l2,
            "sums": sums,
            "aa": aa,
            "tr_inv": tr_inv,
        }

    def _hessian(self, state, mask):
        """The Hessians of the problems ``mask`` of one evaluated chunk."""
        n, d = self.n, self.d
        p = d + 2
        Kf, R_inv, alpha = state["Kf"][mask], state["R_inv"][mask], state["alpha"][mask]
        noise, se2, inv_l2 = (
            state["noise"][mask],
            state["se2"][mask],
            state["inv_l2"][mask],
        )
        sums, aa, tr_inv = state["sums"][mask], state["aa"][mask], state["tr_inv"][mask]
        k = Kf.shape[0]
        s_all, s_lin, s_quad = sums[:, 0], sums[:, 1 : 1 + d], sums[:, 1 + d :]
        H = np.zeros((k, p, p))
        H[:, 0, 0] = 2.0 * s_all
        H[:, 1, 1] = 2.0 * se2 * (aa - tr_inv)
        H[:, 0, 2:] = H[:, 2:, 0] = inv_l2 * s_lin
        for q, (a, b) in enumerate(self.pairs):
            value = 0.5 * inv_l2[:, a] * inv_l2[:, b] * s_quad[:, q]
            H[:, 2 + a, 2 + b] = H[:, 2 + b, 2 + a] = value
            if a == b:
                H[:, 2 + a, 2 + a] -= inv_l2[:, a] * s_lin[:, a]
        G = Kf[:, None] * self.D[None]  # Kf o D_l, (k, d, n, n)
        V = np.empty((k, p, n))
        V[:, 0] = 2.0 * np.matmul(Kf, alpha[:, :, None])[:, :, 0]
        V[:, 1] = 2.0 * se2[:, None] * alpha
        V[:, 2:] = inv_l2[:, :, None] * np.matmul(G, alpha[:, None, :, None])[..., 0]
        H -= np.matmul(V, np.matmul(R_inv, V.transpose(0, 2, 1)))
        B = np.matmul(R_inv[:, None], G)  # R^-1 (Kf o D_l)
        fro = np.einsum("kij,kij->k", R_inv, R_inv)
        tr_B = np.trace(B, axis1=2, axis2=3)
        tr_inv_B = np.einsum("klij,kij->kl", B, R_inv)
        T = np.empty((k, p, p))
        T[:, 0, 0] = 4.0 * (n - 2.0 * noise * tr_inv + noise**2 * fro)
        T[:, 0, 1] = T[:, 1, 0] = 4.0 * se2 * (tr_inv - noise * fro)
        T[:, 1, 1] = 4.0 * se2**2 * fro
        T[:, 0, 2:] = T[:, 2:, 0] = 2.0 * inv_l2 * (tr_B - noise[:, None] * tr_inv_B)
        T[:, 1, 2:] = T[:, 2:, 1] = 2.0 * (se2[:, None] * inv_l2) * tr_inv_B
        T[:, 2:, 2:] = np.einsum("kaij,kbji->kab", B, B) * (
            inv_l2[:, :, None] * inv_l2[:, None, :]
        )
        H += 0.5 * T
        return 0.5 * (H + H.transpose(0, 2, 1))


def _feature_groups(m, n_jobs):
    """Contiguous groups of the ``m`` features, one per worker of the active backend.

    ``effective_n_jobs`` reads the active joblib backend (``parallel_backend``
    / ``parallel_config``), so ``n_jobs=None`` is one group (serial) outside
    such a context and the context's worker count inside it.
    """
    n_groups = max(1, min(effective_n_jobs(n_jobs), m))
    return np.array_split(np.arange(m), n_groups)


def _run_groups(function, groups, n_jobs):
    """``[function(g) for g in groups]`` through ``joblib.Parallel`` (threads preferred).

    The work goes to the active joblib backend (threading, loky, dask, or a
    registered custom one); a single group runs in the calling thread. BLAS is
    limited to one thread inside :func:`single_threaded_blas`, which restores
    the previous limits on exit (the many small dense products of these fits gain
    nothing from BLAS threads, which spin and thrash when the cores are
    shared); parallelism comes from the feature groups, whose NumPy and LAPACK
    calls release the GIL.
    """
    with single_threaded_blas():
        if len(groups) == 1:
            return [function(groups[0])]
        return Parallel(n_jobs=n_jobs, prefer="threads")(
            delayed(function)(group) for group in groups
        )


def se_ard_log_marginal_likelihood(
    theta, S, Z, *, jitter=1e-10, eval_gradient=False, eval_hessian=False
):
    """Log marginal likelihood (2.4) of ``m`` independent GPs, with derivatives.

    Parameters
    ----------
    theta : ndarray of shape (m, d + 2)
        ``log(sigma_f, sigma_eps, l_1, ..., l_d)`` for each feature.
    S : ndarray of shape (n, d)
        Training positions, shared by every feature.
    Z : ndarray of shape (n, m)
        Observed features, one column per GP.
    jitter : float, default=1e-10
        Added to the diagonal (scikit-learn's ``alpha``); not differentiated.
    eval_gradient, eval_hessian : bool, default=False
        Also return the gradient ``(m, d + 2)`` and the Hessian
        ``(m, d + 2, d + 2)`` with respect to ``theta``.

    Returns
    -------
    lml : ndarray of shape (m,)
        ``-z^T R^-1 z / 2 - log det R / 2 - n log(2 pi) / 2`` ([1]_ eq. (2.4));
        ``-inf`` where ``R`` is not positive definite.
    grad : ndarray of shape (m, d + 2), optional
        ``0.5 tr((alpha alpha^T - R^-1) dR/dtheta_i)`` ([1]_ eq. (2.5)).
    hess : ndarray of shape (m, d + 2, d + 2), optional
        Exact second derivatives.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    Zt = np.ascontiguousarray(np.asarray(Z, dtype=float).T)
    m, p = theta.shape
    evaluator = _SEARDEvaluator(S, jitter)
    lml = np.empty(m)
    derivatives = eval_gradient or eval_hessian
    grad = np.zeros((m, p)) if derivatives else None
    hess = np.zeros((m, p, p)) if eval_hessian else None
    for j in range(m):
        if not derivatives:
            lml[j] = evaluator.value(theta[j], Zt[j])
            continue
        lml[j], grad[j], H = evaluator(theta[j], Zt[j], eval_hessian)
        if eval_hessian:
            hess[j] = H
    result = (lml,)
    if derivatives:
        result += (grad,)
    if eval_hessian:
        result += (hess,)
    return result[0] if len(result) == 1 else result


def _projected_gradient(x, g, lower, upper):
    """``g`` with the coordinates at a bound whose gradient points out of the box zeroed."""
    span = np.maximum(upper - lower, 1.0)
    at_lower = x <= lower + 1e-10 * span
    at_upper = x >= upper - 1e-10 * span
    bound = (at_lower & (g > 0)) | (at_upper & (g < 0))
    return np.where(bound, 0.0, g), bound


def batched_minimize(
    fun,
    x0,
    lower,
    upper,
    *,
    hessian=True,
    max_iter=100,
    gtol=1e-5,
    ftol=1e-12,
    max_step=2.0,
    max_backtracks=30,
    value=None,
    lazy_hessian=False,
    callback=None,
):
    """Minimise ``b`` independent smooth problems with box bounds in lockstep.

    Each problem has its own iterate, line search and stopping test; one call
    of ``fun`` evaluates every problem still running, so the work is batched
    (the "per-problem optimiser with shared batched evaluation" design).

    Parameters
    ----------
    fun : callable
        ``fun(x, index, need_hessian) -> (f, g, H)`` for the rows ``index`` of
        the batch at points ``x`` of shape ``(len(index), p)``; ``H`` is None
        when ``need_hessian`` is False. Non-finite ``f`` means "infeasible".
    x0 : ndarray of shape (b, p)
        Starting points (clipped into the box).
    lower, upper : ndarray of shape (b, p)
        Bounds.
    hessian : bool, default=True
        Projected Newton with the exact Hessian, made positive definite by
        taking absolute eigenvalues; ``False`` uses per-problem BFGS updates.
    max_iter : int, default=100
    gtol : float, default=1e-5
        Stop a problem when the infinity norm of its projected gradient is below.
    ftol : float, default=1e-12
        Stop a problem when its relative decrease falls below.
    max_step : float, default=2.0
        Largest move of any coordinate in one iteration.
    max_backtracks : int, default=30
    value : callable or None, default=None
        ``value(x, index) -> f``, the objective alone. When given, the line
        search evaluates only ``f`` at the trial points after the first (a
        full step is usually accepted, so the first trial is evaluated with
        ``fun``), and calls ``fun`` once at each point accepted that way.
    lazy_hessian : bool, default=False
        With ``hessian``, ``fun`` receives as ``need_hessian`` a callable
        ``need_hessian(i, f_i, g_i) -> bool`` for row ``i`` of ``x``, to be
        asked once that row's value and gradient are known, and leaves row
        ``i`` of ``H`` unset (any value) where it answers False (``i`` may be
        an integer array of rows, with their values and gradients stacked:
        the answer is then a boolean mask). It answers
        False where the Hessian would not be used: at a trial point the line
        search rejects, and at a point where the problem stops (gradient or
        relative-decrease test). That saves the last Hessian of every problem
        and those of rejected full steps.
    callback : callable or None, default=None
        ``callback(iteration, n_running, n_converged)`` after every iteration
        (progress reports).

    Returns
    -------
    x : ndarray of shape (b, p)
    f : ndarray of shape (b,)
    n_iter : ndarray of shape (b,)
    converged : ndarray of shape (b,) of bool
        Whether the gradient test, the relative-decrease test or a line search
        with no decrease left at working precision stopped the problem (rather
        than ``max_iter`` or a failed line search far from stationarity).

    Notes
    -----
    The active set is the set of coordinates at a bound whose gradient points
    out of the box (Bertsekas' projected Newton method); the step is computed on
    the free coordinates only and the trial point projected onto the box. Armijo
    backtracking is done per problem.
    """
    minimizer = _BatchedMinimizer(
        fun,
        x0,
        lower,
        upper,
        hessian=hessian,
        gtol=gtol,
        ftol=ftol,
        max_step=max_step,
        max_backtracks=max_backtracks,
        value=value,
        lazy_hessian=lazy_hessian,
    )
    return minimizer.run(max_iter, callback)


class _Trial(NamedTuple):
    """The points one line search moved the running problems ``idx`` to."""

    x: np.ndarray
    f: np.ndarray
    g: np.ndarray
    H: np.ndarray
    accepted: np.ndarray  # bool: the Armijo test passed
    value_only: np.ndarray  # bool: accepted on the value alone (no derivatives yet)


class _BatchedMinimizer:
    """The state and the steps of :func:`batched_minimize` (same parameters)."""

    def __init__(
        self,
        fun,
        x0,
        lower,
        upper,
        *,
        hessian,
        gtol,
        ftol,
        max_step,
        max_backtracks,
        value,
        lazy_hessian,
    ):
        self.fun, self.value = fun, value
        self.hessian, self.lazy_hessian = hessian, lazy_hessian
        self.gtol, self.ftol = gtol, ftol
        self.max_step, self.max_backtracks = max_step, max_backtracks
        self.lower = np.asarray(lower, dtype=float)
        self.upper = np.asarray(upper, dtype=float)
        self.x = np.clip(np.asarray(x0, dtype=float), self.lower, self.upper)
        b, p = self.x.shape
        f, g, H = fun(
            self.x,
            np.arange(b),
            (lambda i, f_i, g_i: True) if lazy_hessian else hessian,
        )
        self.f = np.asarray(f, dtype=float).copy()
        self.g = np.asarray(g, dtype=float).copy()
        if hessian:
            self.H = np.asarray(H, dtype=float).copy()
        else:
            self.H = np.broadcast_to(np.eye(p), (b, p, p)).copy()  # inverse Hessian
        self.n_iter = np.zeros(b, dtype=int)
        self.converged = np.zeros(b, dtype=bool)
        self.running = np.isfinite(self.f)
        self.eye = np.eye(p)

    def _stops_at(self, rows, x_new, f_old, f_new, g_new):
        """Whether the problems ``rows`` stop at ``x_new`` (as the tests of ``run``)."""
        pg_new, _ = _projected_gradient(
            x_new, g_new, self.lower[rows], self.upper[rows]
        )
        rel = np.abs(f_old - f_new) <= self.ftol * np.maximum(
            np.maximum(np.abs(f_old), np.abs(f_new)), 1.0
        )
        return (np.max(np.abs(pg_new), axis=-1) < self.gtol) | rel

    def _need_hessian(self, rows, x_new, armijo=None):
        """``fun``'s ``need_hessian`` argument at ``x_new`` for the problems ``rows``.

        With ``lazy_hessian``, a predicate: accepted (Armijo) and not where
        they stop. ``i`` is a row of ``x_new`` (with its ``f_i`` and ``g_i``),
        or an integer array of rows (with theirs): the answer is a bool, or a
        mask. Otherwise ``hessian``.
        """
        if not self.lazy_hessian:
            return self.hessian

        def need_hessian(i, f_i, g_i):
            i = np.asarray(i)
            f_i = np.asarray(f_i, dtype=float)
            need = ~self._stops_at(
                rows[i], x_new[i], self.f[rows[i]], f_i, np.asarray(g_i)
            )
            if armijo is not None:
                need &= np.isfinite(f_i) & (f_i <= armijo[i])
            return need

        return need_hessian

    def _direction(self, idx, gi, free):
        """The (projected) Newton or quasi-Newton step of the problems ``idx``."""
        mask2 = free[:, :, None] & free[:, None, :]
        if self.hessian:
            Hi = (
                np.where(mask2, self.H[idx], 0.0)
                + np.where(~free, 1.0, 0.0)[:, :, None] * self.eye
            )
            w, U = np.linalg.eigh(Hi)
            scale = np.maximum(np.max(np.abs(w), axis=1, keepdims=True), 1.0)
            w = np.maximum(np.abs(w), 1e-8 * scale)
            step = -np.einsum("bij,bj->bi", U, np.einsum("bji,bj->bi", U, gi) / w)
        else:
            Hi = np.where(mask2, self.H[idx], 0.0)
            step = -np.einsum("bij,bj->bi", Hi, gi)
        step[~free] = 0.0
        descent = np.einsum("bi,bi->b", step, gi)
        bad = ~(descent < 0) | ~np.all(np.isfinite(step), axis=1)
        step[bad] = -gi[bad]
        big = np.max(np.abs(step), axis=1)
        step *= np.minimum(1.0, self.max_step / np.maximum(big, 1e-300))[:, None]
        return step

    def _line_search(self, idx, step):
        """Armijo backtracking along ``step``, per problem."""
        x, f, g, lower, upper = self.x, self.f, self.g, self.lower, self.upper
        t = np.ones(idx.size)
        pending = np.arange(idx.size)
        trial = _Trial(
            x[idx].copy(),
            f[idx].copy(),
            g[idx].copy(),
            self.H[idx].copy(),
            np.zeros(idx.size, dtype=bool),
            np.zeros(idx.size, dtype=bool),
        )
        for _bt in range(self.max_backtracks):
            rows = idx[pending]
            x_try = np.clip(
                x[rows] + t[pending, None] * step[pending], lower[rows], upper[rows]
            )
            armijo = f[rows] + 1e-4 * np.einsum("bi,bi->b", g[rows], x_try - x[rows])
            cheap = self.value is not None and _bt > 0
            if cheap:
                f_try = np.asarray(self.value(x_try, rows), dtype=float)
            else:
                need = self._need_hessian(rows, x_try, armijo)
                f_try, g_try, H_try = self.fun(x_try, rows, need)
            ok = np.isfinite(f_try) & (f_try <= armijo)
            acc = pending[ok]
            trial.x[acc] = x_try[ok]
            trial.f[acc] = f_try[ok]
            if cheap:
                trial.value_only[acc] = True
            else:
                trial.g[acc] = g_try[ok]
                if self.hessian:
                    trial.H[acc] = H_try[ok]
            trial.accepted[acc] = True
            pending = pending[~ok]
            if pending.size == 0:
                break
            t[pending] *= 0.5
        late = np.flatnonzero(trial.value_only)
        if late.size:  # derivatives at the points accepted on their value alone
            rows, x_late = idx[late], trial.x[late]
            f_late, g_late, H_late = self.fun(
                x_late, rows, self._need_hessian(rows, x_late)
            )
            trial.f[late], trial.g[late] = f_late, g_late
            if self.hessian:
                trial.H[late] = H_late
        return trial

    def _bfgs_update(self, idx, trial):
        """BFGS update of the inverse Hessians at the accepted points, in ``trial.H``."""
        eye = self.eye
        s = trial.x - self.x[idx]
        y = trial.g - self.g[idx]
        sy = np.einsum("bi,bi->b", s, y)
        upd = trial.accepted & (
            sy > 1e-12 * np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1)
        )
        if np.any(upd):
            Hu = trial.H[upd]
            su, yu, rho = s[upd], y[upd], 1.0 / sy[upd]
            first = self.n_iter[idx[upd]] == 0
            if np.any(first):  # scale the initial inverse Hessian
                gamma = sy[upd][first] / np.einsum("bi,bi->b", yu[first], yu[first])
                Hu[first] = gamma[:, None, None] * eye
            Vm = eye - rho[:, None, None] * su[:, :, None] * yu[:, None, :]
            Hu = np.matmul(np.matmul(Vm, Hu), Vm.transpose(0, 2, 1))
            Hu += rho[:, None, None] * su[:, :, None] * su[:, None, :]
            trial.H[upd] = Hu

    def _advance(self, idx, trial, descent):
        """Move the problems ``idx`` to ``trial`` and apply the stopping tests."""
        f = self.f
        # problems whose line search failed are stationary to working precision
        stalled = ~trial.accepted
        rel = np.abs(f[idx] - trial.f) <= self.ftol * np.maximum(
            np.maximum(np.abs(f[idx]), np.abs(trial.f)), 1.0
        )
        self.x[idx], f[idx], self.g[idx], self.H[idx] = (
            trial.x,
            trial.f,
            trial.g,
            trial.H,
        )
        self.n_iter[idx] += 1
        finished = stalled | (rel & trial.accepted)
        # no decrease left at working precision: a stationary point in f
        flat = np.abs(descent) <= 1e-10 * np.maximum(np.abs(f[idx]), 1.0)
        self.converged[idx[(rel & trial.accepted) | (stalled & flat)]] = True
        self.running[idx[finished]] = False

    def run(self, max_iter, callback=None):
        """Iterate; returns ``x, f, n_iter, converged`` as :func:`batched_minimize`."""
        for _ in range(max_iter):
            pg, bound = _projected_gradient(self.x, self.g, self.lower, self.upper)
            done = np.max(np.abs(pg), axis=1) < self.gtol
            self.converged |= done & self.running
            self.running &= ~done
            idx = np.flatnonzero(self.running)
            if idx.size == 0:
                break
            gi = pg[idx]
            step = self._direction(idx, gi, ~bound[idx])
            descent = np.einsum("bi,bi->b", step, gi)
            trial = self._line_search(idx, step)
            if not self.hessian:
                self._bfgs_update(idx, trial)
            self._advance(idx, trial, descent)
            if callback is not None:
                callback(
                    int(self.n_iter.max()),
                    int(self.running.sum()),
                    int(self.converged.sum()),
                )
        # final gradient test for problems stopped by ftol/stalling
        pg, _ = _projected_gradient(self.x, self.g, self.lower, self.upper)
        self.converged |= np.max(np.abs(pg), axis=1) < self.gtol
        return self.x, self.f, self.n_iter, self.converged


def fit_se_ard(
    S,
    Z,
    theta0,
    lower,
    upper,
    *,
    jitter=1e-10,
    max_iter=100,
    gtol=1e-5,
    n_jobs=None,
    verbose=0,
    extra_starts=None,
    extra_needed=None,
    report=None,
):
    """Type-II maximum likelihood (2.5) for every feature, from several starts.

    Parameters
    ----------
    S : ndarray of shape (n, d)
    Z : ndarray of shape (n, m)
    theta0 : ndarray of shape (r, m, d + 2)
        ``r`` starting points per feature (log hyperparameters).
    lower, upper : ndarray of shape (m, d + 2)
        Bounds on the log hyperparameters.
    n_jobs : int or None, default=None
        Workers of ``joblib.Parallel(prefer="threads")``, each optimising one
        contiguous group of features (joblib's convention: None is 1 unless a
        ``parallel_backend`` context sets it, -1 all cores). The features'
        problems are independent, so the result does not depend on ``n_jobs``.
    verbose : int, default=0
        Progress through the ``"sklearn_predmodels"`` logger (see
        :mod:`sklearn_predmodels.utils._progress`).
    extra_starts : ndarray of shape (r2, m, d + 2) or None, default=None
        Starts of a second round, run after the ``theta0`` runs (in lockstep
        among themselves) for the features where ``extra_needed`` says so.
    extra_needed : callable or None, default=None
        ``extra_needed(theta, extra) -> mask (k,)`` from the best optima
        ``theta`` (k, d + 2) of the first round and ``extra`` (r2, k, d + 2).
        Of those features, only the ones whose best extra start has a log
        marginal likelihood within ``RERUN_MARGIN`` nats of the first round's
        optimum (or above it) run the second round.
    report : ThrottledReporter or None, default=None
        Where the progress lines go (shared by the feature groups); None makes
        one from ``verbose``.

    Returns
    -------
    theta : ndarray of shape (m, d + 2)
        The best optimum over the starts, per feature.
    lml : ndarray of shape (m,)
    n_iter : ndarray of shape (m,)
        Newton iterations of the retained start.
    converged : ndarray of shape (m,) of bool
    """
    theta0 = np.asarray(theta0, dtype=float)
    m = theta0.shape[1]
    groups = _feature_groups(m, n_jobs)
    report = as_reporter(report, verbose)

    def fit_group(cols):
        search = _GroupSearch(
            S,
            Z[:, cols],
            lower[cols],
            upper[cols],
            jitter=jitter,
            max_iter=max_iter,
            gtol=gtol,
            report=report,
            label=(
                f"features {cols[0]}-{cols[-1]}" if len(groups) > 1 else "all features"
            ),
        )
        return search.fit(
            theta0[:, cols],
            None if extra_starts is None else extra_starts[:, cols],
            extra_needed,
        )

    results = _run_groups(fit_group, groups, n_jobs)
    return tuple(np.concatenate(parts) for parts in zip(*results))


class _RunResult(NamedTuple):
    """The best start per feature of one round of :class:`_GroupSearch`."""

    theta: np.ndarray  # (k, p) optimum
    f: np.ndarray  # (k,) negative log marginal likelihood there
    n_iter: np.ndarray  # (k,) Newton iterations
    converged: np.ndarray  # (k,) bool


class _GroupSearch:
    """:func:`fit_se_ard` for one group of features, in the calling thread.

    Progress (``"sklearn_predmodels"`` logger, through ``report``):
    ``verbose >= 2`` one line per Newton iteration (runs, i.e. (start,
    feature) pairs, converged and still running) and one when the group is
    done (GPs whose retained start converged), ``verbose >= 3`` also one per
    batched evaluation; at ``verbose=1`` the iteration line at most every
    ``report.interval`` seconds.
    """

    def __init__(self, S, Z, lower, upper, *, jitter, max_iter, gtol, report, label):
        self.Zt = np.ascontiguousarray(Z.T)
        self.lower, self.upper = lower, upper
        self.max_iter, self.gtol = max_iter, gtol
        self.report, self.label = report, label
        self.evaluator = _SEARDEvaluator(S, jitter)
        self.batched = (
            _BatchedSEARDEvaluator(S, jitter)
            if S.shape[0] <= BATCH_MAX_SAMPLES
            else None
        )
        self.calls = 0  # evaluations, for the progress lines
        self.iterations = 0  # Newton iterations over both rounds
        # the run in progress: row i of its batch is feature feat[i]
        self.feat = None
        self._offset, self._n_runs, self._n_gps, self._n_starts = 0, 0, 0, 0

    def _progress(self, iteration, n_running, n_converged):
        """``batched_minimize``'s callback: one line per iteration (throttled at 1)."""
        self.iterations = self._offset + iteration

        def line():
            return (
                f"{self.label}: iteration {self.iterations}, {n_converged} of "
                f"{self._n_runs} runs ({self._n_gps} GPs x {self._n_starts} "
                f"starts) converged, {n_running} running"
            )

        if self.report.enabled(2):
            self.report(line(), 2)
        else:
            self.report.throttled(line)

    def _evaluated(self, index):
        if self.report.enabled(3):
            self.report(
                f"{self.label}: evaluation {self.calls}, {index.size} GPs evaluated", 3
            )

    def _fun(self, x, index, need_hessian):
        """Negative log marginal likelihood, gradient and (lazily) Hessian."""
        self.calls += 1
        if self.batched is not None:
            lml, grad, hess = self.batched(x, self.Zt[self.feat[index]], need_hessian)
            self._evaluated(index)
            return -lml, -grad, -hess
        p = x.shape[1]
        f = np.empty(index.size)
        g = np.empty((index.size, p))
        # need_hessian is batched_minimize's lazy predicate: the Hessian
        # only where the Newton step will use it, from the work arrays
        Hs = np.empty((index.size, p, p))
        for i, row in enumerate(index):
            lml, grad, _ = self.evaluator(x[i], self.Zt[self.feat[row]], False)
            f[i], g[i] = -lml, -grad
            if np.isfinite(lml) and need_hessian(i, f[i], g[i]):
                Hs[i] = -self.evaluator.hessian()
        self._evaluated(index)
        return f, g, Hs

    def _value(self, x, index):
        """Negative log marginal likelihood alone (the line search's trials)."""
        if self.batched is not None:
            return -self.batched.value(x, self.Zt[self.feat[index]])
        return np.array(
            [
                -self.evaluator.value(x[i], self.Zt[self.feat[row]])
                for i, row in enumerate(index)
            ]
        )

    def run(self, starts, cols):
        """Newton from ``starts`` (r, k, p) for the features ``cols`` (k,)."""
        r, k, p = starts.shape
        # the batch is (start, feature) pairs flattened; row i is feature i % k
        self.feat = np.tile(cols, r)
        self._offset = self.iterations
        self._n_runs, self._n_gps, self._n_starts = r * k, k, r
        x, f, n_iter, conv = batched_minimize(
            self._fun,
            starts.reshape(r * k, p),
            np.tile(self.lower[cols], (r, 1)),
            np.tile(self.upper[cols], (r, 1)),
            hessian=True,
            max_iter=self.max_iter,
            gtol=self.gtol,
            # stop crawling along flat ridges (sigma_f vs sigma_eps) once the
            # relative decrease is negligible; L-BFGS-B's default is 2.2e-9
            ftol=1e-10,
            value=self._value,
            lazy_hessian=True,
            callback=self._progress if self.report.enabled(1) else None,
        )
        self.iterations = self._offset + int(n_iter.max(initial=0))
        f = np.where(np.isfinite(f), f, np.inf).reshape(r, k)
        best = np.argmin(f, axis=0)
        j = np.arange(k)
        return _RunResult(
            x.reshape(r, k, p)[best, j],
            f[best, j],
            n_iter.reshape(r, k)[best, j],
            conv.reshape(r, k)[best, j],
        )

    def _second_round(self, first, extra_starts, extra_needed):
        """The features that run from the extra starts: where ``extra_needed``
        says so and the best extra start is not already far below the optimum
        found (one Cholesky each): from more than ``RERUN_MARGIN`` nats below,
        a run rarely climbs past it."""
        cols = np.flatnonzero(extra_needed(first.theta, extra_starts))
        if not cols.size:
            return cols
        if self.batched is not None:
            start_f = np.array(
                [
                    -self.batched.value(extra[cols], self.Zt[cols])
                    for extra in extra_starts
                ]
            ).min(axis=0)
        else:
            start_f = np.array(
                [
                    [
                        -self.evaluator.value(extra_starts[i, c], self.Zt[c])
                        for c in cols
                    ]
                    for i in range(extra_starts.shape[0])
                ]
            ).min(axis=0)
        return cols[start_f < first.f[cols] + RERUN_MARGIN]

    def fit(self, theta0, extra_starts=None, extra_needed=None):
        """Both rounds: ``theta, lml, n_iter, converged`` of the group's features."""
        m = theta0.shape[1]
        theta, f, n_iter, converged = first = self.run(theta0, np.arange(m))
        if extra_starts is not None:
            cols = self._second_round(first, extra_starts, extra_needed)
            if cols.size:
                more = self.run(extra_starts[:, cols], cols)
                better = more.f < f[cols]
                for kept, new in zip((theta, f, n_iter, converged), more):
                    kept[cols[better]] = new[better]
        self.report(
            f"{self.label}: done after {self.iterations} iterations, "
            f"{int(converged.sum())} of {m} GPs converged",
            2,
        )
        return theta, -f, n_iter, converged


def factorize_se_ard(theta, S, Z, *, jitter=1e-10, report=None):
    """Cholesky factors of every feature's ``R`` and its log marginal likelihood (2.4).

    Feature by feature in the calling thread, BLAS single-threaded (see
    :func:`single_threaded_blas`), each factor written straight into ``L``.

    Parameters
    ----------
    theta : ndarray of shape (m, d + 2)
    S : ndarray of shape (n, d)
    Z : ndarray of shape (n, m)
    jitter : float, default=1e-10
    report : ThrottledReporter or None, default=None
        Receives a throttled progress line (features factorised so far).

    Returns
    -------
    L : ndarray of shape (m, n, n)
        Lower Cholesky factors of ``R`` (NaN where ``R`` is not positive definite).
    alpha : ndarray of shape (m, n)
        ``R^-1 z``.
    ok : ndarray of shape (m,) of bool
        Whether ``R`` is positive definite.
    lml : ndarray of shape (m,)
        ``-z^T alpha / 2 - sum(log diag L) - n log(2 pi) / 2`` ([1]_ eq. (2.4)),
        ``-inf`` where not positive definite.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    Zt = np.ascontiguousarray(np.asarray(Z, dtype=float).T)
    m = theta.shape[0]
    n = S.shape[0]
    # only the kernel exponent's rows of the distance stack are needed
    evaluator = _SEARDEvaluator(S, jitter, n_sums=S.shape[1] + 1)
    L = np.empty((m, n, n))
    alpha = np.full((m, n), np.nan)
    ok = np.zeros(m, dtype=bool)
    lml = np.full(m, -np.inf)
    with single_threaded_blas():
        for j in range(m):
            factor, _ = evaluator._factorise(theta[j])
            if factor is None:
                L[j] = np.nan
                continue
            L[j] = factor
            alpha[j], _ = lapack.dpotrs(factor, Zt[j], lower=1)
            logdet = 2.0 * np.log(np.diagonal(factor)).sum()
            lml[j] = -0.5 * (Zt[j] @ alpha[j]) - 0.5 * logdet - 0.5 * n * LOG_2PI
            ok[j] = True
            if report is not None:
                report.throttled(
                    lambda j=j: f"factorised {j + 1} of {m} GPs on {n} positions"
                )
    return L, alpha, ok, lml


class _MeanVarMaps:
    """:func:`se_ard_predict`: feature by feature, in reused buffers.

    For each feature and block of positions the cross-covariance ``C^T``
    (n, q_block) is written into one reused buffer, ``mean = alpha^T C^T`` is a
    matrix-vector product and ``V = L^-1 C^T`` a matrix product with the
    explicit ``L^-1`` (BLAS runs it faster than the triangular solve) into a
    second buffer. Reusing the buffers matters as much as the arithmetic:
    fresh arrays of this size pay a page fault per 4 KiB.
    """

    def __init__(self, theta, S, L, alpha, S_new, axes, report=None):
        self.theta, self.S, self.L, self.alpha = theta, S, L, alpha
        self.axes, self.report = axes, report
        n, d = S.shape
        self.n, self.d = n, d
        if axes is not None:
            sizes = [a.size for a in axes]
            self.q = int(np.prod(sizes))
            self.inner = self.q // sizes[0]  # positions per value of the first axis
            step = max(1, (_CHUNK_BYTES // (8 * n)) // self.inner)
            self.blocks = [
                (start * self.inner, min(start + step, sizes[0]) * self.inner)
                for start in range(0, sizes[0], step)
            ]
            # per-dimension squared differences, transposed: (n, n_l)
            self.D_axes = [
                (S[:, j, None] - a[None, :]) ** 2 for j, a in enumerate(axes)
            ]
        else:
            self.q = S_new.shape[0]
            self.inner = None
            step = max(1, _CHUNK_BYTES // (8 * n))
            self.blocks = [
                (start, min(start + step, self.q)) for start in range(0, self.q, step)
            ]
            with np.errstate(over="ignore"):  # far positions: kernel 0, exactly
                self.D_new = np.moveaxis(
                    (S[:, None, :] - S_new[None, :, :]) ** 2, -1, 0
                )
        self.width = max(hi - lo for lo, hi in self.blocks)

    def maps_of(self, features):
        """Mean and variance maps of ``features``, returned (not written in
        place) so that a backend running tasks in other processes works."""
        n = self.n
        mean = np.empty((len(features), self.q))
        var = np.empty((len(features), self.q))
        if n <= BATCH_MAX_SAMPLES:
            # few positions: blocks of features at once (per-feature calls
            # would cost more in interpreter overhead than in arithmetic)
            step = max(1, _CHUNK_BYTES // (8 * n * self.width))
            for lo in range(0, len(features), step):
                block = np.asarray(features[lo : lo + step])
                for b_lo, b_hi in self.blocks:
                    cut = slice(lo, lo + block.size)
                    self._block_maps(block, b_lo, b_hi, mean[cut], var[cut])
                self._progress(features, lo + block.size)
            return mean, var
        Ct_buffer = np.empty(n * self.width)
        V_buffer = np.empty(n * self.width)
        for i, j in enumerate(features):
            self._feature_maps(j, Ct_buffer, V_buffer, mean[i], var[i])
            self._progress(features, i + 1)
        return mean, var

    def _progress(self, features, done):
        if self.report is not None:
            self.report.throttled(
                lambda: (
                    f"predictive maps of features {features[0]}-{features[-1]}: "
                    f"{done} of {len(features)} done"
                )
            )

    def _block_maps(self, features, lo, hi, mean, var):
        """The maps of a block of features at the positions ``lo:hi`` (batched)."""
        theta, n, inner = self.theta, self.n, self.inner
        sf2 = np.exp(2.0 * theta[features, 0])
        coef = -0.5 * np.exp(-2.0 * theta[features, 2:])  # (k, d)
        if self.axes is not None:
            # the Cartesian product of the per-axis factors, the last axis last
            Ct = np.ones((features.size, n, 1))
            for j, D_l in enumerate(self.D_axes):
                if j == 0:
                    D_l = D_l[:, lo // inner : hi // inner]
                E = np.exp(coef[:, j, None, None] * D_l[None])
                Ct = (Ct[:, :, :, None] * E[:, :, None, :]).reshape(
                    features.size, n, -1
                )
        else:
            Ct = np.exp(np.einsum("kd,dnq->knq", coef, self.D_new[:, :, lo:hi]))
        Ct *= sf2[:, None, None]
        L_inv = np.linalg.inv(self.L[features])
        mean[:, lo:hi] = np.matmul(self.alpha[features, None, :], Ct)[:, 0]
        V = np.matmul(L_inv, Ct)
        var[:, lo:hi] = sf2[:, None] - np.einsum("knq,knq->kq", V, V)

    def _feature_maps(self, j, Ct_buffer, V_buffer, mean_j, var_j):
        """The maps of feature ``j``, block by block of positions, in the buffers."""
        n, d = self.n, self.d
        sf2 = np.exp(2.0 * self.theta[j, 0])
        coef = -0.5 * np.exp(-2.0 * self.theta[j, 2:])
        L_inv, _ = lapack.dtrtri(self.L[j].T, lower=0)  # (L^T)^-1, F-order upper
        L_inv = L_inv.T  # L^-1, C-order lower
        if self.axes is not None:
            E = [np.exp(c * D_l) for c, D_l in zip(coef, self.D_axes)]  # (n, n_l)
            E[0] *= sf2
        for lo, hi in self.blocks:
            Ct = Ct_buffer[: n * (hi - lo)].reshape(n, hi - lo)
            V = V_buffer[: n * (hi - lo)].reshape(n, hi - lo)
            if self.axes is not None:
                inner = self.inner
                first = E[0][:, lo // inner : hi // inner]
                if d == 1:
                    Ct[...] = first
                else:  # Cartesian product, the last factor broadcast last
                    rest = E[1]
                    for El in E[2:]:
                        rest = (rest[:, :, None] * El[:, None, :]).reshape(n, -1)
                    np.multiply(
                        first[:, :, None],
                        rest[:, None, :],
                        out=Ct.reshape(n, -1, inner),
                    )
            else:
                np.dot(coef, self.D_new[:, :, lo:hi].reshape(d, -1), out=Ct.reshape(-1))
                np.exp(Ct, out=Ct)
                Ct *= sf2
            np.dot(self.alpha[j], Ct, out=mean_j[lo:hi])
            np.matmul(L_inv, Ct, out=V)
            var_j[lo:hi] = sf2 - np.einsum("nq,nq->q", V, V)


def _mean_var_maps(theta, S, L, alpha, S_new, axes, n_jobs=None, report=None):
    """:func:`se_ard_predict` through :class:`_MeanVarMaps`, groups of features in parallel."""
    maps = _MeanVarMaps(theta, S, L, alpha, S_new, axes, report)
    # as in fit_se_ard: groups of features through joblib, BLAS single-threaded
    # (many mid-sized products; OpenBLAS threads spinning between calls cost
    # more than they gain on few cores)
    parts = _run_groups(maps.maps_of, _feature_groups(theta.shape[0], n_jobs), n_jobs)
    mean = np.concatenate([part[0] for part in parts])
    var = np.concatenate([part[1] for part in parts])
    np.maximum(var, 0.0, out=var)
    return mean, var


def se_ard_predict(
    theta, S, L, alpha, S_new=None, *, axes=None, n_jobs=None, report=None
):
    """Predictive mean and latent variance (2.6) of every feature at new positions.

    Parameters
    ----------
    theta : ndarray of shape (m, d + 2)
    S : ndarray of shape (n, d)
        Training positions.
    L, alpha : ndarrays of shape (m, n, n) and (m, n)
        From :func:`factorize_se_ard`.
    S_new : ndarray of shape (q, d) or None
        Positions; or None with ``axes``.
    axes : list of d 1-D arrays or None, default=None
        The positions are the Cartesian product of the axes (``"ij"`` order).
        The SE kernel factorises over dimensions, so the covariances are
        products of ``d`` small factors: ``sum(len(a))`` exponentials per
        training point instead of ``prod(len(a))``.
    n_jobs : int or None, default=None
        Workers over groups of features (``joblib.Parallel``, threads
        preferred; joblib's convention).
    report : ThrottledReporter or None, default=None
        Receives throttled progress lines (features mapped so far).

    Returns
    -------
    mean : ndarray of shape (m, q)
        ``C^T R^-1 z`` ([1]_ eq. (2.6)).
    var : ndarray of shape (m, q)
        ``sigma_f^2 - C^T R^-1 C`` ([1]_ eq. (2.6)), clipped at zero: the variance
        of the latent field, without the observation noise.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    if axes is not None:
        axes = [np.asarray(a, dtype=float).ravel() for a in axes]
    else:
        S_new = np.asarray(S_new, dtype=float)
    return _mean_var_maps(theta, S, L, alpha, S_new, axes, n_jobs, report)


def inverse_covariances(L, features=None):
    """``R^-1`` (k, n, n) of the ``features`` (default all) from their Cholesky factors.

    One triangular inverse and ``lauum`` per feature (``_inverse_from_cholesky``);
    ``features`` indexes ``L`` without copying it.
    """
    features = np.arange(L.shape[0]) if features is None else np.asarray(features)
    n = L.shape[1]
    R_inv = np.empty((features.size, n, n))
    for i, j in enumerate(features):
        _inverse_from_cholesky(np.asfortranarray(L[j]), R_inv[i])
    return R_inv


def field_negative_log_likelihood(
    theta, S, R_inv, alpha, noise, Z_query, s, *, eval_gradient=True
):
    """``-sum_rho L_rho(s)`` (2.10)-(2.11) and its gradient in ``s``, one position per query.

    The objective of the continuous refinement of the grid maximiser.

    Parameters
    ----------
    theta : ndarray of shape (k, d + 2)
        Log hyperparameters of the features used.
    S : ndarray of shape (n, d)
        Training positions.
    R_inv, alpha : ndarrays of shape (k, n, n) and (k, n)
        ``R^-1`` (:func:`inverse_covariances`) and ``R^-1 z`` of each feature.
    noise : ndarray of shape (k,)
        ``sigma_eps^2`` (plus jitter) of each feature.
    Z_query : ndarray of shape (q, k)
        The queries' features.
    s : ndarray of shape (q, d)
        One candidate position per query.
    eval_gradient : bool, default=True

    Returns
    -------
    f : ndarray of shape (q,)
    grad : ndarray of shape (q, d), only with ``eval_gradient``

    Notes
    -----
    With ``c = c(s)`` the cross-covariances, ``mu = c^T alpha`` and
    ``sigma^2 = sigma_f^2 - c^T R^-1 c`` (2.6), so
    ``d mu / d s_l = -(1/l_l^2) sum_i c_i alpha_i (s_l - s_il)`` and
    ``d sigma^2 / d s_l = (2/l_l^2) sum_i c_i (R^-1 c)_i (s_l - s_il)``: one
    batched product ``c^T R^-1`` per evaluation, no triangular solves.
    """
    q, d = s.shape
    sf2 = np.exp(2.0 * theta[:, 0])
    inv_l2 = np.exp(-2.0 * theta[:, 2:])  # (k, d)
    diff = s[:, None, :] - S[None, :, :]  # (q, n, d)
    n = S.shape[0]
    expo = (inv_l2 @ (diff**2).reshape(q * n, d).T).reshape(-1, q, n)
    C = np.exp(-0.5 * expo)
    C *= sf2[:, None, None]  # (k, q, n)
    mean = np.matmul(C, alpha[:, :, None])[:, :, 0]  # (k, q)
    U = np.matmul(C, R_inv)  # rows c^T R^-1
    var = np.maximum(sf2[:, None] - np.einsum("kqn,kqn->kq", U, C), 0.0)
    v = var + noise[:, None]
    r = Z_query.T - mean
    f = 0.5 * np.sum(r**2 / v + np.log(v) + LOG_2PI, axis=0)
    if not eval_gradient:
        return f
    # df/ds = sum_rho [ -r/v dmu + 0.5 (1/v - r^2/v^2) dsigma^2 ]
    coef_m = -r / v
    coef_v = 0.5 * (1.0 / v - r**2 / v**2)
    W = U
    W *= 2.0 * coef_v[:, :, None]
    W -= coef_m[:, :, None] * alpha[:, None, :]
    W *= C
    P = np.matmul(W.transpose(1, 0, 2), diff)  # (q, k, d)
    grad = np.einsum("qkd,kd->qd", P, inv_l2)
    return f, grad


def field_log_likelihood(Z_new, mean, total_var):
    """The summed log-likelihood (2.10)-(2.11) of queries over candidate positions.

    Parameters
    ----------
    Z_new : ndarray of shape (n_new, k)
        Observed features of the queries (the selected features only).
    mean, total_var : ndarrays of shape (k, n_grid)
        Predictive mean and total variance ``sigma_eps^2 + sigma^2(s)`` of each
        feature at each candidate position.

    Returns
    -------
    ll : ndarray of shape (n_new, n_grid)
        ``sum_rho L_rho(s)`` ([1]_ eqs. (2.10)-(2.11)).

    Notes
    -----
    Expanding the square, ``sum_rho (z_rho - mu_rho)^2 / v_rho
    = (z**2) @ (1/v) - 2 z @ (mu/v) + sum_rho mu_rho^2 / v_rho``: two matrix
    products and a constant row, no loop over queries or features.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    Z_new = np.asarray(Z_new, dtype=float)
    prec = 1.0 / total_var
    mp = mean * prec
    const = np.sum(mean * mp + np.log(total_var), axis=0) + mean.shape[0] * LOG_2PI
    return -0.5 * ((Z_new**2) @ prec - 2.0 * (Z_new @ mp) + const[None, :])
