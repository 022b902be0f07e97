"""Whitening of feature vectors by the SVD of their sample covariance (eq. (2.1))."""

from numbers import Integral, Real

import numpy as np
import scipy.linalg
from sklearn.base import (
    BaseEstimator,
    ClassNamePrefixFeaturesOutMixin,
    TransformerMixin,
)
from sklearn.utils._param_validation import RealNotInt
from sklearn.utils.validation import check_is_fitted

from ..utils._fit import fit_context
from ..utils._param_checks import NumberInterval
from ..utils._repr import DocLinkMixin
from ..utils._validation import check_array, validate_data


def _thin_svd(centred):
    """Thin SVD by LAPACK ``gesdd`` (what ``PCA(svd_solver="full")`` calls).

    SciPy's ``gesdd`` on a tall matrix takes a QR first; it is as fast as
    ``PCA`` where NumPy's ``svd`` was 0.7x on 10000 x 128. The rare ``gesdd``
    convergence failure falls back to the slower, more robust ``gesvd``.
    """
    try:
        return scipy.linalg.svd(centred, full_matrices=False, check_finite=False)
    except np.linalg.LinAlgError:
        return scipy.linalg.svd(
            centred, full_matrices=False, check_finite=False, lapack_driver="gesvd"
        )


def whitening_basis(X, *, rtol=None):
    """Mean, principal directions and variances of the sample covariance of ``X``.

    The sample covariance ``Sigma_y = Xc^T Xc / (n - 1)`` (dissertation section 2.2) is never
    formed: the thin SVD ``Xc = V D W^T`` of the centred data gives its
    eigen-decomposition ``Sigma_y = W diag(D^2 / (n - 1)) W^T`` with fewer operations
    and twice the precision. Directions whose variance is at most
    ``rtol * max(variance)`` are null (constant columns, duplicated columns, and the
    ``m - n + 1`` directions that ``n`` samples cannot span) and are dropped.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_features)
        Data, at least 2 samples.
    rtol : float or None, default=None
        Relative variance threshold; None means ``max(n_samples, n_features) * eps``
        of ``X``'s dtype, the rule of :func:`numpy.linalg.matrix_rank`.

    Returns
    -------
    mean : ndarray of shape (n_features,)
    components : ndarray of shape (rank, n_features)
        Orthonormal rows ``U^T``, by decreasing variance, each with its largest
        absolute entry positive (a deterministic sign).
    variances : ndarray of shape (rank,)
        The non-null eigenvalues ``S`` of the sample covariance.
    total_variance : float
        Trace of the sample covariance.
    scores : ndarray of shape (n_samples, rank)
        The whitened learning set ``Xc U S^{-1/2}``, read off the SVD for free.
    """
    n_samples, n_features = X.shape
    # data far from unit magnitude are divided by one global unit (their
    # largest magnitude) so that the squares stay representable in any units;
    # the covariance's structure is unchanged by it
    peak = float(np.max(np.abs(X))) if X.size else 0.0
    info = np.finfo(X.dtype)
    far = peak > float(info.max) ** 0.25 or peak < float(info.tiny) ** 0.25
    unit = peak if far and 0 < peak < np.inf else 1.0
    scaled = X / X.dtype.type(unit)
    mean_u = scaled.mean(axis=0)
    centred = scaled - mean_u
    mean = mean_u * unit
    left, singular_values, components = _thin_svd(centred)
    with np.errstate(over="ignore", under="ignore"):
        total_variance = float(np.sum(centred.astype(float) ** 2) / (n_samples - 1))
        total_variance = float(np.float64(total_variance) * np.float64(unit) ** 2)
        variances = (singular_values.astype(float) * np.float64(unit)) ** 2
        variances /= n_samples - 1
    with np.errstate(over="ignore"):
        variances = variances.astype(X.dtype)
    if not (np.isfinite(total_variance) and np.all(np.isfinite(variances))):
        raise ValueError(
            f"the variance of X (largest |X| {peak:.3g}) overflows {X.dtype} "
            f"precision: features above about {np.sqrt(np.finfo(X.dtype).max):.0e} "
            "in magnitude cannot be whitened; rescale X."
        )
    if rtol is None:
        rtol = max(n_samples, n_features) * np.finfo(X.dtype).eps
    top = variances[0] if variances.size else 0.0
    rank = int(np.sum(variances > rtol * top)) if top > 0 else 0
    components, variances = components[:rank], variances[:rank]
    largest = np.argmax(np.abs(components), axis=1)
    signs = np.sign(components[np.arange(rank), largest])
    scores = left[:, :rank] * (signs * np.sqrt(n_samples - 1)).astype(X.dtype)
    return mean, components * signs[:, None], variances, total_variance, scores


def select_n_components(n_components, variances, total_variance):
    """Number of whitened directions kept for an ``n_components`` setting.

    ``None`` keeps every non-null direction; an int is an exact count (at most the
    rank); a float in (0, 1) keeps the fewest leading directions whose variance
    makes up at least that fraction of the total.
    """
    rank = variances.size
    if n_components is None:
        return rank
    if isinstance(n_components, Integral):
        if n_components > rank:
            raise ValueError(
                f"n_components={n_components} exceeds the rank {rank} of the centred "
                "data: only directions with non-zero variance can be whitened. Use "
                "n_components=None to keep all of them."
            )
        return int(n_components)
    ratio = np.cumsum(variances) / total_variance
    return int(min(np.searchsorted(ratio, n_components - 1e-12) + 1, rank))


class WhiteningSVD(
    DocLinkMixin, ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator
):
    """Whiten feature vectors with the SVD of their sample covariance.

    Maps each feature vector ``y`` to ``z = S^{-1/2} U^T (y - mu_y)`` ([1]_ eq.
    (2.1)), where ``Sigma_y = U S U^T`` is the sample covariance of the learning
    set. The whitened features are uncorrelated with unit variance on the
    learning set, so the per-feature Gaussian processes of chapter 2 can be
    fitted independently.

    Parameters
    ----------
    n_components : int, float or None, default=None
        Number of whitened directions to keep. ``None`` keeps every direction
        with non-zero variance (the rank of the centred data, at most
        ``min(n_samples - 1, n_features)``); an int keeps that many leading
        directions; a float in (0, 1) keeps the fewest leading directions that
        explain at least that fraction of the total variance.
    rtol : float or None, default=None
        Directions whose variance is at most ``rtol`` times the largest are null
        and are never whitened (their ``S^{-1/2}`` would be infinite). None means
        ``max(n_samples, n_features) * eps``.

    Attributes
    ----------
    mean_ : ndarray of shape (`n_features_in_`,)
        The mean ``mu_y`` of the learning set.
    components_ : ndarray of shape (`n_components_`, `n_features_in_`)
        Principal directions ``U^T`` by decreasing variance; the largest
        absolute entry of each row is positive.
    explained_variance_ : ndarray of shape (`n_components_`,)
        The kept eigenvalues ``S`` of the sample covariance.
    explained_variance_ratio_ : ndarray of shape (`n_components_`,)
        ``explained_variance_`` over the total variance.
    n_components_ : int
        Number of whitened directions kept.
    rank_ : int
        Number of non-null directions of the learning set.
    n_features_in_ : int
        Number of features seen during ``fit``.
    feature_names_in_ : ndarray of shape (`n_features_in_`,)
        Names of features seen during ``fit``, when X has string column names.

    See Also
    --------
    sklearn.decomposition.PCA : ``PCA(whiten=True)`` computes the same map on
        full-rank data, up to the sign of each component.
    sklearn_predmodels.gaussian_process.GPFieldLocalizer : fits one GP per whitened feature.

    Notes
    -----
    **Null directions.** With ``n`` images and ``m`` features, ``n < m`` is the
    normal case (100 images, 128 features); the sample covariance then has rank
    at most ``n - 1``. A constant column has zero variance and a duplicated
    column adds a zero-variance direction (the difference of the copies); both
    lie in the null space, which is dropped by the ``rtol`` rule above. A
    constant column therefore gets weight 0 in every component, and duplicated
    columns share their weight equally. Data whose columns are all constant has
    nothing to whiten and raises a ``ValueError``.

    **Limits.** The result does not depend on the units of ``X``: data far from
    unit magnitude are divided by their largest magnitude before the SVD.
    Only variances that are not representable (features above about
    ``1e154``, or non-constant ones below about ``1e-154``, in float64;
    ``2e19`` and ``1e-19`` in float32) raise a ``ValueError`` saying so.
    Memory: the centred copy and the thin SVD, ``O(n m)``.

    The covariance is never formed: the thin SVD of the centred data gives ``U``
    and ``S`` directly, in ``O(n m min(n, m))`` operations. It is SciPy's
    LAPACK ``gesdd``, the call of ``PCA(svd_solver="full")`` (``gesvd`` if
    ``gesdd`` does not converge).

    **Sample weights.** ``fit`` takes no ``sample_weight``. A weighted mean
    and covariance in (2.1) are well defined (rows scaled by ``sqrt(w_i)`` after
    weighted centring, then the same SVD), but not implemented.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, section 2.2, eq. (2.1).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels import WhiteningSVD
    >>> rng = np.random.default_rng(0)
    >>> Y = rng.normal(size=(100, 3)) @ np.array([[2.0, 0, 0], [1, 1, 0], [0, 0, 0.1]])
    >>> Z = WhiteningSVD().fit_transform(Y)
    >>> np.allclose(np.cov(Z, rowvar=False), np.eye(3))
    True
    """

    _parameter_constraints: dict = {
        "n_components": [
            NumberInterval(Integral, 1, None, closed="left"),
            NumberInterval(RealNotInt, 0, 1, closed="neither"),
            None,
        ],
        "rtol": [NumberInterval(Real, 0, 1, closed="left"), None],
    }

    def __init__(self, n_components=None, *, rtol=None):
        self.n_components = n_components
        self.rtol = rtol

    def fit(self, X, y=None):
        """Learn the mean and whitening directions of ``X``.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Feature vectors ``y^{[i]}``, one row per image.
        y : None
            Ignored.

        Returns
        -------
        self : WhiteningSVD
            The fitted transformer.
        """
        self._fit(X)
        return self

    def fit_transform(self, X, y=None):
        """Fit to ``X`` and return it whitened, read off the SVD without a product.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Feature vectors.
        y : None
            Ignored.

        Returns
        -------
        Z : ndarray of shape (n_samples, `n_components_`)
            The whitened learning set: identity sample covariance.
        """
        return self._fit(X)

    @fit_context(prefer_skip_nested_validation=True)
    def _fit(self, X):
        X = validate_data(self, X, dtype=[np.float64, np.float32])
        if X.shape[0] < 2:
            raise ValueError(
                f"WhiteningSVD needs at least 2 samples to estimate a covariance; "
                f"got n_samples={X.shape[0]}."
            )
        mean, components, variances, total, scores = whitening_basis(X, rtol=self.rtol)
        if variances.size == 0:
            peak = float(np.max(np.abs(X)))
            if np.ptp(X, axis=0).max() > 0:
                raise ValueError(
                    f"the variance of X (largest |X| {peak:.3g}) underflows "
                    f"{X.dtype} precision: features below about "
                    f"{np.sqrt(np.finfo(X.dtype).tiny):.0e} in magnitude cannot be "
                    "whitened; rescale X."
                )
            raise ValueError(
                "Every feature of X is constant: there is no direction to whiten."
            )
        k = select_n_components(self.n_components, variances, total)
        self.mean_ = mean
        self.rank_ = variances.size
        self.components_ = components[:k]
        self.explained_variance_ = variances[:k]
        self.explained_variance_ratio_ = variances[:k] / total
        self.n_components_ = k
        return scores[:, :k]

    @property
    def _n_features_out(self):
        return self.n_components_

    def transform(self, X):
        """Whiten ``X`` with eq. (2.1).

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_features_in_`)
            Feature vectors.

        Returns
        -------
        Z : ndarray of shape (n_samples, `n_components_`)
            ``S^{-1/2} U^T (x - mu_y)`` for each row ``x``; same dtype as ``X``
            for float32 and float64 input.
        """
        check_is_fitted(self)
        X = validate_data(self, X, dtype=[np.float64, np.float32], reset=False)
        scale = np.sqrt(self.explained_variance_).astype(X.dtype, copy=False)
        return ((X - self.mean_) @ self.components_.T.astype(X.dtype)) / scale

    def inverse_transform(self, X):
        """Map whitened vectors back to feature space: ``mu_y + U S^{1/2} z``.

        Exact for vectors in the span of the kept directions (for the learning
        set itself when ``n_components_ == rank_``).

        Parameters
        ----------
        X : array-like of shape (n_samples, `n_components_`)
            Whitened vectors.

        Returns
        -------
        Y : ndarray of shape (n_samples, `n_features_in_`)
            Feature vectors.
        """
        check_is_fitted(self)
        X = self._validate_whitened(X)
        scale = np.sqrt(self.explained_variance_).astype(X.dtype, copy=False)
        return (X * scale) @ self.components_.astype(X.dtype) + self.mean_

    def _validate_whitened(self, X):
        X = check_array(X, dtype=[np.float64, np.float32], input_name="X")
        if X.shape[1] != self.n_components_:
            raise ValueError(
                f"X has {X.shape[1]} columns, but inverse_transform expects "
                f"n_components_={self.n_components_} whitened features."
            )
        return X

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.transformer_tags.preserves_dtype = ["float64", "float32"]
        return tags
