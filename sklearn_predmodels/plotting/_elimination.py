"""EliminationPathDisplay: validation RMSE along backward elimination (dissertation 2.3)."""

from numbers import Integral

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, get_axes, style

__all__ = ["EliminationPathDisplay"]


class EliminationPathDisplay:
    """Validation RMSE (2.12) of the elimination path against the number of features.

    ``rmse_path[k]`` is the RMSE of the path's subset of ``k`` features; entry
    0 is the error of the median position (no features), drawn as the trivial
    baseline; the selected size ([1]_ eq. (2.14)) is marked.

    Build it with :meth:`from_estimator` (a fitted
    :class:`~sklearn_predmodels.feature_selection.BackwardElimination`) or with
    the constructor and :meth:`plot`. There is no ``from_predictions``: each
    point of the path is the validation error of a localizer refitted on a
    different feature subset chosen by the elimination itself, not a function
    of one set of predictions; a path computed elsewhere goes to the
    constructor as ``rmse_path``.

    Parameters
    ----------
    rmse_path : array-like of shape (n_features + 1,)
        RMSE per subset size; NaN for sizes not reached.
    n_features_selected : int or None, default=None
        The selected size, marked on the path.
    estimator_name : str or None, default=None
        Label of the path.

    Attributes
    ----------
    line_ : matplotlib Line2D
        The path; its data are ``(k, rmse_path[k])`` for ``k >= 1``.
    selected_ : matplotlib Line2D or None
        Marker at the selected size.
    baseline_line_ : matplotlib Line2D or None
        Horizontal line at ``rmse_path[0]`` (when finite).
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.feature_selection.BackwardElimination : Computes the path.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, eqs. (2.12)-(2.14).

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from sklearn_predmodels.plotting import EliminationPathDisplay
    >>> disp = EliminationPathDisplay(rmse_path=[2.0, 1.2, 0.5, 0.7],
    ...                               n_features_selected=2).plot()
    >>> disp.selected_.get_xydata().tolist()
    [[2.0, 0.5]]
    """

    def __init__(self, *, rmse_path, n_features_selected=None, estimator_name=None):
        self.rmse_path = rmse_path
        self.n_features_selected = n_features_selected
        self.estimator_name = estimator_name

    def plot(
        self,
        ax=None,
        *,
        name=None,
        selected_kwargs=None,
        baseline_kwargs=None,
        **kwargs,
    ):
        """Draw the path, the selected size and the no-feature baseline.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label of the path (default: ``estimator_name``).
        selected_kwargs, baseline_kwargs : dict or None, default=None
            Keywords of the selected-size marker and of the baseline line.
        **kwargs : dict
            Keywords of the path's ``plot``.

        Returns
        -------
        display : EliminationPathDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        path = as_float(self.rmse_path, "rmse_path", ndim=1, allow_nan=True)
        if len(path) < 2:
            raise ValueError(
                f"rmse_path must have at least 2 entries (sizes 0 and 1); got {len(path)}."
            )
        if np.any(path[np.isfinite(path)] < 0):
            raise ValueError("rmse_path must be non-negative.")
        k_sel = self.n_features_selected
        if k_sel is not None:
            if isinstance(k_sel, bool) or not isinstance(k_sel, Integral):
                raise TypeError(
                    f"n_features_selected must be an int or None; got {k_sel!r}."
                )
            if not 1 <= k_sel < len(path) or not np.isfinite(path[k_sel]):
                raise ValueError(
                    f"n_features_selected must be a size on the path (1..{len(path) - 1} "
                    f"with a finite RMSE); got {k_sel}."
                )
        ax, fig = get_axes(ax)
        name = self.estimator_name if name is None else name
        sizes = np.arange(len(path))
        kw = style(
            {"marker": "o", "markersize": 3, "label": name or "validation RMSE"}, kwargs
        )
        (self.line_,) = ax.plot(sizes[1:], path[1:], **kw)
        self.baseline_line_ = None
        if np.isfinite(path[0]):
            kw = style(
                {
                    "color": "tab:gray",
                    "linestyle": "--",
                    "label": "median position (no features)",
                },
                baseline_kwargs,
            )
            self.baseline_line_ = ax.axhline(path[0], **kw)
        self.selected_ = None
        if k_sel is not None:
            kw = style(
                {
                    "color": "tab:red",
                    "marker": "*",
                    "markersize": 14,
                    "linestyle": "none",
                    "label": f"selected: {k_sel} features",
                },
                selected_kwargs,
            )
            (self.selected_,) = ax.plot([k_sel], [path[k_sel]], **kw)
        from matplotlib.ticker import MaxNLocator

        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("number of features")
        ax.set_ylabel("validation RMSE")
        ax.legend(loc="best")
        self.ax_, self.figure_ = ax, fig
        return self

    @classmethod
    def from_estimator(cls, estimator, *, ax=None, name=None, **kwargs):
        """Path of a fitted BackwardElimination (``rmse_path_``, ``n_features_``).

        Parameters
        ----------
        estimator : BackwardElimination
            Fitted.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label; None names the wrapped localizer.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : EliminationPathDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        check_is_fitted(estimator)
        if not hasattr(estimator, "rmse_path_"):
            raise TypeError(
                "estimator must be a fitted BackwardElimination (with rmse_path_); "
                f"got {type(estimator).__name__}."
            )
        if name is None:
            inner = getattr(estimator, "estimator_", None)
            name = type(inner).__name__ if inner is not None else None
        display = cls(
            rmse_path=estimator.rmse_path_,
            n_features_selected=int(estimator.n_features_),
            estimator_name=name,
        )
        return display.plot(ax=ax, name=name, **kwargs)
