"""SobolDisplay: first-order and total Sobol indices of a PCMSurrogate (dissertation ch. 5)."""

from numbers import Integral

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, get_axes, style

__all__ = ["SobolDisplay", "aggregate_sobol"]


def aggregate_sobol(first_order, total, variance):
    """Variance-weighted Sobol indices of a vector output.

    ``S_i = sum_j V_j S_ij / sum_j V_j`` over outputs ``j`` of variance ``V_j``:
    the share of the summed output variance (the trace of its covariance) due
    to input ``i`` (Gamboa et al., 2014). Outputs of zero variance (NaN indices)
    carry no weight.

    Parameters
    ----------
    first_order, total : ndarray of shape (n_inputs, n_outputs)
    variance : ndarray of shape (n_outputs,)

    Returns
    -------
    first_order, total : ndarray of shape (n_inputs,)
    """
    variance = np.asarray(variance, dtype=float)
    keep = variance > 0
    if not keep.any():
        n = first_order.shape[0]
        return np.full(n, np.nan), np.full(n, np.nan)
    w = variance[keep] / variance[keep].sum()
    return first_order[:, keep] @ w, total[:, keep] @ w


# rounding slack of indices computed as ratios of sums of squares
_INDEX_TOL = 1e-9


def _check_indices(first, total):
    """ValueError unless ``0 <= first_order <= total <= 1`` (NaN: zero variance).

    The first-order index counts the variance of one input's own terms, the
    total index adds its interactions, and both are shares of the variance.
    """
    known = ~(np.isnan(first) | np.isnan(total))
    if np.any(np.isnan(first) != np.isnan(total)):
        raise ValueError(
            "first_order and total must be NaN at the same inputs (an output of "
            "zero variance has neither)."
        )
    f, t = first[known], total[known]
    for name, values in (("first_order", f), ("total", t)):
        if np.any((values < -_INDEX_TOL) | (values > 1 + _INDEX_TOL)):
            raise ValueError(
                f"{name} must hold Sobol indices in [0, 1] (shares of the output "
                f"variance); got {values.tolist()}."
            )
    bad = f > t + _INDEX_TOL
    if np.any(bad):
        i = int(np.flatnonzero(known)[np.flatnonzero(bad)[0]])
        raise ValueError(
            f"first_order[{i}] = {first[i]:.6g} exceeds total[{i}] = {total[i]:.6g}: "
            "a total index includes the first-order one (first_order <= total)."
        )


class SobolDisplay:
    """Bar chart of the first-order and total Sobol indices of each input.

    The first-order index ``S_i`` is the share of the output variance due to
    input ``i`` alone, the total index ``S_Ti`` adds every interaction with
    ``i``; ``S_Ti - S_i`` is the interaction part. For a polynomial-chaos
    surrogate they are sums of squared orthonormal coefficients ([2]_), the
    indices of [1]_ section 5.3.

    Build it with :meth:`from_estimator` (a fitted
    :class:`~sklearn_predmodels.surrogate.PCMSurrogate`) or with the
    constructor and :meth:`plot`. There is no ``from_predictions``: Sobol
    indices are not a function of a set of predictions but of the surrogate's
    expansion coefficients (or of a dedicated sampling design); indices
    computed elsewhere go to the constructor.

    Parameters
    ----------
    first_order : array-like of shape (n_inputs,)
        First-order index of each input, in [0, 1] (NaN: zero variance).
    total : array-like of shape (n_inputs,)
        Total index of each input, at least its first-order index.
    feature_names : list of str or None, default=None
        Input names (default ``x0, x1, ...``).
    title : str or None, default=None
        Title of the axes.

    Attributes
    ----------
    bars_first_ : matplotlib BarContainer
        Heights ``first_order``.
    bars_total_ : matplotlib BarContainer
        Heights ``total``.
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.surrogate.PCMSurrogate : ``sobol_indices()``.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 5, section 5.3 (eq. (5.12)).
    .. [2] B. Sudret, "Global sensitivity analysis using polynomial chaos
       expansions", Reliab. Eng. Syst. Saf. 93, 2008.
    .. [3] F. Gamboa, A. Janon, T. Klein, A. Lagnoux, "Sensitivity analysis for
       multidimensional and functional outputs", Electron. J. Stat. 8, 2014.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from scipy import stats
    >>> from sklearn_predmodels.surrogate import PCMSurrogate
    >>> from sklearn_predmodels.plotting import SobolDisplay
    >>> pcm = PCMSurrogate([stats.uniform(0, 1), stats.uniform(0, 1)], order=3)
    >>> X = pcm.collocation_points()
    >>> pcm = pcm.fit(X, X[:, 0] + 2 * X[:, 1])   # S = (1/5, 4/5)
    >>> disp = SobolDisplay.from_estimator(pcm)
    >>> [round(float(b.get_height()), 6) for b in disp.bars_first_]
    [0.2, 0.8]
    """

    def __init__(self, *, first_order, total, feature_names=None, title=None):
        self.first_order = first_order
        self.total = total
        self.feature_names = feature_names
        self.title = title

    def plot(
        self,
        ax=None,
        *,
        name=None,
        first_kwargs=None,
        total_kwargs=None,
        width=0.38,
        **kwargs,
    ):
        """Draw the two bars per input.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Title of the axes, e.g. the model's name (default: ``title``).
        first_kwargs, total_kwargs : dict or None, default=None
            Keywords of the first-order and total ``bar`` calls; they override
            ``kwargs``.
        width : float, default=0.38
            Width of each bar.
        **kwargs : dict
            Keywords of both ``bar`` calls (e.g. ``edgecolor``, ``alpha``).

        Returns
        -------
        display : SobolDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        first = as_float(self.first_order, "first_order", ndim=1, allow_nan=True)
        total = as_float(self.total, "total", ndim=1, allow_nan=True)
        if first.shape != total.shape:
            raise ValueError(
                f"first_order and total must have the same shape; got {first.shape} "
                f"and {total.shape}."
            )
        _check_indices(first, total)
        names = self.feature_names
        if names is None:
            names = [f"x{i}" for i in range(len(first))]
        names = [str(n) for n in names]
        if len(names) != len(first):
            raise ValueError(
                f"feature_names must have {len(first)} entries; got {len(names)}."
            )
        ax, fig = get_axes(ax)
        pos = np.arange(len(first))
        self.bars_first_ = ax.bar(
            pos - width / 2,
            first,
            width,
            **style(style({"label": "first order"}, kwargs), first_kwargs),
        )
        self.bars_total_ = ax.bar(
            pos + width / 2,
            total,
            width,
            **style(style({"label": "total"}, kwargs), total_kwargs),
        )
        ax.set_xticks(pos, names)
        ax.set_ylim(0.0, 1.05)
        ax.set_xlabel("input")
        ax.set_ylabel("Sobol index")
        title = self.title if name is None else name
        if title:
            ax.set_title(title)
        ax.legend(loc="best")
        self.ax_, self.figure_ = ax, fig
        return self

    @classmethod
    def from_estimator(
        cls, estimator, *, output=None, feature_names=None, ax=None, name=None, **kwargs
    ):
        """Indices of a fitted PCMSurrogate (``sobol_indices()``).

        Parameters
        ----------
        estimator : PCMSurrogate
            Fitted.
        output : int or None, default=None
            For several outputs (a diameter curve), the output whose indices
            are drawn; None draws the variance-weighted indices of the whole
            output vector (``aggregate_sobol``). Ignored for one output.
        feature_names : list of str or None, default=None
            None uses the estimator's ``feature_names_in_`` when it has them.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Title of the axes; None describes the output drawn (for several
            outputs) or draws no title.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : SobolDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        if not hasattr(estimator, "sobol_indices"):
            raise TypeError(
                "estimator must be a PCMSurrogate (with sobol_indices); got "
                f"{type(estimator).__name__}."
            )
        check_is_fitted(estimator)
        first, total = estimator.sobol_indices()
        title = None
        if np.ndim(first) == 2:
            n_out = first.shape[1]
            if output is None:
                variance = np.broadcast_to(estimator.variance_, (n_out,))
                first, total = aggregate_sobol(first, total, variance)
                title = f"variance-weighted over {n_out} outputs"
            else:
                if isinstance(output, bool) or not isinstance(output, Integral):
                    raise TypeError(f"output must be an int or None; got {output!r}.")
                if not 0 <= output < n_out:
                    raise ValueError(f"output must lie in [0, {n_out}); got {output}.")
                first, total = first[:, output], total[:, output]
                title = f"output {output}"
        if feature_names is None:
            names = getattr(estimator, "feature_names_in_", None)
            feature_names = None if names is None else list(names)
        display = cls(
            first_order=first, total=total, feature_names=feature_names, title=title
        )
        return display.plot(ax=ax, name=name, **kwargs)
