"""Sliding windows of maximum diameter curves for forecasting (seed section 5.2)."""

import numpy as np


def make_mdc_windows(curves, *, n_lags=3, horizon=1, return_groups=False):
    """Turn time series of curves into regression rows ``x = [f_{t-2}, f_{t-1}, f_t]``.

    For each series (patient, or parameter set of the simulator) of curves
    ``f_0, f_1, ...`` every window of ``n_lags`` consecutive curves gives one row
    ``x_i = [f_{t-n_lags+1}, ..., f_t]`` (oldest first, concatenated) with target
    ``y_i = f_{t+horizon}`` (seed section 5.2: with 221 sites, 663 inputs and 221
    outputs).

    Parameters
    ----------
    curves : array-like of shape (n_series, n_times, n_sites) or list of array-like
        One array of shape ``(n_times_i, n_sites)`` per series (series may differ in
        length; all share ``n_sites``). A single 2-D array is one series.
    n_lags : int, default=3
        Curves per input row (the seed uses the three most recent).
    horizon : int, default=1
        Steps ahead of the target (1: the next scan).
    return_groups : bool, default=False
        Also return the series index and the time index ``t`` of each row.

    Returns
    -------
    X : ndarray of shape (n_windows, n_lags * n_sites)
    y : ndarray of shape (n_windows, n_sites)
    groups : ndarray of shape (n_windows,), only if ``return_groups``
        Index of the series each row comes from (for group-wise splits).
    times : ndarray of shape (n_windows,), only if ``return_groups``
        Index ``t`` of the last input curve in its series.

    Raises
    ------
    ValueError
        If ``n_lags`` or ``horizon`` is not a positive int, the curves are not
        finite numbers, or series disagree in ``n_sites``. A series shorter than
        ``n_lags + horizon`` gives no rows; if none gives any, ValueError.

    References
    ----------
    Seed dissertation, section 5.2 (prediction of the maximum diameter curve).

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
    """
    for name, value in (("n_lags", n_lags), ("horizon", horizon)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise TypeError(f"{name} must be an int; got {type(value).__name__}.")
        if value < 1:
            raise ValueError(f"{name} must be >= 1; got {value}.")

    if isinstance(curves, np.ndarray) or not isinstance(curves, (list, tuple)):
        array = np.asarray(curves, dtype=float)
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
        series = [np.asarray(c, dtype=float) for c in curves]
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
        if not np.all(np.isfinite(c)):
            raise ValueError(f"series {i} contains NaN or infinite values.")

    span = n_lags + horizon
    X_parts, y_parts, groups, times = [], [], [], []
    for i, c in enumerate(series):
        n_windows = c.shape[0] - span + 1
        if n_windows <= 0:
            continue
        windows = np.lib.stride_tricks.sliding_window_view(c, span, axis=0)
        # windows: (n_windows, n_sites, span) -> lagged inputs, oldest first
        windows = np.moveaxis(windows, 2, 1)
        X_parts.append(windows[:, :n_lags].reshape(n_windows, n_lags * n_sites))
        y_parts.append(windows[:, -1])
        groups.append(np.full(n_windows, i))
        times.append(np.arange(n_lags - 1, n_lags - 1 + n_windows))
    if not X_parts:
        raise ValueError(
            f"no series has n_lags + horizon = {span} curves; no window can be made."
        )
    X = np.ascontiguousarray(np.concatenate(X_parts))
    y = np.ascontiguousarray(np.concatenate(y_parts))
    if return_groups:
        return X, y, np.concatenate(groups), np.concatenate(times)
    return X, y
