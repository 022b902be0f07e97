"""Irregular surveillance schedules drawn like the Chichester screening trial's."""

from numbers import Integral

import numpy as np

from ..utils._memory import check_memory
from ._validation import (
    _ArgumentTypeError,
    _check_array,
    _check_random_state,
    _check_scalar,
    _is_bool,
    _n_elements,
)

__all__ = ["draw_scan_intervals", "make_scan_schedules"]

# Quantiles at probabilities 0, 0.025, ..., 1 of the intervals (years) between
# consecutive measured scans of one man in the Chichester AAA screening trial
# (R package msm, data ``aneur``; 838 men): rows with ``diam > 0`` (0 codes a
# missing measurement), each man's artificial first row at age 60 dropped, and
# intervals in [0.1, 5] years kept (2,566 of 2,652). The trial scanned small
# aneurysms every two years, larger ones yearly and the largest every three
# months, hence the modes near 0.25, 1 and 2 years. tests/datasets/test_mdc_growth.py
# recomputes them from the shared CSV.
CHICHESTER_INTERVAL_QUANTILES = np.array(
    [0.104, 0.2, 0.247, 0.26, 0.297, 0.499, 0.962, 0.986, 1.0, 1.016, 1.036]
    + [1.115, 1.937, 1.951, 1.956, 1.964, 1.973, 1.975, 1.981, 1.984, 1.992]
    + [1.993, 1.995, 1.995, 2.0, 2.003, 2.005, 2.014, 2.014, 2.019, 2.022]
    + [2.03, 2.033, 2.038, 2.044, 2.052, 2.063, 2.078, 2.112, 2.254, 4.825]
)


def draw_scan_intervals(size, *, random_state=None):
    """Draw intervals between surveillance scans (years) like real ones.

    Inverse-CDF sampling from the piecewise-linear quantile function through
    ``CHICHESTER_INTERVAL_QUANTILES`` (the 41 quantiles of the 2,566 intervals
    between measured scans of the Chichester screening trial): the draws follow
    the trial's intervals (median 1.99 years, modes near 0.25, 1 and 2 years,
    range 0.10-4.83 years) up to the linear interpolation between quantiles.
    The patients of [1]_ (Table 5.1) were scanned at intervals of 0.27-4.69 years.

    Parameters
    ----------
    size : int or tuple of int
        Shape of the output (non-negative ints).
    random_state : int, RandomState instance, numpy Generator or None, \
            default=None

    Returns
    -------
    intervals : ndarray of shape ``size``
        Positive intervals in years.

    Raises
    ------
    TypeError
        If ``size`` is not an int or a tuple of ints (bools included) or
        ``random_state`` is not a seed, RandomState or Generator.
    ValueError
        If ``size`` is negative, or the draws exceed the memory budget
        (:class:`~sklearn_predmodels.utils.MemoryBudgetError`).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 5, Table 5.1.

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import draw_scan_intervals
    >>> gaps = draw_scan_intervals(10_000, random_state=0)
    >>> round(float(np.median(gaps)), 1), bool(gaps.min() >= 0.104)
    (2.0, True)
    """
    shape = _check_size(size)
    rng = _check_random_state(random_state, generator=True)
    # the uniform draws and the interpolated intervals
    check_memory(
        8.0 * 2 * _n_elements(shape),
        f"the intervals of size={size!r}",
        "draw fewer intervals at once",
    )
    u = rng.uniform(size=shape)
    probs = np.linspace(0.0, 1.0, CHICHESTER_INTERVAL_QUANTILES.size)
    return np.interp(u, probs, CHICHESTER_INTERVAL_QUANTILES)


def _check_size(size):
    """``size`` as a tuple of non-negative ints."""
    dims = (size,) if isinstance(size, Integral) or _is_bool(size) else size
    if not isinstance(dims, (tuple, list)) or any(
        _is_bool(d) or not isinstance(d, Integral) for d in dims
    ):
        raise _ArgumentTypeError(
            f"size must be an int or a tuple of ints; got {size!r}."
        )
    if any(d < 0 for d in dims):
        raise ValueError(f"size must be non-negative; got {size!r}.")
    return tuple(int(d) for d in dims)


def make_scan_schedules(n_series, n_scans, *, start=0.0, random_state=None):
    """Scan times of ``n_series`` series on irregular surveillance schedules.

    Each schedule starts at its entry of ``start`` and adds ``n_scans - 1``
    intervals from :func:`draw_scan_intervals`.

    Parameters
    ----------
    n_series : int
        Number of schedules (patients, or parameter sets of a simulator).
    n_scans : int
        Scans per schedule (>= 1).
    start : float or array-like of shape (n_series,), default=0.0
        Time of each first scan (e.g. years since the onset of the damage).
    random_state : int, RandomState instance, numpy Generator or None, \
            default=None

    Returns
    -------
    times : ndarray of shape (n_series, n_scans)
        Strictly increasing scan times, one row per series.

    Raises
    ------
    TypeError
        If ``n_series`` or ``n_scans`` is not an int, or ``start`` not numbers.
    ValueError
        If ``n_series`` or ``n_scans`` is below 1, ``start`` is not finite, has the
        wrong shape or is so large that the intervals vanish in its rounding, or
        the schedules exceed the memory budget
        (:class:`~sklearn_predmodels.utils.MemoryBudgetError`).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import make_scan_schedules
    >>> times = make_scan_schedules(3, 5, start=2.0, random_state=0)
    >>> times.shape, times[:, 0].tolist(), bool(np.all(np.diff(times) > 0))
    ((3, 5), [2.0, 2.0, 2.0], True)
    """
    n_series = _check_scalar(n_series, "n_series", low=1, integer=True)
    n_scans = _check_scalar(n_scans, "n_scans", low=1, integer=True)
    start = _check_array(start, "start")
    if start.ndim > 1 or (start.ndim == 1 and start.size != n_series):
        raise ValueError(
            f"start must be a number or have shape ({n_series},); got {start.shape}."
        )
    # the draws and the intervals, then their cumulative sums and the schedules
    check_memory(
        8.0 * 4 * float(n_series) * float(n_scans),
        f"the (n_series, n_scans) schedules for n_series={n_series} and "
        f"n_scans={n_scans}",
        "draw fewer or shorter schedules",
    )
    gaps = draw_scan_intervals((n_series, n_scans - 1), random_state=random_state)
    offsets = np.concatenate([np.zeros((n_series, 1)), np.cumsum(gaps, axis=1)], 1)
    times = np.broadcast_to(start, (n_series,))[:, None] + offsets
    if n_scans > 1 and not np.all(np.diff(times, axis=1) > 0):
        raise ValueError(
            f"start of magnitude {np.max(np.abs(start)):.3g} is too large for the "
            "intervals of about a year to change it in double precision: give the "
            "times of the first scans in years since an onset."
        )
    return times
