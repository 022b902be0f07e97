"""Shared helpers of the displays: the lazy matplotlib import and style merging."""

import numbers

import numpy as np

# matplotlib's short aliases of the style keywords the displays set by default
_ALIASES = {
    "c": "color",
    "ls": "linestyle",
    "lw": "linewidth",
    "ec": "edgecolor",
    "fc": "facecolor",
    "ms": "markersize",
    "mec": "markeredgecolor",
    "mfc": "markerfacecolor",
}


def check_matplotlib_support(caller_name):
    """Import matplotlib or raise an ImportError that names the ``plot`` extra.

    Parameters
    ----------
    caller_name : str
        The method that needs matplotlib, e.g. ``"TrajectoryDisplay.plot"``.

    Raises
    ------
    ImportError
        When matplotlib cannot be imported.
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise ImportError(
            f"{caller_name} requires matplotlib, which is not installed. Install "
            "the plot extra: pip install sklearn_predmodels[plot]"
        ) from exc


def style(defaults, given):
    """``defaults`` updated with the user's ``given`` keywords (aliases resolved).

    A user keyword overrides the default it aliases (``ls`` overrides
    ``linestyle``), so matplotlib never sees both.
    """
    if given is None:
        given = {}
    if not isinstance(given, dict):
        raise TypeError(f"style keywords must be a dict; got {type(given).__name__}.")
    canonical = {_ALIASES.get(k, k) for k in given}
    merged = {k: v for k, v in defaults.items() if _ALIASES.get(k, k) not in canonical}
    merged.update(given)
    return merged


def get_axes(ax):
    """``(ax, figure)``: the given axes, or a new figure with one axes.

    A new figure uses the constrained layout, which makes room for colour bars
    and for a legend placed outside the axes.
    """
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots(layout="constrained")
    return ax, ax.figure


def as_float(value, name, ndim=None, allow_nan=False):
    """``value`` as a float array, checked for its number of dimensions and finiteness.

    Raises
    ------
    ValueError
        Naming ``name`` when the array has the wrong dimensions or non-finite values.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be an array of numbers; got {value!r}.") from exc
    if ndim is not None and arr.ndim not in np.atleast_1d(ndim):
        raise ValueError(
            f"{name} must have {' or '.join(map(str, np.atleast_1d(ndim)))} "
            f"dimension(s); got shape {arr.shape}."
        )
    bad = ~np.isfinite(arr) if not allow_nan else np.isinf(arr)
    if bad.any():
        raise ValueError(
            f"{name} contains {'infinity' if allow_nan else 'NaN or infinity'}."
        )
    return arr


def check_positive(value, name):
    """``value`` as a float, or a ValueError naming ``name`` unless finite and > 0."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a positive number; got {value!r}.")
    if not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number; got {value!r}.")
    return float(value)
