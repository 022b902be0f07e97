"""DiameterForecastDisplay: forecast diameter curves with interval bands (dissertation ch. 5)."""

import inspect

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, check_positive, get_axes, style

__all__ = ["DiameterForecastDisplay"]


def _as_curves(value, name, n_sites):
    arr = as_float(value, name, ndim=(1, 2))
    arr = arr[None] if arr.ndim == 1 else arr
    if arr.shape[1] != n_sites:
        raise ValueError(
            f"{name} must have {n_sites} values per curve (the length of x); got "
            f"shape {np.shape(value)}."
        )
    return arr


class DiameterForecastDisplay:
    """Forecast curves with ``+-n_std`` standard-deviation bands, truth and history.

    Figure 5.6 of [1]_ (true and predicted maximum diameter curves): one or
    several forecasts ``y_pred`` over ``x`` (centerline sites for
    :class:`~sklearn_predmodels.neural_network.MDCForecaster`, or times for a
    :class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth` growth curve),
    each with the band ``y_pred +- n_std y_std`` when ``y_std`` is given, the
    true curves, and the history (earlier curves on the same ``x``, or earlier
    scans as points).

    Build it with :meth:`from_estimator` (a fitted MDCForecaster, a
    MixedEffectsGrowth or any regressor), with :meth:`from_predictions`
    (arrays) or with the constructor and :meth:`plot`. The bands are drawn
    above the history and below the forecasts, shaded with an edge line in
    the forecast's colour, so that a narrow band still shows.

    Parameters
    ----------
    x : array-like of shape (n_sites,)
        Abscissa of the curves.
    y_pred : array-like of shape (n_sites,) or (n_curves, n_sites)
        Forecast curves.
    y_std : array-like of the shape of y_pred, or None, default=None
        Predictive standard deviations.
    y_true : array-like of the shape of y_pred, or None, default=None
        True curves.
    history : array-like of shape (n_history, n_sites), (x_history, y_history) \
            or None, default=None
        Earlier curves on ``x`` (drawn oldest lightest), or a pair of 1-D
        arrays: earlier observations drawn as points (a patient's scans).
    estimator_name : str or None, default=None
        Label of the forecasts.
    xlabel : str, default="centerline position"
        Label of the x axis.
    ylabel : str, default="diameter"
        Label of the y axis.

    Attributes
    ----------
    lines_ : list of matplotlib Line2D
        One per forecast curve.
    fills_ : list of matplotlib PolyCollection
        The bands, one per curve (empty without ``y_std``).
    true_lines_ : list of matplotlib Line2D
    history_ : list of matplotlib Line2D, or list of one PathCollection
        The history curves, or the history points.
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.neural_network.MDCForecaster : Next-curve forecasts.
    sklearn_predmodels.linear_model.MixedEffectsGrowth : Growth curves.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 5, section 5.5, Figure 5.6, Table 5.4.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from sklearn_predmodels.plotting import DiameterForecastDisplay
    >>> x = np.linspace(0, 10, 5)
    >>> disp = DiameterForecastDisplay.from_predictions(
    ...     x, 3 + 0.1 * x, y_std=np.full(5, 0.2), y_true=3.1 + 0.1 * x)
    >>> disp.lines_[0].get_ydata().tolist()
    [3.0, 3.25, 3.5, 3.75, 4.0]
    """

    def __init__(
        self,
        *,
        x,
        y_pred,
        y_std=None,
        y_true=None,
        history=None,
        estimator_name=None,
        xlabel="centerline position",
        ylabel="diameter",
    ):
        self.x = x
        self.y_pred = y_pred
        self.y_std = y_std
        self.y_true = y_true
        self.history = history
        self.estimator_name = estimator_name
        self.xlabel = xlabel
        self.ylabel = ylabel

    def _checked(self):
        x = as_float(self.x, "x", ndim=1)
        y_pred = _as_curves(self.y_pred, "y_pred", len(x))
        out = {"x": x, "y_pred": y_pred, "y_std": None, "y_true": None}
        for name in ("y_std", "y_true"):
            value = getattr(self, name)
            if value is None:
                continue
            arr = _as_curves(value, name, len(x))
            if arr.shape != y_pred.shape:
                raise ValueError(
                    f"{name} must have the shape of y_pred {np.shape(self.y_pred)}; "
                    f"got {np.shape(value)}."
                )
            out[name] = arr
        if out["y_std"] is not None and np.any(out["y_std"] < 0):
            raise ValueError("y_std must be non-negative.")
        history = self.history
        if history is None:
            out["history"] = None
        elif isinstance(history, tuple):
            if len(history) != 2:
                raise ValueError(
                    "history as a tuple must be (x_history, y_history); got "
                    f"{len(history)} items."
                )
            xh = as_float(history[0], "history[0] (x_history)", ndim=1)
            yh = as_float(history[1], "history[1] (y_history)", ndim=1)
            if xh.shape != yh.shape:
                raise ValueError(
                    f"x_history and y_history must have the same length; got "
                    f"{xh.shape} and {yh.shape}."
                )
            out["history"] = (xh, yh)
        else:
            out["history"] = _as_curves(history, "history", len(x))
        return out

    def plot(
        self,
        ax=None,
        *,
        n_std=2.0,
        name=None,
        band_kwargs=None,
        true_kwargs=None,
        history_kwargs=None,
        **kwargs,
    ):
        """Draw the forecasts, their bands, the truth and the history.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        n_std : float, default=2.0
            Half-width of the bands in standard deviations (2: about 95% for
            Gaussian errors).
        name : str or None, default=None
            Label of the forecasts (default: ``estimator_name``).
        band_kwargs, true_kwargs, history_kwargs : dict or None, default=None
            Keywords of ``fill_between``, of the true curves' ``plot`` and of
            the history (``plot`` for curves, ``scatter`` for points).
        **kwargs : dict
            Keywords of the forecasts' ``plot``.

        Returns
        -------
        display : DiameterForecastDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        n_std = check_positive(n_std, "n_std")
        data = self._checked()
        ax, fig = get_axes(ax)
        name = (self.estimator_name if name is None else name) or "forecast"
        x = data["x"]
        n_curves = len(data["y_pred"])

        self.history_ = []
        history = data["history"]
        if isinstance(history, tuple):
            kw = style(
                {"color": "black", "marker": "o", "label": "history"}, history_kwargs
            )
            self.history_.append(ax.scatter(*history, **kw))
        elif history is not None:
            shades = np.linspace(0.8, 0.4, len(history))
            for i, curve in enumerate(history):
                kw = style(
                    {
                        "color": str(shades[i]),
                        "linewidth": 1.0,
                        "label": "history" if i == 0 else None,
                    },
                    history_kwargs,
                )
                self.history_.extend(ax.plot(x, curve, **kw))

        self.lines_, self.fills_, self.true_lines_ = [], [], []
        for i in range(n_curves):
            label = name if n_curves == 1 else f"{name} {i + 1}"
            (line,) = ax.plot(
                x, data["y_pred"][i], **style({"label": label, "zorder": 3}, kwargs)
            )
            self.lines_.append(line)
            if data["y_std"] is not None:
                half = n_std * data["y_std"][i]
                kw = style(
                    {
                        "facecolor": line.get_color(),
                        "edgecolor": line.get_color(),
                        "alpha": 0.3,
                        "linewidth": 0.8,
                        "zorder": 2.5,
                        "label": f"+-{n_std:g} sd" if i == 0 else None,
                    },
                    band_kwargs,
                )
                self.fills_.append(
                    ax.fill_between(
                        x, data["y_pred"][i] - half, data["y_pred"][i] + half, **kw
                    )
                )
            if data["y_true"] is not None:
                kw = style(
                    {
                        "color": line.get_color(),
                        "linestyle": "--",
                        "zorder": 3,
                        "label": "truth" if n_curves == 1 else f"truth {i + 1}",
                    },
                    true_kwargs,
                )
                self.true_lines_.extend(ax.plot(x, data["y_true"][i], **kw))
        ax.set_xlabel(self.xlabel)
        ax.set_ylabel(self.ylabel)
        ax.legend(loc="best")
        self.ax_, self.figure_ = ax, fig
        return self

    @classmethod
    def from_predictions(
        cls,
        x,
        y_pred,
        *,
        y_std=None,
        y_true=None,
        history=None,
        n_std=2.0,
        ax=None,
        name=None,
        xlabel="centerline position",
        ylabel="diameter",
        **kwargs,
    ):
        """Draw forecasts given as arrays (from any estimator).

        Parameters
        ----------
        x : array-like of shape (n_sites,)
            Abscissa of the curves.
        y_pred : array-like of shape (n_sites,) or (n_curves, n_sites)
            Forecast curves.
        y_std : array-like of the shape of y_pred, or None, default=None
            Predictive standard deviations (the bands).
        y_true : array-like of the shape of y_pred, or None, default=None
            True curves.
        history : array-like of shape (n_history, n_sites), (x_history, \
                y_history) or None, default=None
            Earlier curves on ``x``, or earlier observations as points.
        n_std : float, default=2.0
            Half-width of the bands in standard deviations.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label of the forecasts (None: ``"forecast"``).
        xlabel, ylabel : str
            Axis labels (defaults ``"centerline position"``, ``"diameter"``).
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : DiameterForecastDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_predictions")
        display = cls(
            x=x,
            y_pred=y_pred,
            y_std=y_std,
            y_true=y_true,
            history=history,
            estimator_name=name,
            xlabel=xlabel,
            ylabel=ylabel,
        )
        return display.plot(ax=ax, n_std=n_std, **kwargs)

    @classmethod
    def from_estimator(
        cls,
        estimator,
        X,
        y=None,
        *,
        X_history=None,
        y_history=None,
        x=None,
        n_std=2.0,
        ax=None,
        name=None,
        xlabel=None,
        ylabel="diameter",
        **kwargs,
    ):
        """Forecasts of a fitted estimator, with its predictive bands.

        The curves are ``estimator.predict(X)`` (with ``return_std=True`` when
        ``predict`` takes it: the bands), or, given a history,
        ``estimator.forecast(X_history, y_history, X, return_std=True)`` (a
        :class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth` growth
        curve of a new patient).

        - A 2-D prediction (one curve per row of ``X``, as an
          :class:`~sklearn_predmodels.neural_network.MDCForecaster` gives) is
          drawn over the sites ``x``; for a one-row ``X`` of an MDCForecaster
          the window's input curves are the history.
        - A 1-D prediction (one value per row of ``X``: a growth curve) is one
          curve over ``x``, by default the estimator's time column of ``X``
          (MixedEffectsGrowth) or the row number; ``y_history`` is drawn as
          points at the time column of ``X_history``.

        Parameters
        ----------
        estimator : estimator
            Fitted, with ``predict`` (or ``forecast`` when ``X_history`` is
            given).
        X : array-like of shape (n_samples, n_features)
            Rows to predict.
        y : array-like of the shape of the prediction, or None, default=None
            True values, drawn as the truth.
        X_history, y_history : array-like or None, default=None
            A history for ``estimator.forecast``.
        x : array-like or None, default=None
            Abscissa of the curves; None is the site index (2-D predictions),
            the time column or the row number (1-D predictions).
        n_std : float, default=2.0
            Half-width of the bands in standard deviations.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label of the forecasts; None is the estimator's class name.
        xlabel : str or None, default=None
            None is ``"centerline site"`` for 2-D predictions and ``"time"``
            for 1-D ones.
        ylabel : str, default="diameter"
            Label of the y axis.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : DiameterForecastDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        check_is_fitted(estimator)
        if X_history is not None:
            if not hasattr(estimator, "forecast"):
                raise TypeError(
                    "X_history needs an estimator with forecast (MixedEffectsGrowth); "
                    f"got {type(estimator).__name__}."
                )
            if y_history is None:
                raise ValueError("X_history needs y_history.")
            y_pred, y_std = estimator.forecast(X_history, y_history, X, return_std=True)
        elif y_history is not None:
            raise ValueError("y_history needs X_history.")
        elif "return_std" in inspect.signature(estimator.predict).parameters:
            y_pred, y_std = estimator.predict(X, return_std=True)
        else:
            y_pred, y_std = estimator.predict(X), None
        y_pred = np.asarray(y_pred, dtype=float)
        X_arr = np.asarray(X, dtype=float)
        history = None
        if y_pred.ndim == 2:
            default_x = np.arange(y_pred.shape[1], dtype=float)
            default_xlabel = "centerline site"
            n_sites = getattr(estimator, "n_sites_", None)
            if len(X_arr) == 1 and n_sites == y_pred.shape[1]:
                n_curve = X_arr.shape[1] - int(getattr(estimator, "n_intervals_", 0))
                history = X_arr[0, :n_curve].reshape(-1, n_sites)
        else:
            time_column = None
            if hasattr(estimator, "groups_in_X_"):
                time_column = 1 if estimator.groups_in_X_ else 0
            default_x = (
                np.arange(len(y_pred), dtype=float)
                if time_column is None
                else X_arr[:, time_column]
            )
            default_xlabel = "time"
            if X_history is not None and time_column is not None:
                x_hist = np.asarray(X_history, dtype=float)[:, time_column]
                history = (x_hist, np.asarray(y_history, dtype=float).ravel())
        display = cls(
            x=default_x if x is None else x,
            y_pred=y_pred,
            y_std=y_std,
            y_true=y,
            history=history,
            estimator_name=type(estimator).__name__ if name is None else name,
            xlabel=default_xlabel if xlabel is None else xlabel,
            ylabel=ylabel,
        )
        return display.plot(ax=ax, n_std=n_std, **kwargs)
