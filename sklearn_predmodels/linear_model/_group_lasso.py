"""Group (multi-task) lasso localization from visual features (dissertation sections 3.2-3.3)."""

from numbers import Integral, Real
from typing import NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.linear_model import MultiTaskLasso, enet_path
from sklearn.model_selection import ShuffleSplit, check_cv
from sklearn.utils import check_random_state
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._memory import check_memory
from ..utils._param_checks import NumberInterval, float_parameter
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import check_array, validate_data

__all__ = ["GroupLassoLocalizer"]

_MAX_ITER = 2**31 - 1
# cyclic coordinate descent draws no random numbers, but scikit-learn seeds its
# C solver from ``random_state`` (NumPy's global generator when None): a fixed
# seed keeps every fit off the global generator and changes no result
_SOLVER_SEED = 0


# --------------------------------------------------------------------------- #
# Pure functions                                                              #
# --------------------------------------------------------------------------- #


def _standardize(A, mean=None, scale=None):
    """Centre and scale the columns of ``A``; constant columns keep scale 1.

    A column is constant when its variance is within the rounding error of the
    two-pass variance (scikit-learn's ``StandardScaler`` rule), a bound relative
    to the column's own units: features in tiny units are not constant. The
    moments are taken of each column divided by its largest magnitude, so
    columns in units anywhere in double precision's range (``1e-300`` to
    ``1e300``) give the same standardised data: their squares never overflow
    or underflow.
    """
    if mean is None:
        peak = np.max(np.abs(A), axis=0) if A.shape[0] else np.ones(A.shape[1])
        peak = np.where((peak > 0) & np.isfinite(peak), peak, 1.0)
        unit = A / peak
        mean_u = unit.mean(axis=0)
        var = unit.var(axis=0)
        n, eps = A.shape[0], np.finfo(float).eps
        constant = var <= n * eps * var + (n * mean_u * eps) ** 2
        scale_u = np.where(constant, 1.0, np.sqrt(var))
        mean, scale = mean_u * peak, np.where(constant, 1.0, scale_u * peak)
        return (unit - mean_u) / scale_u, mean, scale
    return (A - mean) / scale, mean, scale


def alpha_max(X, Y):
    """Smallest penalty at which every row of B in (3.6) is zero.

    ``alpha_max = max_j ||X_j^T Y||_2 / n`` for centred ``X`` and ``Y`` (the KKT
    condition of (3.6) at B = 0).

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_features)
        Centred inputs.
    Y : ndarray of shape (n_samples, n_targets)
        Centred targets.

    Returns
    -------
    float
    """
    return float(np.max(np.linalg.norm(X.T @ Y, axis=1)) / X.shape[0])


def group_lasso_path(X, Y, alphas, *, max_iter=1000, tol=1e-4, return_n_iter=False):
    """Coefficients of (3.6) along a decreasing penalty path, warm-started.

    A thin wrapper of :func:`sklearn.linear_model.enet_path` with ``l1_ratio=1``
    and a 2-D target, which is scikit-learn's multi-task (l1/l2) coordinate
    descent: the objective ``(1/(2n)) ||Y - XB||_F^2 + alpha sum_j ||B_[j,:]||_2``.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_features)
        Standardised inputs.
    Y : ndarray of shape (n_samples, n_targets)
        Standardised targets.
    alphas : ndarray of shape (n_alphas,)
        Penalties, decreasing.
    max_iter, tol : int, float
        Coordinate-descent settings.

    return_n_iter : bool, default=False
        Also return the iterations of each penalty.

    Returns
    -------
    coefs : ndarray of shape (n_alphas, n_targets, n_features)
    n_iters : ndarray of shape (n_alphas,)
        Only with ``return_n_iter=True``.
    """
    _, coefs, _, n_iters = enet_path(
        np.asfortranarray(X),
        np.asfortranarray(Y),
        l1_ratio=1.0,
        alphas=np.asarray(alphas, dtype=float),
        max_iter=max_iter,
        tol=tol,
        precompute=False,  # the multi-task solver does not use a Gram matrix
        check_input=True,
        copy_X=False,  # X is our own standardised copy
        return_n_iter=True,
        random_state=_SOLVER_SEED,
    )
    coefs = np.moveaxis(coefs, -1, 0)
    return (coefs, np.asarray(n_iters)) if return_n_iter else coefs


def _position_rmse(Y_true, Y_pred):
    """Root mean squared Euclidean error, as in the dissertation's RMSE (2.15).

    Computed on the errors divided by their largest magnitude (then scaled
    back), so positions in any units neither overflow nor underflow.
    """
    err = Y_true - Y_pred
    peak = float(np.max(np.abs(err))) if err.size else 0.0
    if not (peak > 0 and np.isfinite(peak)):
        peak = 1.0
    err = err / peak
    return peak * np.sqrt(np.mean(np.sum(err**2, axis=-1), axis=-1))


def _check_splits(splits, cv):
    """A clear error for a ``cv`` that yields no split or an empty part."""
    if not splits:
        raise ValueError(
            f"cv={cv!r} yields no train/validation split; give a number of "
            "folds >= 2, a splitter or a non-empty iterable of (train, val) pairs."
        )
    for i, (train, val) in enumerate(splits):
        if len(train) < 2 or len(val) < 1:
            raise ValueError(
                f"cv={cv!r}: split {i} has {len(train)} training and {len(val)} "
                "validation samples; each split needs at least 2 and 1."
            )


class _FoldPath(NamedTuple):
    """The standardised penalty path of one training part."""

    coefs: np.ndarray  # (n_alphas, n_targets, n_features), standardised
    n_iters: np.ndarray  # (n_alphas,)
    xm: np.ndarray  # the training part's standardisation
    xs: np.ndarray
    ym: np.ndarray
    ys: np.ndarray

    def validation_rmse(self, X_va, Y_va):
        """Position RMSE of every penalty's predictions of ``Y_va``, (n_alphas,)."""
        n_a, n_t, n_f = self.coefs.shape
        # predictions of every alpha at once: (n_alphas, n_val, n_targets)
        pred = ((X_va - self.xm) / self.xs) @ self.coefs.reshape(n_a * n_t, n_f).T
        pred = np.moveaxis(pred.reshape(-1, n_a, n_t), 1, 0) * self.ys + self.ym
        return _position_rmse(Y_va, pred)


def _fold_path(X_tr, Y_tr, alphas, max_iter, tol):
    """:func:`group_lasso_path` on the standardised training part of a fold."""
    Xs, xm, xs = _standardize(X_tr)
    Ys, ym, ys = _standardize(Y_tr)
    coefs, n_iters = group_lasso_path(
        Xs, Ys, alphas, max_iter=max_iter, tol=tol, return_n_iter=True
    )
    return _FoldPath(coefs, n_iters, xm, xs, ym, ys)


class _AlphaSelection(NamedTuple):
    """The validation RMSE path, the index of its minimum and the first fold's path."""

    rmse_path: np.ndarray
    best: int
    first: _FoldPath


# --------------------------------------------------------------------------- #
# Estimator                                                                   #
# --------------------------------------------------------------------------- #


class GroupLassoLocalizer(DocLinkMixin, RegressorMixin, BaseEstimator):
    """Group lasso localization: l1/l2-penalised linear map from features to positions.

    Fits [1]_ eq. (3.6) on standardised inputs and targets, with scikit-learn's
    multi-task coordinate descent (:class:`~sklearn.linear_model.MultiTaskLasso`
    and its path function :func:`~sklearn.linear_model.enet_path`). The l1/l2
    penalty [2]_ couples the ``k`` coordinates of each feature's coefficient row, so a
    feature is kept or dropped for both coordinates together ([1]_ section 3.3).
    With ``alpha=None`` the penalty is chosen on held-out data by the position
    RMSE along a warm-started path, as in [1]_ section 3.2 (Figure 3.1).

    Parameters
    ----------
    alpha : float or None, default=None
        Penalty ``lambda`` of (3.6) on the standardised problem. ``None``
        chooses it on validation data.
    alphas : int or array-like of float, default=100
        The path: a number of penalties on a log grid from ``alpha_max`` down to
        ``eps * alpha_max``, or the penalties themselves. Used when
        ``alpha=None`` (and to record ``coef_path_``).
    eps : float, default=1e-3
        Length of the automatic grid.
    validation_fraction : float, default=0.25
        Fraction of the rows held out (at random, seeded by ``random_state``)
        when ``cv`` is None and no explicit validation set is given.
    cv : int, cross-validation generator or iterable, default=None
        Splitter for choosing ``alpha``; validation RMSEs are averaged over its
        splits. Use a time-ordered splitter for sequences.
    refit : bool, default=True
        Refit on all rows given to ``fit`` at the chosen ``alpha``. ``False``
        keeps the training-part fit, the dissertation's procedure (train on the training
        set, choose on the validation set).
    threshold : float, default=1e-3
        A feature is selected when its standardised coefficient row norm
        exceeds this (the dissertation's footnote 3).
    max_iter : int, default=1000
        Coordinate-descent iterations, at most ``2**31 - 1`` (the solver's
        counter is a C int).
    tol : float, default=1e-4
        Coordinate-descent tolerance.
    random_state : int, RandomState instance or None, default=None
        Seeds the validation split.
    verbose : int, default=0
        Log the chosen penalty and the validation RMSE through the
        ``"sklearn_predmodels"`` logger (printed when logging is not
        configured). 0 is silent.

    Attributes
    ----------
    coef_ : ndarray of shape (n_targets, n_features)
        Coefficients in original units (``y = X coef_.T + intercept_``);
        ``n_targets = 1`` for a 1-D ``y`` (``predict`` then returns 1-D).
    intercept_ : ndarray of shape (n_targets,)
        Intercepts in original units.
    alpha_ : float
        The penalty used.
    alphas_ : ndarray of shape (n_alphas,)
        The penalty path, decreasing (the fixed ``alpha`` alone when given).
    coef_path_ : ndarray of shape (n_alphas, n_targets, n_features)
        Standardised coefficients along ``alphas_`` fitted on the training
        part of the (first) split ([1]_ Figure 3.4); with a fixed ``alpha``,
        the final coefficients alone.
    validation_rmse_path_ : ndarray of shape (n_alphas,) or None
        Mean validation position RMSE along ``alphas_`` ([1]_ Figure 3.1(b));
        None when ``alpha`` is fixed.
    validation_rmse_ : float or None
        Validation RMSE at ``alpha_``.
    support_ : ndarray of bool of shape (n_features,)
        Selected features.
    n_selected_ : int
        Number of selected features, ``support_.sum()``.
    coef_std_ : ndarray of shape (n_targets, n_features)
        Coefficients on the standardised scale (the transpose of B in (3.6)).
    n_iter_ : int
        Coordinate-descent iterations of the final fit.
    x_mean_, x_scale_, y_mean_, y_scale_ : ndarray
        Standardisation of the final fit.
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Defined when X has string column names.

    See Also
    --------
    sklearn.linear_model.MultiTaskLasso : The solver used.
    sklearn.linear_model.MultiTaskLassoCV : Chooses alpha by K-fold mean squared error.
    sklearn_predmodels.filtering.KalmanSmoother : Filters its predictions
        with vehicle kinematics ("Group LASSO + EKF").

    Notes
    -----
    [1]_ solves (3.6) as the SOCP (3.7)-(3.8); coordinate descent solves the
    same convex problem. Inputs and targets are standardised with the training
    statistics ([1]_ section 3.2), so ``alpha`` and ``threshold`` are on that scale.
    The validation criterion is the position RMSE in original units, the root
    mean of squared Euclidean errors.

    Limits: the standardisation divides each column by its largest magnitude
    before taking moments, so features and positions in units from ``1e-300``
    to ``1e300`` give the same fit (tested); only coefficients that themselves
    overflow double precision (``std(y) / std(X)`` above about ``1e300``) raise
    a ``ValueError`` naming ``X`` and ``y``. ``cv`` must yield at least one
    split with 2 training and 1 validation samples. Memory: the path holds
    ``n_alphas x n_targets x n_features`` coefficients and the validation
    predictions of every penalty; the memory guard
    (:func:`sklearn_predmodels.utils.memory_budget`, 4 GiB by default) refuses a
    larger ``alphas`` before fitting.

    Sample weights: ``fit`` takes no ``sample_weight``. Weighted least
    squares in (3.6) is well defined (rows scaled by ``sqrt(w_i)`` after a
    weighted standardisation, and a weighted validation RMSE). scikit-learn 1.9's
    ``MultiTaskLasso.fit`` accepts ``sample_weight``, but the regularisation
    path is computed with ``enet_path``, which does not, and the
    standardisation and the selection of ``alpha`` would need the weights too;
    not implemented.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 3, eqs. (3.3)-(3.6), Figures 3.1, 3.4, Table 3.1.
    .. [2] G. Obozinski, B. Taskar, M. Jordan, "Joint covariate selection and
       joint subspace selection for multiple classification problems", 2010.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.linear_model import GroupLassoLocalizer
    >>> rng = np.random.default_rng(0)
    >>> X = rng.normal(size=(200, 10))
    >>> Y = X[:, :3] @ rng.normal(size=(3, 2)) + 0.1 * rng.normal(size=(200, 2))
    >>> model = GroupLassoLocalizer(alphas=30, random_state=0).fit(X, Y)
    >>> model.support_[:3].all(), model.predict(X).shape
    (np.True_, (200, 2))
    """

    _parameter_constraints: dict = {
        "alpha": [NumberInterval(Real, 0, None, closed="left"), None],
        "alphas": [NumberInterval(Integral, 1, None, closed="left"), "array-like"],
        "eps": [NumberInterval(Real, 0, 1, closed="neither")],
        "validation_fraction": [NumberInterval(Real, 0, 1, closed="neither")],
        "cv": ["cv_object"],
        "refit": ["boolean"],
        "threshold": [NumberInterval(Real, 0, None, closed="left")],
        # coordinate descent counts iterations in a C int
        "max_iter": [NumberInterval(Integral, 1, _MAX_ITER, closed="both")],
        "tol": [NumberInterval(Real, 0, None, closed="neither")],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        alpha=None,
        *,
        alphas=100,
        eps=1e-3,
        validation_fraction=0.25,
        cv=None,
        refit=True,
        threshold=1e-3,
        max_iter=1000,
        tol=1e-4,
        random_state=None,
        verbose=0,
    ):
        self.alpha = alpha
        self.alphas = alphas
        self.eps = eps
        self.validation_fraction = validation_fraction
        self.cv = cv
        self.refit = refit
        self.threshold = threshold
        self.max_iter = max_iter
        self.tol = tol
        self.random_state = random_state
        self.verbose = verbose

    def _given_alphas(self):
        """``alphas`` as a 1-D float array (None for a number of penalties)."""
        if isinstance(self.alphas, Integral) and not isinstance(self.alphas, bool):
            return None
        alphas = float_parameter(self.alphas, "alphas", finite=False).ravel()
        if alphas.size == 0 or not np.all(np.isfinite(alphas)) or np.any(alphas < 0):
            raise ValueError("alphas must be non-negative finite penalties.")
        return np.sort(alphas)[::-1]

    def _alpha_grid(self, Xs, Ys, given):
        if given is not None:
            return given
        amax = max(alpha_max(Xs, Ys), np.finfo(float).tiny)
        if not amax * self.eps > 0:
            raise ValueError(
                f"eps={self.eps:.3g} is too small: the end of the path, eps times "
                f"alpha_max={amax:.3g}, underflows to 0 in double precision; use a "
                "larger eps or give the penalties in alphas."
            )
        return np.geomspace(amax, amax * self.eps, int(self.alphas))

    def _solve(self, Xs, Ys, alpha, coef_init=None):
        """MultiTaskLasso on standardised data: (coef (n_targets, n_features), n_iter).

        ``coef_init`` (the path's solution at ``alpha``) warm-starts it.
        """
        if alpha == 0:
            return np.linalg.lstsq(Xs, Ys, rcond=None)[0].T, 1
        model = MultiTaskLasso(
            alpha=alpha,
            fit_intercept=False,
            max_iter=self.max_iter,
            tol=self.tol,
            warm_start=coef_init is not None,
            random_state=_SOLVER_SEED,
        )
        if coef_init is not None:
            model.coef_ = np.array(coef_init, order="F")
        model.fit(Xs, Ys)
        return model.coef_, int(model.n_iter_)

    @fit_context(prefer_skip_nested_validation=True)
    def fit(self, X, y, *, X_val=None, y_val=None):
        """Fit (3.6), choosing ``alpha`` on validation data when it is None.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Features.
        y : array-like of shape (n_samples,) or (n_samples, n_targets)
            Positions.
        X_val, y_val : array-like, default=None
            An explicit validation set (overrides ``cv`` and
            ``validation_fraction``; ignored when ``alpha`` is given).

        Returns
        -------
        self : GroupLassoLocalizer
        """
        X, y = validate_data(self, X, y, multi_output=True, y_numeric=True)
        X = X.astype(float, copy=False)
        Y = np.asarray(y, dtype=float)
        self._y_1d = Y.ndim == 1
        Y = Y.reshape(len(Y), -1)
        if (X_val is None) != (y_val is None):
            raise ValueError("Give both X_val and y_val, or neither.")

        Xs_all, x_mean, x_scale = _standardize(X)
        Ys_all, y_mean, y_scale = _standardize(Y)

        if self.alpha is not None:
            alphas = np.array([float(self.alpha)])
            selection = None
        else:
            alphas = self._checked_alpha_path(X, Y, Xs_all, Ys_all)
            folds = self._validation_folds(X, Y, X_val, y_val)
            selection = self._select_alpha(folds, alphas)

        if self.alpha is None and not self.refit:
            first = selection.first
            x_mean, x_scale, y_mean, y_scale = first.xm, first.xs, first.ym, first.ys
            coef_std = first.coefs[selection.best]
            n_iter = max(int(first.n_iters[selection.best]), 1)
            self.coef_path_ = first.coefs
            self.alpha_ = float(alphas[selection.best])
        else:
            self.alpha_ = float(
                alphas[0] if self.alpha is not None else alphas[selection.best]
            )
            coef_std, n_iter = self._solve(
                Xs_all,
                Ys_all,
                self.alpha_,
                None
                if self.alpha is not None
                else selection.first.coefs[selection.best],
            )
            # the path of the (first) training part: no second path on all rows
            self.coef_path_ = (
                selection.first.coefs if self.alpha is None else coef_std[None]
            )

        self.alphas_ = alphas
        rmse_path = None if selection is None else selection.rmse_path
        self.validation_rmse_path_ = rmse_path
        self.validation_rmse_ = (
            None if rmse_path is None else float(rmse_path[selection.best])
        )
        self._set_coefficients(coef_std, n_iter, x_mean, x_scale, y_mean, y_scale)
        return self

    def _checked_alpha_path(self, X, Y, Xs_all, Ys_all):
        """The decreasing penalty path, after the memory guard."""
        given = self._given_alphas()
        n_alphas = float(self.alphas) if given is None else float(given.size)
        check_memory(
            8.0 * n_alphas * (Y.shape[1] * (X.shape[1] + X.shape[0]) + 1),
            f"the penalty path of alphas={n_alphas:.3g} penalties (coefficients "
            f"and validation predictions for {X.shape[1]} features, "
            f"{Y.shape[1]} targets)",
            "use fewer alphas",
        )
        return self._alpha_grid(Xs_all, Ys_all, given)

    def _validation_folds(self, X, Y, X_val, y_val):
        """``[(X_train, Y_train, X_val, Y_val), ...]`` of the explicit set or the splits."""
        if X_val is not None:
            X_val = check_array(X_val, input_name="X_val")  # errors name it
            X_val = validate_data(self, X_val, reset=False).astype(float)
            Y_val = check_array(y_val, ensure_2d=False, dtype=float, input_name="y_val")
            if len(Y_val) != len(X_val):
                raise ValueError(
                    f"X_val has {len(X_val)} samples but y_val has "
                    f"{len(Y_val)}; they must match."
                )
            Y_val = Y_val.reshape(len(X_val), -1)
            if Y_val.shape[1] != Y.shape[1]:
                raise ValueError(
                    f"y_val has {Y_val.shape[1]} targets; y has {Y.shape[1]}."
                )
            return [(X, Y, X_val, Y_val)]
        if len(X) < 3:
            raise ValueError(
                "alpha=None needs at least 3 samples to hold out a "
                f"validation set; got n_samples={len(X)}."
            )
        if self.cv is None:
            splitter = ShuffleSplit(
                n_splits=1,
                test_size=self.validation_fraction,
                random_state=check_random_state(self.random_state),
            )
        else:
            splitter = check_cv(self.cv)
        splits = list(splitter.split(X, Y))
        _check_splits(splits, self.cv)
        return [(X[train], Y[train], X[val], Y[val]) for train, val in splits]

    def _select_alpha(self, folds, alphas):
        """The validation RMSE path over ``folds`` and the penalty it selects."""
        rmse = np.zeros((len(folds), len(alphas)))
        first = None
        for s, (X_tr, Y_tr, X_va, Y_va) in enumerate(folds):
            fold = _fold_path(X_tr, Y_tr, alphas, self.max_iter, self.tol)
            rmse[s] = fold.validation_rmse(X_va, Y_va)
            if s == 0:
                first = fold
        rmse_path = rmse.mean(axis=0)
        best = int(np.argmin(rmse_path))
        VerboseReporter(type(self).__name__, self.verbose)(
            f"alpha={alphas[best]:.4g} validation RMSE={rmse_path[best]:.4g} "
            f"over {len(alphas)} penalties, {len(folds)} split(s)"
        )
        return _AlphaSelection(rmse_path, best, first)

    def _set_coefficients(self, coef_std, n_iter, x_mean, x_scale, y_mean, y_scale):
        """Store the fit, back in original units, and the selected features."""
        self.coef_std_ = coef_std
        self.n_iter_ = n_iter
        self.x_mean_, self.x_scale_ = x_mean, x_scale
        self.y_mean_, self.y_scale_ = y_mean, y_scale
        # back to original units: y = (x - mx)/sx @ B^T * sy + my
        with np.errstate(over="ignore", invalid="ignore"):
            self.coef_ = coef_std * y_scale[:, None] / x_scale[None, :]
            self.intercept_ = y_mean - self.coef_ @ x_mean
        if not (
            np.all(np.isfinite(self.coef_)) and np.all(np.isfinite(self.intercept_))
        ):
            raise ValueError(
                "the coefficients in original units overflow double precision: "
                f"the targets y (standard deviations up to {np.max(y_scale):.3g}) "
                f"and the features X (down to {np.min(x_scale):.3g}) differ by "
                "more than about 1e300 in scale; rescale X or y."
            )
        row_norm = np.linalg.norm(coef_std, axis=0)
        self.support_ = row_norm > self.threshold
        self.n_selected_ = int(self.support_.sum())

    def predict(self, X):
        """Positions predicted by (3.4), in original units.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)

        Returns
        -------
        y_pred : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        check_is_fitted(self)
        X = validate_data(self, X, reset=False)
        pred = X @ self.coef_.T + self.intercept_
        return pred[:, 0] if self._y_1d else pred

    def get_support(self, indices=False):
        """Mask (or indices) of the selected features.

        Parameters
        ----------
        indices : bool, default=False
            Return integer indices instead of a mask.

        Returns
        -------
        support : ndarray
        """
        check_is_fitted(self)
        return np.flatnonzero(self.support_) if indices else self.support_.copy()

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        return tags
