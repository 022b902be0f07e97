"""The scikit-learn estimator checks that an estimator fails by design, with why."""

__all__ = ["expected_failed_checks"]


def expected_failed_checks(estimator):
    """Return the ``check_estimator`` checks ``estimator`` fails by design.

    Pass the result to :func:`sklearn.utils.estimator_checks.check_estimator`
    or :func:`~sklearn.utils.estimator_checks.parametrize_with_checks` as
    ``expected_failed_checks``: those checks are then reported as expected
    failures (``xfail``) with the reason, and every other check must pass.

    Most estimators of this package pass every check and get an empty dict.
    ``KalmanSmoother`` is the exception: it reads ``X`` as one time-ordered
    sequence with the columns ``[obs_x, obs_y, u, eta, dt]`` (``dt >= 0``, rows
    with NaN observations are missing fixes) and ``y`` as planar positions, so
    the checks that fit generic random data or reorder or subsample rows cannot
    apply to it.

    Parameters
    ----------
    estimator : estimator instance or class
        A public estimator of ``sklearn_predmodels``.

    Returns
    -------
    checks : dict of str to str
        Check name (a function of :mod:`sklearn.utils.estimator_checks`) to the
        reason it fails. A new dict on each call.

    Examples
    --------
    >>> from sklearn_predmodels.filtering import KalmanSmoother
    >>> from sklearn_predmodels.utils import expected_failed_checks
    >>> reasons = expected_failed_checks(KalmanSmoother())
    >>> print(reasons["check_methods_sample_order_invariance"][:40])
    a sequence model: each row is a time ste
    >>> from sklearn_predmodels.decomposition import WhiteningSVD
    >>> expected_failed_checks(WhiteningSVD)
    {}
    """
    from ._test_common import get_spec

    return dict(get_spec(estimator).expected_failed_checks)
