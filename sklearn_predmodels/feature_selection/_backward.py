"""Backward sequential feature elimination for localization (dissertation section 2.3)."""

import math
from numbers import Integral

import numpy as np
from joblib import Parallel, delayed
from sklearn.base import BaseEstimator, MetaEstimatorMixin, clone
from sklearn.feature_selection import SelectorMixin
from sklearn.model_selection import ShuffleSplit, check_cv
from sklearn.utils import check_random_state, get_tags
from sklearn.utils._param_validation import HasMethods, Interval, RealNotInt, StrOptions
from sklearn.utils.metaestimators import available_if
from sklearn.utils.validation import check_is_fitted

from ..metrics._localization import localization_rmse
from ..utils._fit import fit_context
from ..utils._param_checks import N_JOBS_CONSTRAINT, NumberInterval
from ..utils._progress import ThrottledReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import check_array, validate_data

# scratch memory for one block of candidate log-likelihood maps
_BLOCK_BYTES = 64 * 2**20
# largest cache of per-feature log-likelihood terms kept for the no-refit path
_TERM_CACHE_BYTES = 768 * 2**20
# the no-refit path's running sum of terms is recomputed every _REFRESH removals
_REFRESH = 16
# magnitudes above this square to more than double precision holds
_HUGE = 1e154


def _as_2d(y):
    y = np.asarray(y, dtype=float)
    return y[:, None] if y.ndim == 1 else y


def median_rmse(y_val):
    """``RMSE(emptyset)``: the error of the coordinate-wise median position.

    Parameters
    ----------
    y_val : array-like of shape (n_samples, d) or (n_samples,)
        Validation positions.

    Returns
    -------
    rmse : float
        The RMSE (2.12) of predicting every position by their coordinate-wise
        median, the error of the empty feature set in [1]_ section 2.3.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """
    y_val = _as_2d(y_val)
    return localization_rmse(
        y_val, np.broadcast_to(np.median(y_val, axis=0), y_val.shape)
    )


def _subset_rmse(estimator, folds, features):
    """Mean validation RMSE (2.12) over the folds of a refit on ``features``."""
    scores = []
    for X_tr, y_tr, X_va, y_va in folds:
        model = clone(estimator).fit(X_tr[:, features], y_tr)
        scores.append(
            localization_rmse(_as_2d(y_va), _as_2d(model.predict(X_va[:, features])))
        )
    return float(np.mean(scores))


def _removal_scores(estimator, folds, current, n_jobs, report, step):
    """Refit-path RMSE of ``current`` without each of its features, in order.

    The refits run through ``joblib.Parallel``; their results come back in
    order as they finish, and a progress line is emitted (throttled) as they do.
    """
    results = Parallel(n_jobs=n_jobs, return_as="generator")(
        delayed(_subset_rmse)(estimator, folds, np.delete(current, i))
        for i in range(current.size)
    )
    scores = np.empty(current.size)
    for i, score in enumerate(results):
        scores[i] = score
        report.throttled(
            lambda i=i: (
                f"step {step}: {i + 1} of {current.size} candidate "
                f"subsets refitted on {len(folds)} fold(s)"
            )
        )
    return scores


def _n_subsets(m, stop):
    """Candidate subsets the path from ``m`` features down to ``stop`` scores.

    Every step from ``k`` features scores the ``k`` subsets without one of
    them, for ``k = m, m - 1, ..., stop + 1``; plus the full set.
    """
    return (m * (m + 1) - stop * (stop + 1)) // 2 + 1


def _smallest_stop(m, max_subsets):
    """The smallest ``stop`` for which ``_n_subsets(m, stop) <= max_subsets``."""
    # stop (stop + 1) >= m (m + 1) - 2 (max_subsets - 1)
    need = m * (m + 1) - 2 * (max_subsets - 1)
    if need <= 0:
        return 1
    stop = max(1, int((math.isqrt(4 * need + 1) - 1) // 2))
    while stop * (stop + 1) < need:
        stop += 1
    return min(stop, m)


class _WrappedEstimatorErrors:
    """A failure of the wrapped estimator re-raised naming it (and huge data).

    A reusable context manager. Values whose squares overflow double
    precision (above about ``1e154``) break most estimators deep inside their
    linear algebra; the message then says that ``X`` or ``y`` needs rescaling.
    """

    def __init__(self, estimator, X, y):
        self.estimator, self.X, self.y = estimator, X, y

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback):
        if exc is None or not isinstance(exc, (ValueError, ArithmeticError)):
            return False
        name = type(self.estimator).__name__
        hint = ""
        for label, data in (("X", self.X), ("y", self.y)):
            finite = np.abs(data[np.isfinite(data)])
            peak = float(finite.max()) if finite.size else 0.0
            if peak > _HUGE:
                hint += (
                    f" {label} holds values up to {peak:.3g} in magnitude, whose "
                    "squares overflow double precision: rescale it (e.g. with "
                    "StandardScaler)."
                )
        text = str(exc).rstrip()
        raise ValueError(
            f"the wrapped estimator {name} failed on a subset of the features of "
            f"X during the elimination: {text}{'' if text.endswith('.') else '.'}"
            + hint
        ) from exc


# the methods an estimator provides for the no-refit path (see BackwardElimination)
_NO_REFIT_METHODS = ("feature_log_likelihoods", "select_features")


def _supports_no_refit(estimator):
    """Whether ``estimator`` provides the no-refit protocol of BackwardElimination."""
    return (
        all(callable(getattr(estimator, name, None)) for name in _NO_REFIT_METHODS)
        and not getattr(estimator, "refine", False)
        and getattr(estimator, "feature_subset", None) is None
    )


class _SeparableFold:
    """Cached per-feature log-likelihood maps of one fold (the no-refit path)."""

    def __init__(self, model, X_val, y_val):
        self.model = model
        self.X_val = X_val
        self.y_val = _as_2d(y_val)
        self.grid = model.grid_
        m = X_val.shape[1]
        n_q, n_grid = X_val.shape[0], self.grid.shape[0]
        self.cached = None
        if m * n_q * n_grid * 8 <= _TERM_CACHE_BYTES:
            self.cached = model.feature_log_likelihoods(X_val, np.arange(m))

    def terms(self, features):
        if self.cached is not None:
            return self.cached[features]
        return self.model.feature_log_likelihoods(self.X_val, features)

    def total(self, features):
        """``sum_rho L_rho`` over ``features``, shape (n_q, n_grid)."""
        out = np.zeros((self.X_val.shape[0], self.grid.shape[0]))
        if self.cached is not None:
            for j in features:  # in place: no (k, n_q, n_grid) temporary
                out += self.cached[j]
            return out
        step = max(1, _BLOCK_BYTES // max(out.nbytes, 1))
        for start in range(0, features.size, step):
            out += self.terms(features[start : start + step]).sum(axis=0)
        return out

    def drop(self, ll, removed, remaining):
        """``ll`` without the term of ``removed``: subtracted in place, and summed
        afresh every ``_REFRESH`` removals so that rounding cannot accumulate."""
        if self.cached is None or remaining.size % _REFRESH == 0:
            return self.total(remaining)
        ll -= self.cached[removed]
        return ll

    def rmse(self, ll):
        """RMSE (2.12) of the grid maximisers of ``ll`` (..., n_q, n_grid)."""
        pos = self.grid[np.argmax(ll, axis=-1)]  # (..., n_q, d)
        return np.sqrt(np.mean(np.sum((pos - self.y_val) ** 2, axis=-1), axis=-1))

    def removal_rmse(self, ll_current, candidates):
        """RMSE of ``Omega - rho`` for every candidate ``rho`` (the dissertation's eq. (2.13))."""
        out = np.empty(candidates.size)
        if self.cached is not None:
            # one candidate at a time into a reused buffer: the (n_q, n_grid)
            # map stays in cache, and no large array is allocated per step
            buffer = np.empty_like(ll_current)
            for i, j in enumerate(candidates):
                out[i] = self.rmse(np.subtract(ll_current, self.cached[j], out=buffer))
            return out
        step = max(1, _BLOCK_BYTES // max(ll_current.nbytes, 1))
        for start in range(0, candidates.size, step):
            block = candidates[start : start + step]
            out[start : start + step] = self.rmse(ll_current[None] - self.terms(block))
        return out


class _NoRefitScorer:
    """Subset scores from one fit per fold and its cached per-feature terms."""

    def __init__(self, estimator, folds, errors):
        with errors:
            self.models = [clone(estimator).fit(Xt, yt) for Xt, yt, _, _ in folds]
        self.cache = [
            _SeparableFold(model, Xv, yv)
            for model, (_, _, Xv, yv) in zip(self.models, folds)
        ]
        self.ll = None  # per fold, the summed terms of the current subset

    def subset_rmse(self, features):
        """Mean RMSE (2.12) of ``features``; they become the current subset."""
        self.ll = [c.total(features) for c in self.cache]
        return float(np.mean([c.rmse(ll) for c, ll in zip(self.cache, self.ll)]))

    def removal_scores(self, current, step):
        """Mean RMSE of ``current`` without each of its features (2.13)."""
        return np.mean(
            [c.removal_rmse(ll, current) for c, ll in zip(self.cache, self.ll)],
            axis=0,
        )

    def remove(self, removed, current):
        """Take the term of ``removed`` out of the current subset, now ``current``."""
        if current.size:
            self.ll = [
                c.drop(ll, removed, current) for c, ll in zip(self.cache, self.ll)
            ]


class _RefitScorer:
    """Subset scores from refits of the estimator on every candidate subset."""

    def __init__(self, estimator, folds, errors, n_jobs, report):
        self.estimator, self.folds, self.errors = estimator, folds, errors
        self.n_jobs, self.report = n_jobs, report

    def subset_rmse(self, features):
        """Mean RMSE (2.12) of refits on ``features``."""
        with self.errors:
            return _subset_rmse(self.estimator, self.folds, features)

    def removal_scores(self, current, step):
        """Mean RMSE of refits of ``current`` without each of its features (2.13)."""
        with self.errors:
            return _removal_scores(
                self.estimator, self.folds, current, self.n_jobs, self.report, step
            )

    def remove(self, removed, current):
        """Nothing to update: every subset is refitted."""


def _elimination_path(scorer, folds, m, stop, report):
    """The backward path from ``m`` features down to ``stop``: ``(rmse_path, order)``.

    ``rmse_path[k]`` is the validation RMSE of the path's subset of size ``k``
    (NaN below ``stop``), ``order`` the features in the order removed.
    """
    path = np.full(m + 1, np.nan)
    path[0] = float(np.mean([median_rmse(f[3]) for f in folds]))
    current = np.arange(m)
    order = []
    path[m] = scorer.subset_rmse(current)
    report(f"step 0: {m} features, validation RMSE {path[m]:.6g}")
    while current.size > stop:
        scores = scorer.removal_scores(current, len(order) + 1)
        best = int(np.argmin(scores))
        removed = int(current[best])
        current = np.delete(current, best)
        order.append(removed)
        path[current.size] = float(scores[best])
        scorer.remove(removed, current)
        report(
            f"step {len(order)}: removed feature {removed}, {current.size} "
            f"features left, validation RMSE {scores[best]:.6g}"
        )
    filled = np.r_[0, np.arange(stop, m + 1)]
    if not np.all(np.isfinite(path[filled])):
        bad = filled[~np.isfinite(path[filled])]
        raise ValueError(
            "the validation RMSE is not finite for subsets of sizes "
            f"{bad.tolist()[:10]}: the estimator's predictions (or y) overflow "
            "or are NaN; rescale y or check the estimator."
        )
    return path, order


def _support_and_ranking(order, m, n_keep):
    """``support_`` and ``ranking_`` of the path's subset of ``n_keep`` features.

    scikit-learn's RFE convention: the selected features rank 1, the
    eliminated ones 2, 3, ... from the last removed to the first.
    """
    removed_before = order[: m - n_keep]
    support = np.ones(m, dtype=bool)
    support[removed_before] = False
    ranking = np.ones(m, dtype=int)
    for rank, feature in enumerate(reversed(removed_before), start=2):
        ranking[feature] = rank
    return support, ranking


class BackwardElimination(
    DocLinkMixin, SelectorMixin, MetaEstimatorMixin, BaseEstimator
):
    """Backward sequential elimination of features by validation RMSE ([1]_ section 2.3).

    Starting from all features, each step removes the feature whose removal
    gives the lowest validation RMSE (2.12) of the wrapped localizer's predicted
    positions (2.13); the subset with the lowest RMSE along the path is kept
    (2.14), or the subset of the requested size.

    Parameters
    ----------
    estimator : estimator with ``fit`` and ``predict``, default=None
        The localizer, predicting positions from features. None means a
        :class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer` with
        default settings.
    n_features_to_select : int, float or None, default=None
        None keeps the subset of minimal validation RMSE over the whole path
        (2.14); an int keeps that many features; a float in (0, 1] that fraction
        (at least one). With an int or float the elimination stops there.
    validation_fraction : float, default=0.25
        Share of the samples held out (at random, by ``random_state``) to score
        the subsets, when neither ``cv`` nor ``X_val``/``y_val`` are given.
    cv : int, cross-validation generator, iterable or None, default=None
        Splitter; the RMSE of a subset is the mean over its folds. Overrides
        ``validation_fraction``.
    refit : "auto" or bool, default="auto"
        Whether every candidate subset is refitted. False uses the no-refit
        path, for an estimator whose localization log-likelihood is a sum of
        independent per-feature terms (the protocol in the Notes, e.g. a
        :class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer` with
        ``refine=False`` and no ``feature_subset``): the estimator is fitted
        once per fold and removing a feature subtracts its cached term; it
        raises a ``ValueError`` for an estimator without the protocol. True
        always refits. "auto" uses the no-refit path when the estimator
        supports it and refits otherwise.
    max_subsets : int or None, default=100_000
        Most candidate subsets the elimination may score: the path from ``m``
        features down to ``k`` scores ``(m (m + 1) - k (k + 1)) / 2 + 1`` of
        them (each refitted in every fold on the refit path, or scored on the
        cached maps of the no-refit path), quadratic in ``m``. ``fit`` raises
        a ``ValueError`` naming ``n_features``, ``n_features_to_select`` and
        ``max_subsets`` before any fit when the path needs more. None removes
        the bound.
    n_jobs : int or None, default=None
        Parallel refits over candidate features (refit path only).
    random_state : int, RandomState instance or None, default=None
        Draws the ``validation_fraction`` split.
    verbose : int, default=0
        One line before the first fits and one per elimination step (removed
        feature, validation RMSE) through the ``"sklearn_predmodels"`` logger,
        printed when logging is not configured
        (:mod:`sklearn_predmodels.utils._progress`); on the refit path also a
        line whenever 5 s of refits have passed since the last within a step.
        0 is silent.

    Attributes
    ----------
    support_ : ndarray of shape (`n_features_in_`,) of bool
        The selected subset ``Omega_opt``.
    ranking_ : ndarray of shape (`n_features_in_`,)
        1 for selected features; the eliminated features rank ``2, 3, ...``
        from the last removed to the first (scikit-learn's ``RFE`` convention:
        features removed along the path after the selected size are selected
        and rank 1).
    n_features_ : int
        Number of selected features.
    rmse_path_ : ndarray of shape (`n_features_in_` + 1,)
        ``rmse_path_[k]`` is the validation RMSE of the path's subset of size
        ``k`` (``rmse_path_[0]`` the median position's, ``RMSE(emptyset)``); NaN
        for sizes the elimination did not reach.
    elimination_order_ : ndarray of int
        Features in the order they were removed.
    used_no_refit_ : bool
        Whether the no-refit path was used.
    estimator_ : estimator
        The estimator fitted on the selected columns of ``X`` (for the no-refit
        path with an explicit validation set: the fitted model restricted to the
        selected features, which is what a refit gives up to the optimiser's
        tolerance, the per-feature fits being independent).
    n_features_in_ : int
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Defined only when ``X`` has string column names.

    See Also
    --------
    sklearn.feature_selection.SequentialFeatureSelector : the generic path with
        ``direction="backward"``, without the RMSE path or the no-refit shortcut.

    Notes
    -----
    *The no-refit protocol.* An estimator is eliminated over without refitting
    when its localization log-likelihood is a sum of independent per-feature
    terms over a fixed set of candidate positions. It then provides, once
    fitted:

    - ``grid_``, an array of shape (n_grid, d): the candidate positions, and
      ``predict(X)`` returns ``grid_[argmax_g sum_rho terms[rho, :, g]]``;
    - ``feature_log_likelihoods(X, features)``, returning the terms of the
      integer indices ``features`` (in that order) for the queries ``X``, an
      array of shape (len(features), n_queries, n_grid);
    - ``select_features(features)``, returning a fitted copy that predicts
      from ``X[:, features]`` (used for ``estimator_`` with an explicit
      validation set).

    Its parameters ``refine`` and ``feature_subset``, when it has them, must
    be False and None (a refined maximiser or a fixed subset is not the
    arg-max of the sum of all terms).
    :class:`~sklearn_predmodels.gaussian_process.GPFieldLocalizer` provides the
    protocol.

    The refit path costs ``sum_{k} k`` fits (``m (m + 1) / 2`` for the full path);
    the no-refit path costs one fit per fold and ``O(m^2 n_val n_grid)`` array
    operations. Both choose the lowest RMSE, ties going to the lowest feature
    index, as scikit-learn does; so they select the same features (for a
    GPFieldLocalizer with ``n_restarts_optimizer=0``: random restarts are drawn per fit,
    so refits on subsets see other starts).
    For ``n_features_to_select=None`` ties along the path go to the smaller
    subset. The refit path with ``cv`` and RMSE scoring equals
    ``SequentialFeatureSelector(direction="backward",
    scoring=make_scorer(localization_rmse, greater_is_better=False))``.

    *Sample weights.* ``fit`` takes no ``sample_weight``. A weighted
    validation RMSE in (2.12)-(2.14) is well defined, but the subsets would also
    have to be fitted with the weights, and the localizers of [1]_
    (``GPFieldLocalizer``, ``GroupLassoLocalizer``) take none; not
    implemented.

    **Limits.** The refit path costs ``m (m + 1) / 2 - 1`` fits of the wrapped
    estimator for ``m`` features; the no-refit path over a
    ``GPFieldLocalizer`` fits once per fold (the user guide gives the times
    measured by ``benchmarks/bench_backward_elimination.py``). Either path scores a number of candidate subsets quadratic in ``m``;
    ``max_subsets`` bounds it (the default allows the full path up to 446
    features), and ``n_features_to_select`` stops the path earlier. A failure
    of the wrapped estimator is re-raised as a ``ValueError`` that names it
    (and ``X`` or ``y`` when they hold values whose squares overflow).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, eqs. (2.12)-(2.14), Algorithm 1 step 5.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.feature_selection import BackwardElimination
    >>> from sklearn_predmodels.gaussian_process import GPFieldLocalizer
    >>> rng = np.random.default_rng(0)
    >>> S = rng.uniform(0, 3, size=(120, 2))
    >>> informative = np.column_stack([np.cos(S[:, 0]), np.cos(S[:, 1])])
    >>> Z = np.column_stack([informative, rng.normal(size=(120, 2))])
    >>> selector = BackwardElimination(GPFieldLocalizer(grid_resolution=21), random_state=0)
    >>> selector.fit(Z, S).support_
    array([ True,  True, False, False])
    """

    _parameter_constraints: dict = {
        "estimator": [HasMethods(["fit", "predict"]), None],
        "n_features_to_select": [
            None,
            NumberInterval(RealNotInt, 0, 1, closed="right"),
            NumberInterval(Integral, 1, None, closed="left"),
        ],
        "validation_fraction": [Interval(RealNotInt, 0, 1, closed="neither")],
        "cv": ["cv_object", None],
        "refit": ["boolean", StrOptions({"auto"})],
        "max_subsets": [NumberInterval(Integral, 1, None, closed="left"), None],
        "n_jobs": N_JOBS_CONSTRAINT,
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        estimator=None,
        *,
        n_features_to_select=None,
        validation_fraction=0.25,
        cv=None,
        refit="auto",
        max_subsets=100_000,
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.estimator = estimator
        self.n_features_to_select = n_features_to_select
        self.validation_fraction = validation_fraction
        self.cv = cv
        self.refit = refit
        self.max_subsets = max_subsets
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    def _base_estimator(self):
        if self.estimator is None:
            from ..gaussian_process import GPFieldLocalizer

            return GPFieldLocalizer()
        return self.estimator

    def _check_work(self, m, stop):
        """Refuse a path that scores more than ``max_subsets`` candidate subsets."""
        if self.max_subsets is None:
            return
        n_subsets = _n_subsets(m, stop)
        if n_subsets <= self.max_subsets:
            return
        smallest = _smallest_stop(m, self.max_subsets)
        raise ValueError(
            f"backward elimination from n_features={m} down to {stop} feature(s) "
            f"(n_features_to_select={self.n_features_to_select!r}) scores "
            f"{n_subsets:,} candidate subsets, above max_subsets="
            f"{self.max_subsets:,}: the work grows as n_features**2. Set "
            f"n_features_to_select to at least {smallest} (the elimination stops "
            "there), reduce the features first (e.g. WhiteningSVD(n_components=...)),"
            " or raise max_subsets (None removes the bound)."
        )

    def _splits(self, X, y, X_val, y_val):
        """List of (X_train, y_train, X_val, y_val) folds."""
        if X_val is not None:
            return [(X, y, X_val, y_val)], True
        if self.cv is not None:
            cv = check_cv(self.cv, y, classifier=False)
            splits = list(cv.split(X, y))
        else:
            if len(X) < 3:
                raise ValueError(
                    "holding out validation_fraction needs at least 3 samples "
                    f"(2 training, 1 validation); got n_samples={len(X)}."
                )
            rng = check_random_state(self.random_state)
            splitter = ShuffleSplit(
                n_splits=1, test_size=self.validation_fraction, random_state=rng
            )
            splits = list(splitter.split(X))
        if not splits:
            raise ValueError(
                f"cv={self.cv!r} yields no train/validation split; give a number "
                "of folds >= 2, a splitter or a non-empty iterable of (train, val) "
                "pairs."
            )
        folds = []
        for train, val in splits:
            if len(train) < 2 or len(val) < 1:
                raise ValueError(
                    "each split (cv or validation_fraction) needs at least 2 "
                    f"training and 1 validation sample; got {len(train)} and "
                    f"{len(val)}."
                )
            folds.append((X[train], y[train], X[val], y[val]))
        return folds, False

    @fit_context(
        # the wrapped estimator is validated when it is fitted
        prefer_skip_nested_validation=False
    )
    def fit(self, X, y, X_val=None, y_val=None):
        """Run the backward elimination path and fit ``estimator_`` on the selection.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Features.
        y : array-like of shape (n_samples, d) or (n_samples,)
            Positions.
        X_val, y_val : array-like, default=None
            An explicit validation set (the dissertation's 25 % "backward
            sequential elimination" subset); then ``X, y`` is the learning set and
            ``estimator_`` is fitted on it. It takes precedence over ``cv`` and
            ``validation_fraction``; ``y_val`` has the shape of ``y`` (1-D when
            ``y`` is) and must be finite.

        Returns
        -------
        self : object
        """
        allow_nan = self.__sklearn_tags__().input_tags.allow_nan
        X, y = validate_data(
            self,
            X,
            y,
            multi_output=True,
            y_numeric=True,
            ensure_all_finite=not allow_nan,
        )
        X_val, y_val = self._check_validation_set(X_val, y_val, y, allow_nan)
        m = X.shape[1]
        stop = self._stop(m)
        self._check_work(m, stop)
        estimator = self._base_estimator()
        if getattr(estimator, "feature_subset", None) is not None:
            raise ValueError(
                "the wrapped estimator has feature_subset="
                f"{estimator.feature_subset!r}; BackwardElimination selects the "
                "features itself: leave feature_subset=None."
            )
        folds, explicit = self._splits(X, y, X_val, y_val)
        use_no_refit = self._use_no_refit(estimator)
        report = ThrottledReporter(type(self).__name__, self.verbose)
        errors = _WrappedEstimatorErrors(estimator, X, np.asarray(y, dtype=float))
        report(
            f"fitting {type(estimator).__name__} on {len(folds)} fold(s) "
            + ("once (no-refit path)" if use_no_refit else "per candidate subset")
        )
        if use_no_refit:
            scorer = _NoRefitScorer(estimator, folds, errors)
        else:
            scorer = _RefitScorer(estimator, folds, errors, self.n_jobs, report)
        path, order = _elimination_path(scorer, folds, m, stop, report)
        if self.n_features_to_select is None:
            sizes = np.arange(1, m + 1)
            n_keep = int(sizes[np.argmin(path[1:])])  # first minimum: smallest subset
        else:
            n_keep = stop
        self.support_, self.ranking_ = _support_and_ranking(order, m, n_keep)
        self.n_features_ = int(self.support_.sum())
        self.rmse_path_ = path
        self.elimination_order_ = np.asarray(order, dtype=int)
        self.used_no_refit_ = bool(use_no_refit)
        selected = np.flatnonzero(self.support_)
        if use_no_refit and explicit:
            self.estimator_ = scorer.models[0].select_features(selected)
        else:
            with errors:
                self.estimator_ = clone(estimator).fit(X[:, selected], y)
        return self

    def _check_validation_set(self, X_val, y_val, y, allow_nan):
        """``X_val`` and ``y_val`` validated (both None when not given)."""
        if (X_val is None) != (y_val is None):
            raise ValueError("give both X_val and y_val, or neither.")
        if X_val is None:
            return None, None
        X_val = check_array(  # errors name X_val
            X_val, input_name="X_val", ensure_all_finite=not allow_nan
        )
        X_val = validate_data(self, X_val, reset=False, ensure_all_finite=not allow_nan)
        y_val = check_array(
            y_val, ensure_2d=False, dtype="numeric", input_name="y_val"
        ).astype(float, copy=False)
        if y_val.shape[0] != X_val.shape[0] or y_val.shape[1:] != np.shape(y)[1:]:
            raise ValueError(
                f"y_val must have shape {(X_val.shape[0], *np.shape(y)[1:])}; got {y_val.shape}."
            )
        return X_val, y_val

    def _stop(self, m):
        """The subset size at which the elimination stops."""
        if self.n_features_to_select is None:
            return 1
        if isinstance(self.n_features_to_select, Integral):
            if self.n_features_to_select > m:
                raise ValueError(
                    f"n_features_to_select={self.n_features_to_select} exceeds the "
                    f"{m} features of X."
                )
            return self.n_features_to_select
        return max(1, int(m * self.n_features_to_select))

    def _use_no_refit(self, estimator):
        """Whether the no-refit path runs (``refit`` and the estimator's protocol)."""
        refit = self.refit if isinstance(self.refit, str) else bool(self.refit)
        use_no_refit = refit in ("auto", False) and _supports_no_refit(estimator)
        if refit is False and not use_no_refit:
            raise ValueError(
                "refit=False needs an estimator whose log-likelihood is a sum of "
                "per-feature terms (with the methods feature_log_likelihoods and "
                "select_features: GPFieldLocalizer with refine=False and "
                "feature_subset=None)."
            )
        return use_no_refit

    def _get_support_mask(self):
        check_is_fitted(self)
        return self.support_

    def transform(self, X):
        """Keep the selected columns of ``X``.

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_features_in_`)

        Returns
        -------
        X_selected : ndarray of shape (n_samples, n_selected)
            Validated like the input of ``fit`` (finite unless the wrapped
            estimator allows NaN; dates refused; float16 widened).
        """
        check_is_fitted(self)
        return self._selected(X)

    def _estimator_has(attr):
        def check(self):
            if hasattr(self, "estimator_"):
                return hasattr(self.estimator_, attr)
            return hasattr(self._base_estimator(), attr)

        return check

    @available_if(_estimator_has("predict"))
    def predict(self, X):
        """Predict positions with ``estimator_`` on the selected features.

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_features_in_`)

        Returns
        -------
        y_pred : ndarray
        """
        check_is_fitted(self)
        return self.estimator_.predict(self._selected(X))

    @available_if(_estimator_has("score"))
    def score(self, X, y):
        """``estimator_.score`` on the selected features.

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_features_in_`)
        y : array-like of shape (n_samples, d) or (n_samples,)

        Returns
        -------
        score : float
        """
        check_is_fitted(self)
        return self.estimator_.score(self._selected(X), y)

    def _selected(self, X):
        """The selected columns of ``X`` as an array, whatever ``set_output`` says
        (``estimator_`` was fitted on an array, without feature names)."""
        X = validate_data(
            self,
            X,
            reset=False,
            ensure_all_finite=not get_tags(self).input_tags.allow_nan,
        )
        return X[:, self.support_]

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        inner = get_tags(self._base_estimator())
        tags.input_tags.allow_nan = inner.input_tags.allow_nan
        tags.input_tags.sparse = False
        tags.target_tags.required = True
        tags.target_tags.multi_output = inner.target_tags.multi_output
        tags.estimator_type = inner.estimator_type
        tags.regressor_tags = inner.regressor_tags
        return tags
