"""Batched squared-exponential ARD Gaussian processes, one per feature (seed ch. 2).

Pure numerical functions on arrays, used by
:class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer`. Every function
works on ``m`` independent scalar GPs at once (one per feature, seed section 2.2):
the covariance matrices are stacked as ``(m, n, n)`` and processed in chunks of
features so memory stays bounded.

Parametrisation. The hyperparameters of feature ``rho`` are
``(sigma_f, sigma_eps, l_1, ..., l_d)`` (seed eqs. (2.2)-(2.3)); the optimiser
works on ``theta = log(sigma_f, sigma_eps, l_1, ..., l_d)``, one row per feature.
The covariance of the noisy observations is

``R = sigma_f**2 * exp(-0.5 * sum_l (s_l - s'_l)**2 / l_l**2) + (sigma_eps**2 + jitter) I``

(seed eqs. (2.2)-(2.3)); ``jitter`` plays the role of scikit-learn's ``alpha``.
"""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from joblib import effective_n_jobs
from scipy.linalg import lapack, solve_triangular
from threadpoolctl import threadpool_limits

LOG_2PI = np.log(2.0 * np.pi)
# bytes of scratch memory one chunk of features may use. Kept well below glibc's
# largest mmap threshold (32 MiB): larger arrays are mapped afresh at every
# allocation, and their first-touch page faults cost more than the arithmetic
# (measured in fresh processes: 128 GP fits on 200 positions, 8.0-8.9 s with 64 MiB
# chunks, 7.2-7.4 s with 8 MiB).
_CHUNK_BYTES = 8 * 2**20


def _feature_chunks(n_features, per_feature_bytes, max_bytes=_CHUNK_BYTES):
    """Slices over features so that one chunk uses about ``max_bytes``."""
    step = int(max(1, min(n_features, max_bytes // max(per_feature_bytes, 1))))
    return [
        slice(start, min(start + step, n_features))
        for start in range(0, n_features, step)
    ]


def squared_differences(S1, S2):
    """Per-dimension squared differences ``(d, n1, n2)`` of two position sets."""
    S1 = np.asarray(S1, dtype=float)
    S2 = np.asarray(S2, dtype=float)
    return (S1.T[:, :, None] - S2.T[:, None, :]) ** 2


def _cholesky_inverse(K):
    """Cholesky factors, inverses and a success mask of a stack ``(k, n, n)``.

    Uses LAPACK ``potrf``/``potri`` matrix by matrix (faster than numpy's
    batched routines for the sizes met here). Matrices that are not positive
    definite are flagged in ``ok`` and left as NaN.
    """
    k, n, _ = K.shape
    L = np.empty_like(K)
    K_inv = np.empty_like(K)
    ok = np.ones(k, dtype=bool)
    lower = np.tril_indices(n, -1)
    for j in range(k):
        c, info = lapack.dpotrf(K[j], lower=1, clean=1)
        if info != 0:
            ok[j] = False
            L[j] = np.nan
            K_inv[j] = np.nan
            continue
        L[j] = c
        inv, info = lapack.dpotri(c, lower=1)
        if info != 0:  # pragma: no cover - potri after a successful potrf
            ok[j] = False
            K_inv[j] = np.nan
            continue
        inv[lower[1], lower[0]] = inv[lower]
        K_inv[j] = inv
    return L, K_inv, ok


def _kernel_stack(theta, D, jitter):
    """Signal covariance ``Kf`` (k, n, n), scaled distances and noise variance."""
    sf2 = np.exp(2.0 * theta[:, 0])
    se2 = np.exp(2.0 * theta[:, 1])
    inv_l2 = np.exp(-2.0 * theta[:, 2:])  # (k, d)
    # scaled squared differences per dimension: (k, d, n, n)
    Dl = D[None, :, :, :] * inv_l2[:, :, None, None]
    Kf = sf2[:, None, None] * np.exp(-0.5 * Dl.sum(axis=1))
    return Kf, Dl, sf2, se2 + jitter, se2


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
        ``-z^T R^-1 z / 2 - log det R / 2 - n log(2 pi) / 2`` (seed eq. (2.4));
        ``-inf`` where ``R`` is not positive definite.
    grad : ndarray of shape (m, d + 2), optional
        ``0.5 tr((alpha alpha^T - R^-1) dR/dtheta_i)``.
    hess : ndarray of shape (m, d + 2, d + 2), optional
        Exact second derivatives.
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    Z = np.asarray(Z, dtype=float)
    n, d = S.shape
    m, p = theta.shape
    D = squared_differences(S, S)
    lml = np.empty(m)
    grad = np.zeros((m, p)) if (eval_gradient or eval_hessian) else None
    hess = np.zeros((m, p, p)) if eval_hessian else None
    per_feature = 8 * n * n * (4 + 2 * d + (3 * p if eval_hessian else 0))
    for sl in _feature_chunks(m, per_feature):
        out = _lml_chunk(theta[sl], D, Z[:, sl], jitter, grad is not None, eval_hessian)
        lml[sl] = out[0]
        if grad is not None:
            grad[sl] = out[1]
        if eval_hessian:
            hess[sl] = out[2]
    result = (lml,)
    if eval_gradient or eval_hessian:
        result += (grad,)
    if eval_hessian:
        result += (hess,)
    return result[0] if len(result) == 1 else result


def _lml_chunk(theta, D, Z, jitter, eval_gradient, eval_hessian):
    """:func:`se_ard_log_marginal_likelihood` on one chunk of features."""
    k, p = theta.shape
    d = p - 2
    n = D.shape[1]
    Kf, Dl, sf2, noise, se2 = _kernel_stack(theta, D, jitter)
    K = Kf.copy()
    K[:, np.arange(n), np.arange(n)] += noise[:, None]
    L, K_inv, ok = _cholesky_inverse(K)
    z = Z.T  # (k, n)
    alpha = np.einsum("kij,kj->ki", K_inv, z)
    logdet = 2.0 * np.log(np.abs(np.diagonal(L, axis1=1, axis2=2))).sum(axis=1)
    lml = -0.5 * np.einsum("ki,ki->k", z, alpha) - 0.5 * logdet - 0.5 * n * LOG_2PI
    lml[~ok] = -np.inf
    if not (eval_gradient or eval_hessian):
        return (lml,)
    # derivative matrices dR/dtheta: sigma_f -> 2 Kf, sigma_eps -> 2 se2 I,
    # l_l -> Kf * Dl (Dl = (s_l - s'_l)^2 / l_l^2)
    G = Kf[:, None, :, :] * Dl  # (k, d, n, n)
    Kf_alpha = np.einsum("kij,kj->ki", Kf, alpha)
    G_alpha = np.einsum("klij,kj->kli", G, alpha)
    a0 = np.einsum("ki,ki->k", alpha, Kf_alpha)
    aa = np.einsum("ki,ki->k", alpha, alpha)
    al = np.einsum("ki,kli->kl", alpha, G_alpha)
    t0 = np.einsum("kij,kij->k", K_inv, Kf)
    tr_inv = np.trace(K_inv, axis1=1, axis2=2)
    tl = np.einsum("kij,klij->kl", K_inv, G)
    grad = np.empty((k, p))
    grad[:, 0] = a0 - t0
    grad[:, 1] = se2 * (aa - tr_inv)
    grad[:, 2:] = 0.5 * (al - tl)
    grad[~ok] = 0.0
    if not eval_hessian:
        return lml, grad
    # exact Hessian: 0.5 a^T R_ij a - (R_i a)^T R^-1 (R_j a) - 0.5 tr(R^-1 R_ij)
    #                + 0.5 tr(R^-1 R_i R^-1 R_j)
    H = np.zeros((k, p, p))
    H[:, 0, 0] = 2.0 * a0 - 2.0 * t0
    H[:, 1, 1] = 2.0 * se2 * aa - 2.0 * se2 * tr_inv
    H[:, 0, 2:] = al - tl
    H[:, 2:, 0] = al - tl
    for a in range(d):
        for b in range(a, d):
            Gab = G[:, a] * Dl[:, b]
            q = 0.5 * np.einsum("ki,kij,kj->k", alpha, Gab, alpha)
            t = 0.5 * np.einsum("kij,kij->k", K_inv, Gab)
            if a == b:
                q = q - al[:, a]
                t = t - tl[:, a]
            H[:, 2 + a, 2 + b] = H[:, 2 + b, 2 + a] = q - t
    V = np.empty((k, p, n))
    V[:, 0] = 2.0 * Kf_alpha
    V[:, 1] = 2.0 * se2[:, None] * alpha
    V[:, 2:] = G_alpha
    W = np.einsum("kij,kpj->kpi", K_inv, V)
    H -= np.einsum("kpi,kqi->kpq", V, W)
    # A_i = R^-1 R_i; tr(A_i A_j) = sum(A_i * A_j^T)
    A = np.empty((k, p, n, n))
    eye = np.eye(n)
    A[:, 0] = 2.0 * (eye - noise[:, None, None] * K_inv)
    A[:, 1] = 2.0 * se2[:, None, None] * K_inv
    A[:, 2:] = np.matmul(K_inv[:, None], G)
    At = np.ascontiguousarray(A.transpose(0, 1, 3, 2)).reshape(k, p, n * n)
    H += 0.5 * np.matmul(A.reshape(k, p, n * n), At.transpose(0, 2, 1))
    H = 0.5 * (H + H.transpose(0, 2, 1))
    H[~ok] = 0.0
    return lml, grad, H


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
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    x = np.clip(np.asarray(x0, dtype=float), lower, upper)
    b, p = x.shape
    all_idx = np.arange(b)
    f, g, H = fun(x, all_idx, hessian)
    f = np.asarray(f, dtype=float).copy()
    g = np.asarray(g, dtype=float).copy()
    if hessian:
        H = np.asarray(H, dtype=float).copy()
    else:
        H = np.broadcast_to(np.eye(p), (b, p, p)).copy()  # inverse Hessian
    n_iter = np.zeros(b, dtype=int)
    converged = np.zeros(b, dtype=bool)
    running = np.isfinite(f)
    eye = np.eye(p)
    for _ in range(max_iter):
        span = upper - lower
        at_lower = x <= lower + 1e-10 * np.maximum(span, 1.0)
        at_upper = x >= upper - 1e-10 * np.maximum(span, 1.0)
        bound = (at_lower & (g > 0)) | (at_upper & (g < 0))
        pg = np.where(bound, 0.0, g)
        done = np.max(np.abs(pg), axis=1) < gtol
        converged |= done & running
        running &= ~done
        idx = np.flatnonzero(running)
        if idx.size == 0:
            break
        gi = pg[idx]
        free = ~bound[idx]
        mask2 = free[:, :, None] & free[:, None, :]
        if hessian:
            Hi = (
                np.where(mask2, H[idx], 0.0)
                + np.where(~free, 1.0, 0.0)[:, :, None] * eye
            )
            w, U = np.linalg.eigh(Hi)
            scale = np.maximum(np.max(np.abs(w), axis=1, keepdims=True), 1.0)
            w = np.maximum(np.abs(w), 1e-8 * scale)
            step = -np.einsum("bij,bj->bi", U, np.einsum("bji,bj->bi", U, gi) / w)
        else:
            Hi = np.where(mask2, H[idx], 0.0)
            step = -np.einsum("bij,bj->bi", Hi, gi)
        step[~free] = 0.0
        descent = np.einsum("bi,bi->b", step, gi)
        bad = ~(descent < 0) | ~np.all(np.isfinite(step), axis=1)
        step[bad] = -gi[bad]
        big = np.max(np.abs(step), axis=1)
        step *= np.minimum(1.0, max_step / np.maximum(big, 1e-300))[:, None]
        descent = np.einsum("bi,bi->b", step, gi)
        # Armijo backtracking, per problem
        t = np.ones(idx.size)
        pending = np.arange(idx.size)
        new_x = x[idx].copy()
        new_f = f[idx].copy()
        new_g = g[idx].copy()
        new_H = H[idx].copy()
        accepted = np.zeros(idx.size, dtype=bool)
        for _bt in range(max_backtracks):
            rows = idx[pending]
            x_try = np.clip(
                x[rows] + t[pending, None] * step[pending], lower[rows], upper[rows]
            )
            f_try, g_try, H_try = fun(x_try, rows, hessian)
            armijo = f[rows] + 1e-4 * np.einsum("bi,bi->b", g[rows], x_try - x[rows])
            ok = np.isfinite(f_try) & (f_try <= armijo)
            acc = pending[ok]
            new_x[acc] = x_try[ok]
            new_f[acc] = f_try[ok]
            new_g[acc] = g_try[ok]
            if hessian:
                new_H[acc] = H_try[ok]
            accepted[acc] = True
            pending = pending[~ok]
            if pending.size == 0:
                break
            t[pending] *= 0.5
        # problems whose line search failed are stationary to working precision
        stalled = ~accepted
        if not hessian:
            s = new_x - x[idx]
            y = new_g - g[idx]
            sy = np.einsum("bi,bi->b", s, y)
            upd = accepted & (
                sy > 1e-12 * np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1)
            )
            if np.any(upd):
                Hu = new_H[upd]
                su, yu, rho = s[upd], y[upd], 1.0 / sy[upd]
                first = n_iter[idx[upd]] == 0
                if np.any(first):  # scale the initial inverse Hessian
                    gamma = sy[upd][first] / np.einsum("bi,bi->b", yu[first], yu[first])
                    Hu[first] = gamma[:, None, None] * eye
                Vm = eye - rho[:, None, None] * su[:, :, None] * yu[:, None, :]
                Hu = np.matmul(np.matmul(Vm, Hu), Vm.transpose(0, 2, 1))
                Hu += rho[:, None, None] * su[:, :, None] * su[:, None, :]
                new_H[upd] = Hu
        rel = np.abs(f[idx] - new_f) <= ftol * np.maximum(
            np.maximum(np.abs(f[idx]), np.abs(new_f)), 1.0
        )
        x[idx], f[idx], g[idx], H[idx] = new_x, new_f, new_g, new_H
        n_iter[idx] += 1
        finished = stalled | (rel & accepted)
        # no decrease left at working precision: a stationary point in f
        flat = np.abs(descent) <= 1e-10 * np.maximum(np.abs(f[idx]), 1.0)
        converged[idx[(rel & accepted) | (stalled & flat)]] = True
        running[idx[finished]] = False
    # final gradient test for problems stopped by ftol/stalling
    span = upper - lower
    at_lower = x <= lower + 1e-10 * np.maximum(span, 1.0)
    at_upper = x >= upper - 1e-10 * np.maximum(span, 1.0)
    bound = (at_lower & (g > 0)) | (at_upper & (g < 0))
    converged |= np.max(np.abs(np.where(bound, 0.0, g)), axis=1) < gtol
    return x, f, n_iter, converged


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
        Threads, each optimising one contiguous group of features (joblib's
        convention: None is 1, -1 all cores). The features' problems are
        independent, so the result does not depend on ``n_jobs``.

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
    n_groups = max(1, min(effective_n_jobs(n_jobs), m))
    groups = np.array_split(np.arange(m), n_groups)

    def fit_group(cols):
        return _fit_se_ard_group(
            S,
            Z[:, cols],
            theta0[:, cols],
            lower[cols],
            upper[cols],
            jitter=jitter,
            max_iter=max_iter,
            gtol=gtol,
            verbose=verbose,
        )

    # many small dense problems: BLAS threads only add synchronisation overhead
    # here (and thrash when the cores are shared), so BLAS runs single-threaded
    # and the cores are used by optimising groups of features in parallel
    # threads (NumPy and LAPACK release the GIL)
    with threadpool_limits(limits=1, user_api="blas"):
        if n_groups == 1:
            results = [fit_group(groups[0])]
        else:
            with ThreadPoolExecutor(max_workers=n_groups) as pool:
                results = list(pool.map(fit_group, groups))
    return tuple(np.concatenate(parts) for parts in zip(*results))


def _fit_se_ard_group(S, Z, theta0, lower, upper, *, jitter, max_iter, gtol, verbose):
    """:func:`fit_se_ard` for one group of features, in the calling thread."""
    r, m, p = theta0.shape
    # the batch is (start, feature) pairs flattened; feature of row i is i % m
    feat = np.tile(np.arange(m), r)
    lo = np.tile(lower, (r, 1))
    hi = np.tile(upper, (r, 1))
    calls = [0]

    def fun(x, index, need_hessian):
        calls[0] += 1
        out = se_ard_log_marginal_likelihood(
            x,
            S,
            Z[:, feat[index]],
            jitter=jitter,
            eval_hessian=need_hessian,
            eval_gradient=True,
        )
        f = -out[0]
        g = -out[1]
        Hs = -out[2] if need_hessian else None
        if verbose > 1:
            print(f"[GPFieldLocalizer] evaluation {calls[0]}: {index.size} GPs running")
        return f, g, Hs

    x, f, n_iter, conv = batched_minimize(
        fun,
        theta0.reshape(r * m, p),
        lo,
        hi,
        hessian=True,
        max_iter=max_iter,
        gtol=gtol,
        # stop crawling along flat ridges (sigma_f vs sigma_eps) once the
        # relative decrease is negligible; L-BFGS-B's default is 2.2e-9
        ftol=1e-10,
    )
    f = np.where(np.isfinite(f), f, np.inf).reshape(r, m)
    best = np.argmin(f, axis=0)
    cols = np.arange(m)
    theta = x.reshape(r, m, p)[best, cols]
    return (
        theta,
        -f[best, cols],
        n_iter.reshape(r, m)[best, cols],
        conv.reshape(r, m)[best, cols],
    )


def factorize_se_ard(theta, S, Z, *, jitter=1e-10):
    """Cholesky factors ``L`` (m, n, n) of ``R`` and ``alpha = R^-1 z`` (m, n)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    m = theta.shape[0]
    n = S.shape[0]
    D = squared_differences(S, S)
    L = np.empty((m, n, n))
    alpha = np.empty((m, n))
    ok = np.ones(m, dtype=bool)
    for sl in _feature_chunks(m, 8 * n * n * (3 + 2 * S.shape[1])):
        Kf, _, _, noise, _ = _kernel_stack(theta[sl], D, jitter)
        Kf[:, np.arange(n), np.arange(n)] += noise[:, None]
        Lc, K_inv, okc = _cholesky_inverse(Kf)
        L[sl] = Lc
        alpha[sl] = np.einsum("kij,jk->ki", K_inv, Z[:, sl])
        ok[sl] = okc
    return L, alpha, ok


def _trsm(L, B):
    """``L[k]^-1 B[k]`` for a stack of lower-triangular ``L`` (a loop: LAPACK per matrix)."""
    out = np.empty_like(B)
    for j in range(L.shape[0]):
        out[j] = solve_triangular(L[j], B[j], lower=True, check_finite=False)
    return out


def se_ard_predict(theta, S, L, alpha, S_new=None, *, axes=None, return_grad=False):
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
    return_grad : bool, default=False
        Also return the derivatives with respect to the position (not with
        ``axes``).

    Returns
    -------
    mean : ndarray of shape (m, q)
        ``C^T R^-1 z`` (seed eq. (2.6)).
    var : ndarray of shape (m, q)
        ``sigma_f^2 - C^T R^-1 C`` (seed eq. (2.6)), clipped at zero: the variance
        of the latent field, without the observation noise.
    dmean, dvar : ndarrays of shape (m, q, d), optional
    """
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    S = np.asarray(S, dtype=float)
    m = theta.shape[0]
    n, d = S.shape
    if axes is not None:
        if return_grad:
            raise ValueError("return_grad is not available with axes.")
        axes = [np.asarray(a, dtype=float).ravel() for a in axes]
        q = int(np.prod([a.size for a in axes]))
        # per-dimension squared differences (n_l, n)
        D_axes = [(a[:, None] - S[None, :, j]) ** 2 for j, a in enumerate(axes)]
    else:
        S_new = np.asarray(S_new, dtype=float)
        q = S_new.shape[0]
        diff = S_new[:, None, :] - S[None, :, :]  # (q, n, d)
        D = np.moveaxis(diff**2, -1, 0)  # (d, q, n)
    mean = np.empty((m, q))
    var = np.empty((m, q))
    if return_grad:
        dmean = np.empty((m, q, d))
        dvar = np.empty((m, q, d))
    per_feature = 8 * q * n * (3 + (2 * d if return_grad else 0))
    for sl in _feature_chunks(m, per_feature, max_bytes=2 * _CHUNK_BYTES):
        th = theta[sl]
        k = th.shape[0]
        sf2 = np.exp(2.0 * th[:, 0])
        inv_l2 = np.exp(-2.0 * th[:, 2:])  # (k, d)
        if axes is not None:
            C = sf2[:, None, None] * np.ones((k, 1, n))
            for j, Dj in enumerate(D_axes):
                Ej = np.exp(-0.5 * inv_l2[:, j, None, None] * Dj[None])  # (k, n_j, n)
                C = (C[:, :, None, :] * Ej[:, None, :, :]).reshape(k, -1, n)
        else:
            expo = np.einsum("kd,dqn->kqn", inv_l2, D)
            C = sf2[:, None, None] * np.exp(-0.5 * expo)  # (k, q, n)
        mean[sl] = np.einsum("kqn,kn->kq", C, alpha[sl])
        V = _trsm(L[sl], C.transpose(0, 2, 1))
        var[sl] = np.maximum(sf2[:, None] - np.einsum("knq,knq->kq", V, V), 0.0)
        if return_grad:
            # dC/ds_l = -C (s_l - s_il) / l_l^2
            dC = -C[:, :, :, None] * diff[None] * inv_l2[:, None, None, :]  # (k,q,n,d)
            dmean[sl] = np.einsum("kqnd,kn->kqd", dC, alpha[sl])
            # dvar/ds_l = -2 (L^-1 dC_l) . (L^-1 C)
            rhs = dC.transpose(0, 2, 1, 3).reshape(k, n, q * d)
            U = _trsm(L[sl], rhs).reshape(k, n, q, d)
            dvar[sl] = -2.0 * np.einsum("knqd,knq->kqd", U, V)
    if return_grad:
        return mean, var, dmean, dvar
    return mean, var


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
        ``sum_rho L_rho(s)`` (seed eqs. (2.10)-(2.11)).

    Notes
    -----
    Expanding the square, ``sum_rho (z_rho - mu_rho)^2 / v_rho
    = (z**2) @ (1/v) - 2 z @ (mu/v) + sum_rho mu_rho^2 / v_rho``: two matrix
    products and a constant row, no loop over queries or features.
    """
    Z_new = np.asarray(Z_new, dtype=float)
    prec = 1.0 / total_var
    mp = mean * prec
    const = np.sum(mean * mp + np.log(total_var), axis=0) + mean.shape[0] * LOG_2PI
    return -0.5 * ((Z_new**2) @ prec - 2.0 * (Z_new @ mp) + const[None, :])
