"""Pure functions of the next-scan design of :class:`NextScanMixedEffects`.

The growth model of the dissertation (section 5.5.1) is a population curve in
time; to forecast a patient's next scan, :class:`NextScanMixedEffects` models the
next diameter given the last ones instead. For consecutive scans ``j - 1 -> j`` of
patient ``i``, with interval ``dt_ij = t_ij - t_i,j-1``, last value
``d = y_i,j-1``, its distance ``x = d - c`` to the training mean ``c`` of the last
values and the previous change ``delta = y_i,j-2 - y_i,j-1`` (0 without an
earlier scan):

.. math::

    y_{ij} - y_{i,j-1} = a_0 + a_1 x + \\Big(\\sum_{k=0}^{K} g_k x^k + b_i\\Big)
    \\Delta t_{ij} + c\\,\\delta_{ij} + \\gamma' w_{ij} + \\epsilon_{ij},

with the patient's random growth rate ``b_i ~ N(0, tau^2)`` (optionally a random
offset and a random dependence of the rate on ``x``), covariates ``w`` and
``epsilon ~ N(0, sigma^2)``. It is the same linear mixed model as the growth
curve's, on a different design, fitted by the same profiled (RE)ML.
"""

import numpy as np

# terms of the next-scan design that can carry a random effect, by column of
# :func:`conditional_columns`: the offset a0, the growth rate (the dt column) and
# the rate's dependence on the last value (the dt * x column)
_RANDOM_EFFECT_TERMS = {"offset": 0, "rate": 2, "rate_x": 3}

# the options of ``random_effects``
RANDOM_EFFECTS_OPTIONS = (
    "offset",
    "rate",
    "offset+rate",
    "rate+rate_x",
    "offset+rate+rate_x",
)


def previous_scans(group_index, t):
    """Order the scans by group then time and find each one's two predecessors.

    Parameters
    ----------
    group_index : ndarray of int of shape (n,)
    t : ndarray of shape (n,)

    Returns
    -------
    order : ndarray of int of shape (n,)
        Rows sorted by group, then time (stable).
    prev1, prev2 : ndarray of int of shape (n,)
        For the ``k``-th sorted row, the position (in ``order``) of the previous
        and the one before it in the same group, ``-1`` where there is none.
    """
    order = np.lexsort((t, group_index))
    g = group_index[order]
    pos = np.arange(len(order))
    prev1 = np.where(np.r_[False, g[1:] == g[:-1]], pos - 1, -1)
    prev2 = np.where(prev1 >= 0, prev1[np.maximum(prev1, 0)], -1)
    return order, prev1, prev2


def conditional_columns(last, delta, dt, covariates, degree):
    """Fixed-effects design ``[1, x, dt, dt x, ..., dt x**degree, delta, w]``.

    Parameters
    ----------
    last : ndarray of shape (n,)
        Last value minus the centre, ``x``.
    delta : ndarray of shape (n,)
        Previous change ``y_{j-2} - y_{j-1}`` (0 where there is no ``y_{j-2}``).
    dt : ndarray of shape (n,)
        Interval to the forecast scan.
    covariates : ndarray of shape (n, n_covariates)
    degree : int
        Degree of the growth rate's polynomial in ``x``.

    Returns
    -------
    design : ndarray of shape (n, 4 + degree + n_covariates)
    """
    rate = dt[:, None] * last[:, None] ** np.arange(degree + 1)[None, :]
    return np.column_stack([np.ones_like(last), last, rate, delta, covariates])


def random_effect_columns(option, degree):
    """Columns of :func:`conditional_columns` that carry random effects.

    ``option`` is one of :data:`RANDOM_EFFECTS_OPTIONS`, terms joined by "+".
    """
    names = option.split("+")
    if "rate_x" in names and degree < 1:
        raise ValueError(
            f"random_effects={option!r} puts a random effect on dt * x, which needs "
            "degree >= 1."
        )
    return tuple(_RANDOM_EFFECT_TERMS[name] for name in names)


def identifiable_columns(design, degree, re_columns):
    """Columns of the next-scan design to fit, dropping confounded ones.

    With equal intervals the offsets ``[1, x]`` are confounded with the rate terms
    ``[dt, dt x]`` (same predictions), and with two scans per group the previous
    change ``delta`` is 0 throughout: those columns are dropped (coefficient 0).
    Anything else that leaves the design rank deficient is an error.

    Parameters
    ----------
    design : ndarray of shape (n_pairs, p)
        :func:`conditional_columns`, well scaled.
    degree : int
    re_columns : sequence of int
        Columns with a random effect (never dropped).

    Returns
    -------
    keep : ndarray of int
    """
    p = design.shape[1]
    delta = 3 + degree
    for drop in ((), (0, 1), (delta,), (0, 1, delta)):
        keep = np.array([c for c in range(p) if c not in drop])
        if set(drop) & set(re_columns):
            continue
        if np.linalg.matrix_rank(design[:, keep]) == len(keep):
            return keep
    raise ValueError(
        "The next-scan design [1, x, dt, dt x, ..., delta, covariates] is rank "
        "deficient: the last values must take at least degree + 1 = "
        f"{degree + 1} distinct values, the intervals must not all be 0, and the "
        "covariates must be linearly independent of them (with equal intervals, "
        "random_effects with 'offset' is not identifiable)."
    )


def pair_features(group_index, t, y, covariates, centre):
    """Conditional features of every scan that has an earlier scan in its group.

    Returns
    -------
    rows : ndarray of int
        Original row of each pair's later scan.
    group : ndarray of int
    x, delta, dt : ndarrays
        Last value minus ``centre``, previous change, interval.
    increment : ndarray
        ``y_j - y_{j-1}``, the response.
    last : ndarray
        ``y_{j-1}``.
    covariates : ndarray of shape (n_pairs, n_covariates)
        Covariates of the later scan.
    """
    order, prev1, prev2 = previous_scans(group_index, t)
    keep = np.flatnonzero(prev1 >= 0)
    rows = order[keep]
    r1 = order[prev1[keep]]
    has2 = prev2[keep] >= 0
    r2 = np.where(has2, order[np.maximum(prev2[keep], 0)], r1)
    last = y[r1]
    delta = np.where(has2, y[r2] - last, 0.0)
    return {
        "rows": rows,
        "group": group_index[rows],
        "x": last - centre,
        "delta": delta,
        "dt": t[rows] - t[r1],
        "increment": y[rows] - last,
        "last": last,
        "covariates": covariates[rows],
    }


def last_before(hist_group, hist_t, hist_y, group, t):
    """The last two history values of ``group`` strictly before ``t``, per query row.

    Parameters
    ----------
    hist_group, hist_t, hist_y : ndarrays of shape (n_history,)
        History, any order.
    group, t : ndarrays of shape (n,)
        Query rows.

    Returns
    -------
    found : ndarray of bool of shape (n,)
        Whether the row has an earlier history scan.
    last, t_last, delta : ndarrays of shape (n,)
        Last value, its time, and ``y_{j-2} - y_{j-1}`` (0 without a second one).
    """
    n = len(group)
    found = np.zeros(n, dtype=bool)
    last, t_last = np.full(n, np.nan), np.full(n, np.nan)
    delta = np.zeros(n)
    order = np.lexsort((hist_t, hist_group))
    hg, ht, hy = hist_group[order], hist_t[order], hist_y[order]
    labels, starts = np.unique(hg, return_index=True)
    ends = np.r_[starts[1:], len(hg)]
    where = np.searchsorted(labels, group)
    known = (where < len(labels)) & (
        labels[np.minimum(where, len(labels) - 1)] == group
    )
    for k in np.flatnonzero(known):
        a, b = starts[where[k]], ends[where[k]]
        j = a + np.searchsorted(ht[a:b], t[k], side="left") - 1
        if j < a:
            continue
        found[k], last[k], t_last[k] = True, hy[j], ht[j]
        if j > a:
            delta[k] = hy[j - 1] - hy[j]
    return found, last, t_last, delta
