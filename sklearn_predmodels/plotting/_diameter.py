"""DiameterForecastDisplay: forecast diameter curves with interval bands (seed ch. 5)."""

import numpy as np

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

    The seed's Figure 5.6 (true and predicted maximum diameter curves): one or
    several forecasts ``y_pred`` over ``x`` (centerline sites for
    :class:`~sklearn_predmodels.neural_network.MDCForecaster`, or times for a
    :class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth` growth curve),
    each with the band ``y_pred +- n_std y_std`` when ``y_std`` is given, the
    true curves, and the history (earlier curves on the same ``x``, or earlier
    scans as points).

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
    ylabel : str, default="diameter"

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
    Seed dissertation, chapter 5, section 5.5, Figure 5.6, Table 5.4.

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
            (line,) = ax.plot(x, data["y_pred"][i], **style({"label": label}, kwargs))
            self.lines_.append(line)
            if data["y_std"] is not None:
                half = n_std * data["y_std"][i]
                kw = style(
                    {
                        "color": line.get_color(),
                        "alpha": 0.25,
                        "linewidth": 0,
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
        y_pred : array-like of shape (n_sites,) or (n_curves, n_sites)
        y_std : array-like of the shape of y_pred, or None, default=None
        y_true : array-like of the shape of y_pred, or None, default=None
        history : array-like of shape (n_history, n_sites), (x_history, \
                y_history) or None, default=None
        n_std : float, default=2.0
        ax : matplotlib Axes or None, default=None
        name : str or None, default=None
        xlabel, ylabel : str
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
