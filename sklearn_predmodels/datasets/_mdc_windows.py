"""Sliding windows of maximum diameter curves for forecasting (dissertation section 5.2)."""

import numpy as np

from ..utils._memory import check_memory
from ._validation import _check_array, _check_bool, _check_scalar


def make_mdc_windows(curves, *, times=None, n_lags=3, horizon=1, return_groups=False):
    """Turn time series of curves into regression rows ``x = [f_{t-2}, f_{t-1}, f_t]``.

    For each series (patient, or parameter set of the simulator) of curves
    ``f_0, f_1, ...`` every window of ``n_lags`` consecutive curves gives one row
    ``x_i = [f_{t-n_lags+1}, ..., f_t]`` (oldest first, concatenated) with target
    ``y_i = f_{t+horizon}`` ([1]_ section 5.2: with 221 sites, 663 inputs and 221
    outputs).

    With scan ``times``, every row also carries the intervals between its scans,
    so that irregular surveillance schedules are data (the dissertation's section 5.2
    assumes yearly scans; its patients' intervals vary from 0.27 to 4.69 years,
    Table 5.1). The column layout is then::

        [f_{t-n_lags+1}, ..., f_t,                      n_lags * n_sites columns
         tau_{t-n_lags+2} - tau_{t-n_lags+1}, ...,      n_lags - 1 input gaps
         tau_t - tau_{t-1},
         tau_{t+horizon} - tau_t]                       the forecast gap

    i.e. ``n_lags * n_sites + n_lags`` columns, the last ``n_lags`` of them
    intervals (in the units of ``times``), oldest first, the forecast gap last.
    :class:`~sklearn_predmodels.neural_network.MDCForecaster` reads this layout.

    Parameters
    ----------
    curves : array-like of shape (n_series, n_times, n_sites) or list of array-like
        One array of shape ``(n_times_i, n_sites)`` per series (series may differ in
        length; all share ``n_sites``). A single 2-D array is one series.
    times : array-like of shape (n_series, n_times), list of array-like or None, \
            default=None
        Scan times of each series (one strictly increasing 1-D array per series,
        as long as its curves; a single 1-D array for a single series). None
        gives curve-only rows (equally spaced scans).
    n_lags : int, default=3
        Curves per input row ([1]_ uses the three most recent).
    horizon : int, default=1
        Steps ahead of the target (1: the next scan).
    return_groups : bool, default=False
        Also return the series index and the time index ``t`` of each row.

    Returns
    -------
    X : ndarray of shape (n_windows, n_lags * n_sites) or \
            (n_windows, n_lags * (n_sites + 1))
        The second shape when ``times`` is given (intervals last, see above).
    y : ndarray of shape (n_windows, n_sites)
    groups : ndarray of shape (n_windows,), only if ``return_groups``
        Index of the series each row comes from (for group-wise splits).
    times : ndarray of shape (n_windows,), only if ``return_groups``
        Index ``t`` of the last input curve in its series.

    Raises
    ------
    TypeError
        If ``n_lags`` or ``horizon`` is not an int, ``return_groups`` not a bool,
        or the curves or times are not real numbers.
    ValueError
        If ``n_lags`` or ``horizon`` is not positive, the curves are not
        finite numbers, series disagree in ``n_sites``, or ``times`` does not
        match the curves or is not finite and strictly increasing (with intervals
        in the float range). A series shorter than ``n_lags + horizon`` gives no
        rows; if none gives any, ValueError. The rows repeat every curve up to
        ``n_lags`` times: above the memory budget
        (:func:`sklearn_predmodels.utils.memory_budget`) a
        :class:`~sklearn_predmodels.utils.MemoryBudgetError` names ``n_lags``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation, section 5.2 (prediction of the maximum diameter curve).

    Examples
    --------
    >>> import numpy as np
    >>> from sklearn_predmodels.datasets import make_mdc_windows
    >>> curves = np.arange(2 * 5 * 4, dtype=float).reshape(2, 5, 4)
    >>> X, y, groups, times = make_mdc_windows(curves, return_groups=True)
    >>> X.shape, y.shape, groups.tolist(), times.tolist()
    ((4, 12), (4, 4), [0, 0, 1, 1], [2, 3, 2, 3])
    >>> bool(np.array_equal(X[0], curves[0, :3].ravel()))
    True
    >>> times = [[0.0, 1.0, 1.5, 3.5, 4.0], [0.0, 2.0, 4.0, 6.0, 8.0]]
    >>> X, y = make_mdc_windows(curves, times=times)
    >>> X.shape, X[0, -3:].tolist()  # gaps [tau_1 - tau_0, tau_2 - tau_1, tau_3 - tau_2]
    ((4, 15), [1.0, 0.5, 2.0])
    """
    n_lags = _check_scalar(n_lags, "n_lags", low=1, integer=True)
    horizon = _check_scalar(horizon, "horizon", low=1, integer=True)
    return_groups = _check_bool(return_groups, "return_groups")

    if isinstance(curves, np.ndarray) or not isinstance(curves, (list, tuple)):
        array = _check_array(curves, "curves")
        if array.ndim == 2:
            series = [array]
        elif array.ndim == 3:
            series = list(array)
        else:
            raise ValueError(
                "curves must be 3-D (n_series, n_times, n_sites), a 2-D single "
                f"series or a list of 2-D arrays; got an array with ndim={array.ndim}."
            )
    else:
        series = [_check_array(c, f"curves (series {i})") for i, c in enumerate(curves)]
    if not series:
        raise ValueError("curves is empty.")
    n_sites = None
    for i, c in enumerate(series):
        if c.ndim != 2:
            raise ValueError(
                f"series {i} must be 2-D (n_times, n_sites); got shape {c.shape}."
            )
        if n_sites is None:
            n_sites = c.shape[1]
        elif c.shape[1] != n_sites:
            raise ValueError(
                f"series {i} has {c.shape[1]} sites, series 0 has {n_sites}."
            )

    schedules = None if times is None else _check_times(times, series)
    span = n_lags + horizon
    n_rows = float(sum(max(c.shape[0] - span + 1, 0) for c in series))
    # X and y; with times, each series' rows are copied once more to append the
    # intervals
    n_columns = n_lags * n_sites * (1 + (schedules is not None)) + n_lags + n_sites
    check_memory(
        8.0 * n_rows * n_columns,
        f"the {n_rows:.0f} windows of n_lags={n_lags} curves of {n_sites} sites",
        "lower n_lags or give fewer, shorter series",
    )
    X_parts, y_parts, groups, t_index = [], [], [], []
    for i, c in enumerate(series):
        n_windows = c.shape[0] - span + 1
        if n_windows <= 0:
            continue
        windows = np.lib.stride_tricks.sliding_window_view(c, span, axis=0)
        # windows: (n_windows, n_sites, span) -> lagged inputs, oldest first
        windows = np.moveaxis(windows, 2, 1)
        rows = windows[:, :n_lags].reshape(n_windows, n_lags * n_sites)
        if schedules is not None:
            rows = np.hstack([rows, _window_gaps(schedules[i], n_lags, horizon)])
        X_parts.append(rows)
        y_parts.append(windows[:, -1])
        groups.append(np.full(n_windows, i))
        t_index.append(np.arange(n_lags - 1, n_lags - 1 + n_windows))
    if not X_parts:
        raise ValueError(
            f"no series has n_lags + horizon = {span} curves; no window can be made."
        )
    X = np.ascontiguousarray(np.concatenate(X_parts))
    y = np.ascontiguousarray(np.concatenate(y_parts))
    if return_groups:
        return X, y, np.concatenate(groups), np.concatenate(t_index)
    return X, y


def _check_times(times, series):
    """One strictly increasing, finite 1-D float array per series."""
    if isinstance(times, np.ndarray) or not isinstance(times, (list, tuple)):
        array = _check_array(times, "times")
        if array.ndim == 1 and len(series) == 1:
            schedules = [array]
        elif array.ndim == 2:
            schedules = list(array)
        else:
            raise ValueError(
                "times must be 2-D (n_series, n_times), a list of 1-D arrays (one "
                f"per series) or 1-D for a single series; got ndim={array.ndim}."
            )
    else:
        schedules = [
            _check_array(t, f"times (series {i})") for i, t in enumerate(times)
        ]
        if len(schedules) != len(series) and len(series) == 1:
            schedules = [_check_array(times, "times")]
    if len(schedules) != len(series):
        raise ValueError(
            f"times has {len(schedules)} schedules but curves has {len(series)} series."
        )
    for i, (t, c) in enumerate(zip(schedules, series)):
        if t.shape != (c.shape[0],):
            raise ValueError(
                f"times of series {i} must have shape ({c.shape[0]},), one time per "
                f"curve; got shape {t.shape}."
            )
        with np.errstate(over="ignore"):
            gaps = np.diff(t)
        if np.any(gaps <= 0):
            raise ValueError(f"times of series {i} must be strictly increasing.")
        if not np.all(np.isfinite(gaps)):
            raise ValueError(
                f"times of series {i} span more than the float range: their "
                "intervals overflow."
            )
    return schedules


def _window_gaps(t, n_lags, horizon):
    """Per window: the ``n_lags - 1`` input gaps, then the forecast gap."""
    n_windows = t.size - n_lags - horizon + 1
    start = np.arange(n_windows)
    last = start + n_lags - 1
    gaps = [t[start + k + 1] - t[start + k] for k in range(n_lags - 1)]
    gaps.append(t[last + horizon] - t[last])
    return np.column_stack(gaps)
