"""What the mixed-effects estimators share: groups, validation, fit bookkeeping.

:class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth` (a growth curve in
time) and :class:`~sklearn_predmodels.linear_model.NextScanMixedEffects` (the next
scan given the last ones) are two linear mixed models on different designs, fitted
by the same profiled (RE)ML of :mod:`._mixed_model`. This base class reads the
groups (from ``X[:, 0]`` or ``groups=``), validates the histories of
``forecast``, runs the fitter and sets the attributes both models have.
"""

import numbers
import warnings
from typing import NamedTuple

import numpy as np
from sklearn.base import BaseEstimator, RegressorMixin
from sklearn.exceptions import ConvergenceWarning
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import FittedSettingsMixin
from ..utils._memory import check_memory
from ..utils._progress import VerboseReporter
from ..utils._repr import DocLinkMixin
from ..utils._validation import validate_data
from ._group_labels import first_column, group_labels, joint_codes
from ._mixed_model import fit_mixed_effects, normal_sf


def check_bool(value, name):
    """Refuse anything but ``True`` and ``False`` (a TypeError naming ``name``)."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False; got {value!r}.")


def check_threshold(threshold):
    """Refuse a threshold that is not a finite real number."""
    if isinstance(threshold, (bool, np.bool_)) or not isinstance(
        threshold, numbers.Real
    ):
        raise TypeError(f"threshold must be a finite number; got {threshold!r}.")
    if not np.isfinite(threshold):
        raise ValueError(f"threshold must be a finite number; got {threshold!r}.")


def exceedance(mean, std, threshold):
    """``P(y > threshold) = 1 - Phi((threshold - mean) / std)``."""
    return normal_sf(
        (threshold - mean) / np.maximum(std, 1e-300 * np.abs(mean) + 1e-300)
    )


class ScaledFit(NamedTuple):
    """A fit converted back to the units of ``y``, ``t`` and the covariates."""

    fit: object  # the MixedModelFit, in scaled units
    beta: np.ndarray  # (S, p)
    beta_cov: np.ndarray  # (S, p, p)
    re_cov: np.ndarray  # (S, q, q)
    sigma2: np.ndarray  # (S,)
    blup: np.ndarray  # (S, G, q)
    blup_cov: np.ndarray  # (S, G, q, q)
    columns: tuple  # the random-effects columns
    log_scale: float  # sum of the logs of the fixed-effects column scales
    y_scale: np.ndarray  # (S,)
    n: int  # rows the likelihood is over
    n_fixed: int  # fixed effects estimated


class _GroupedMixedModel(
    FittedSettingsMixin, DocLinkMixin, RegressorMixin, BaseEstimator
):
    """Base of the mixed-effects estimators: groups, fitter, common attributes.

    Subclasses define ``_n_design_columns(n_covariates)`` (the width of the
    fixed-effects design, for the memory check).
    """

    # ------------------------------------------------------------------ inputs
    def _check_number_parameters(self):
        for name in ("degree", "max_iter", "tol"):
            if isinstance(getattr(self, name), (bool, np.bool_)):
                raise TypeError(
                    f"{name} must be a number, not the bool {getattr(self, name)!r}."
                )

    def _split(self, X, groups=None, in_X=None, name="groups", raw=None, x_name="X"):
        """``(group labels, t, covariates)`` from ``X`` (and ``groups`` when given).

        ``raw`` is column 0 of ``X`` as given (before the float conversion of
        the validation), read for exact group labels.
        """
        in_X = groups is None if in_X is None else in_X
        if in_X:
            if groups is not None:
                raise ValueError(
                    f"{name} was given, but this model was fitted with the groups "
                    "in X[:, 0]; pass X with its group column and no groups."
                )
            if X.shape[1] < 2:
                raise ValueError(
                    "X must have at least 2 columns [group, t, covariates...]; got "
                    f"{X.shape[1]} feature(s) (or pass groups= to fit)."
                )
            exact = raw is not None and np.asarray(raw).dtype.kind in "iuO"
            labels = group_labels(raw if exact else X[:, 0], f"{x_name}[:, 0]")
            return labels, X[:, 1], X[:, 2:]
        if groups is None:
            raise ValueError(
                f"this model was fitted with groups=...; pass {name} (one label "
                "per row of X) here too."
            )
        groups = np.asarray(groups)
        if groups.ndim != 1 or len(groups) != len(X):
            raise ValueError(
                f"{name} must be 1-D with one label per row of X ({len(X)}); got "
                f"shape {groups.shape}."
            )
        groups = group_labels(groups, name)
        if X.shape[1] < 1:
            raise ValueError("X must have at least 1 column [t, covariates...].")
        return groups, X[:, 0], X[:, 1:]

    def _fit_inputs(self, X, y, groups):
        """Validated ``(group labels, t, covariates, Y, single)`` of ``fit``.

        ``single``: whether ``y`` is 1-D. Sets ``n_features_in_`` and
        ``groups_in_X_``.
        """
        self._check_number_parameters()
        raw = first_column(X) if groups is None else None
        X, y = validate_data(
            self, X, y, multi_output=True, y_numeric=True, dtype=np.float64
        )
        self.groups_in_X_ = groups is None
        g, t, covariates = self._split(X, groups, raw=raw)
        Y = y.reshape(len(y), -1).astype(np.float64)
        self._check_design_memory(len(Y), covariates.shape[1], Y.shape[1])
        return g, t, covariates, Y, y.ndim == 1

    def _check_design_memory(self, n_samples, n_covariates, n_targets):
        """Refuse a fixed-effects design whose moment sums exceed the memory budget."""
        p = float(self._n_design_columns(n_covariates))
        # the per-row outer products X_i X_i' and X_i y_i' of the moment sums
        check_memory(
            8.0 * 2.0 * n_samples * p * (p + n_targets),
            f"the per-scan moments of {p:.3g} fixed effects (degree={self.degree}, "
            f"{n_covariates} covariate(s)) over {n_samples} scans",
            "lower degree or the number of covariate columns",
        )

    def _forecast_inputs(self, X_history, y_history, X, groups_history, groups):
        """Validated history and rows of ``forecast``, groups as shared codes.

        Returns ``(hg, ht, hc, y_history, g, t, covariates)``.
        """
        raw_history = first_column(X_history) if self.groups_in_X_ else None
        raw = first_column(X) if self.groups_in_X_ else None
        X_history, y_history = self._check_history(X_history, y_history)
        X = validate_data(self, X, reset=False, dtype=np.float64)
        hg, ht, hc = self._split(
            X_history,
            groups_history,
            in_X=self.groups_in_X_,
            name="groups_history",
            raw=raw_history,
            x_name="X_history",
        )
        g, t, covariates = self._split(X, groups, in_X=self.groups_in_X_, raw=raw)
        # the history's groups and X's in one label space of integer codes
        hg, g = joint_codes(hg, g)
        return hg, ht, hc, y_history, g, t, covariates

    def _check_history(self, X_history, y_history):
        X_history = validate_data(self, X_history, reset=False, dtype=np.float64)
        S = np.atleast_2d(self.fixed_effects_).shape[0]
        y_history = np.asarray(y_history, dtype=np.float64)
        if y_history.ndim not in (1, 2) or y_history.shape[0] != len(X_history):
            raise ValueError(
                f"y_history must have one row per row of X_history ({len(X_history)}); "
                f"got shape {y_history.shape}."
            )
        y_history = y_history.reshape(len(X_history), -1)
        if y_history.shape[1] != S:
            raise ValueError(
                f"y_history has {y_history.shape[1]} target(s); the model has {S}."
            )
        if not np.all(np.isfinite(y_history)):
            raise ValueError("y_history contains NaN or infinity.")
        return X_history, y_history

    # --------------------------------------------------------------------- fit
    def _optimise(self, X_fixed, Y, group_index, n_groups, re_columns):
        fit = fit_mixed_effects(
            X_fixed,
            Y,
            group_index,
            n_groups,
            re_columns,
            reml=self.reml,
            max_iter=self.max_iter,
            tol=self.tol,
            report=VerboseReporter(type(self).__name__, self.verbose),
        )
        if not fit.converged:
            warnings.warn(
                f"{type(self).__name__} did not converge: {fit.message}",
                ConvergenceWarning,
                stacklevel=4,
            )
        return fit

    def _set_fitted(self, result, single):
        """The attributes both models have, from a :class:`ScaledFit`."""
        n, n_fixed = result.n, result.n_fixed
        n_eff = n - n_fixed if self.reml else n
        # ML is invariant to the column scaling; REML's log det(X'V^-1 X) is not;
        # scaling y by s shifts the deviance by 2 n_eff log s
        deviance = result.fit.deviance + 2.0 * n_eff * np.log(result.y_scale)
        if self.reml:
            deviance = deviance + 2.0 * result.log_scale
        loglik = -0.5 * deviance
        q = len(result.columns)
        k = n_fixed + q * (q + 1) // 2 + 1
        pick = (lambda a: a[0]) if single else (lambda a: a)
        self.fixed_effects_ = pick(result.beta)
        self.fixed_effects_cov_ = pick(result.beta_cov)
        self.random_effects_cov_ = pick(result.re_cov)
        self.scale_ = pick(result.sigma2)
        self.random_effects_ = pick(result.blup)
        self.random_effects_posterior_cov_ = pick(result.blup_cov)
        self.log_likelihood_ = pick(loglik)
        self.aic_ = pick(-2.0 * loglik + 2.0 * k)
        self.bic_ = pick(-2.0 * loglik + k * np.log(n))
        self.n_iter_ = result.fit.n_iter

    # ------------------------------------------------------------- exceedance
    def forecast_exceedance(
        self, X_history, y_history, X, threshold, *, groups_history=None, groups=None
    ):
        """Probability that a new observation at each row of ``X`` exceeds ``threshold``.

        ``P(y > threshold) = 1 - Phi((threshold - mean) / sd)`` with the predictive
        mean and SD of :meth:`forecast` (normal predictive distribution).

        Parameters
        ----------
        X_history : array-like of shape (n_history, n_features)
            Observed scans, as in :meth:`forecast`.
        y_history : array-like of shape (n_history,) or (n_history, n_targets)
            Their observed responses.
        X : array-like of shape (n_samples, n_features)
            Rows to predict.
        threshold : float
            In units of ``y`` (for aneurysm diameters in mm, 55 is the usual
            repair threshold).
        groups_history, groups : array-like of shape (n_history,) and \
                (n_samples,), default=None
            Group labels of the history and of ``X``, when ``fit`` took
            ``groups``.

        Returns
        -------
        proba : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        check_threshold(threshold)
        mean, std = self.forecast(
            X_history,
            y_history,
            X,
            groups_history=groups_history,
            groups=groups,
            return_std=True,
        )
        return exceedance(mean, std, threshold)

    def predict_exceedance(self, X, threshold, *, groups=None):
        """Probability that a new observation at each row of ``X`` exceeds ``threshold``.

        The normal tail of :meth:`predict`'s mean and SD (``return_std=True``).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Rows to predict, as in :meth:`predict`.
        threshold : float
            In units of ``y``.
        groups : array-like of shape (n_samples,), default=None
            Group labels, when ``fit`` was given ``groups``.

        Returns
        -------
        proba : ndarray of shape (n_samples,) or (n_samples, n_targets)
        """
        check_is_fitted(self)
        check_threshold(threshold)
        mean, std = self.predict(X, groups, return_std=True)
        return exceedance(mean, std, threshold)
