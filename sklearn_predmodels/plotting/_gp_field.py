"""GPFieldDisplay: a feature's GP mean and standard deviation over the floor (dissertation ch. 2)."""

from numbers import Integral

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ..utils._memory import check_memory
from ._base import as_float, check_matplotlib_support, style

__all__ = ["GPFieldDisplay"]


def _feature_index(estimator, feature):
    m = estimator.n_features_in_
    names = getattr(estimator, "feature_names_in_", None)
    if isinstance(feature, str):
        if names is None or feature not in list(names):
            raise ValueError(
                f"feature {feature!r} is not a feature name of the estimator "
                f"(names: {None if names is None else list(names)})."
            )
        return list(names).index(feature), feature
    if isinstance(feature, bool) or not isinstance(feature, Integral):
        raise TypeError(f"feature must be an int or a feature name; got {feature!r}.")
    if not -m <= feature < m:
        raise ValueError(f"feature must lie in [0, {m}); got {feature}.")
    index = int(feature) % m
    return index, str(names[index]) if names is not None else f"feature {index}"


def _resolution(grid_resolution):
    """``grid_resolution`` as two Python ints >= 2, or an error naming it."""
    values = (
        grid_resolution
        if isinstance(grid_resolution, (list, tuple, np.ndarray))
        else [grid_resolution]
    )
    values = list(np.ravel(np.asarray(values, dtype=object)))
    if len(values) == 1:
        values = values * 2
    if len(values) != 2 or any(
        isinstance(v, (bool, np.bool_)) or not isinstance(v, Integral) for v in values
    ):
        raise TypeError(
            f"grid_resolution must be an int or two ints; got {grid_resolution!r}."
        )
    if min(values) < 2:
        raise ValueError(
            "grid_resolution must be an int >= 2 or two such ints; got "
            f"{grid_resolution!r}."
        )
    return [int(v) for v in values]


def _grid_axes(positions, grid_resolution, bounds):
    res = _resolution(grid_resolution)
    if bounds is None:
        lo, hi = positions.min(axis=0), positions.max(axis=0)
    else:
        b = as_float(bounds, "bounds")
        if b.shape != (2, 2) or np.any(b[1] <= b[0]):
            raise ValueError(
                "bounds must be ((x_min, y_min), (x_max, y_max)) with max > min; "
                f"got {bounds!r}."
            )
        with np.errstate(over="ignore"):
            extent = b[1] - b[0]
        if not np.all(np.isfinite(extent)):
            raise ValueError(
                f"bounds must span a finite region; got {bounds!r} (x_max - x_min "
                "or y_max - y_min overflows)."
            )
        lo, hi = b
    return [np.linspace(lo[k], hi[k], res[k]) for k in range(2)]


def _two_axes(ax, gx, gy, plt):
    """``(figure, axes)``: the two given Axes, or a new figure of two panels."""
    if ax is None:
        # panels of the floor's aspect ratio, a little room for the colour bars
        aspect = np.ptp(gy) / max(np.ptp(gx), 1e-300)
        height = float(np.clip(3.6 * aspect, 2.0, 8.0)) + 0.9
        return plt.subplots(1, 2, figsize=(10, height), layout="constrained")
    axes = np.asarray(ax, dtype=object).ravel()
    if axes.shape != (2,):
        raise ValueError(f"ax must be two Axes (mean, std); got {len(axes)} object(s).")
    return axes[0].figure, axes


class GPFieldDisplay:
    """Two panels: a feature's GP predictive mean and standard deviation over position.

    The dissertation's Figure 2.5 ([1]_): each feature ``rho`` is a GP over the floor, with
    predictive mean ``mu_rho(s)`` and latent standard deviation
    ``sigma_rho(s)`` of (2.6); the training positions are marked (the standard
    deviation is smallest there).

    Parameters
    ----------
    grid_x, grid_y : array-like of shape (n_x,) and (n_y,)
        Axes of the position grid.
    mean : array-like of shape (n_y, n_x)
        Predictive mean at ``(grid_x[j], grid_y[i])``.
    std : array-like of shape (n_y, n_x)
        Predictive standard deviation, same layout.
    positions : array-like of shape (n_samples, 2) or None, default=None
        Training positions to mark.
    feature_name : str or None, default=None
        Title of the panels.

    Attributes
    ----------
    mean_mesh_ : matplotlib QuadMesh
        The mean panel (``get_array()`` holds ``mean``).
    std_mesh_ : matplotlib QuadMesh
    colorbars_ : list of matplotlib Colorbar
    positions_ : list of matplotlib PathCollection
        The training positions on each panel (empty without ``positions``).
    ax_ : ndarray of shape (2,) of matplotlib Axes
        Mean and standard-deviation axes.
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.gaussian_process.GPFieldLocalizer : The per-feature maps.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 2, eq. (2.6), Figure 2.5.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from sklearn_predmodels.gaussian_process import GPFieldLocalizer
    >>> from sklearn_predmodels.plotting import GPFieldDisplay
    >>> rng = np.random.default_rng(0)
    >>> S = rng.uniform(0, 3, size=(40, 2))
    >>> Z = np.column_stack([np.cos(S[:, 0]), np.sin(S.sum(1))])
    >>> model = GPFieldLocalizer(grid_resolution=11).fit(Z, S)
    >>> disp = GPFieldDisplay.from_estimator(model, feature=1, grid_resolution=30)
    >>> disp.mean_mesh_.get_array().shape
    (30, 30)
    """

    def __init__(self, *, grid_x, grid_y, mean, std, positions=None, feature_name=None):
        self.grid_x = grid_x
        self.grid_y = grid_y
        self.mean = mean
        self.std = std
        self.positions = positions
        self.feature_name = feature_name

    def plot(
        self,
        ax=None,
        *,
        cmap="viridis",
        std_cmap="magma",
        name=None,
        position_kwargs=None,
        **kwargs,
    ):
        """Draw the mean and standard-deviation panels.

        Parameters
        ----------
        ax : sequence of two matplotlib Axes or None, default=None
            Axes of the mean and of the standard deviation; None makes a figure
            with two panels.
        cmap, std_cmap : str or Colormap
            Colour maps of the two panels.
        name : str or None, default=None
            Name in the panels' titles (``"<name>: mean"``); None uses
            ``feature_name``.
        position_kwargs : dict or None, default=None
            Keywords of the training positions' ``scatter``.
        **kwargs : dict
            Keywords of both ``pcolormesh`` calls.

        Returns
        -------
        display : GPFieldDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        import matplotlib.pyplot as plt

        gx, gy, panels, positions = self._checked_data()
        fig, axes = _two_axes(ax, gx, gy, plt)
        axes = np.asarray(axes, dtype=object)
        mesh_kw = style({"shading": "auto"}, kwargs)
        self.mean_mesh_ = axes[0].pcolormesh(
            gx, gy, panels["mean"], cmap=cmap, **mesh_kw
        )
        self.std_mesh_ = axes[1].pcolormesh(
            gx, gy, panels["std"], cmap=std_cmap, **mesh_kw
        )
        self.colorbars_ = [
            fig.colorbar(mesh, ax=a, label=what)
            for mesh, a, what in (
                (self.mean_mesh_, axes[0], "predictive mean"),
                (self.std_mesh_, axes[1], "predictive std"),
            )
        ]
        label = (self.feature_name if name is None else name) or "feature"
        axes[0].set_title(f"{label}: mean")
        axes[1].set_title(f"{label}: std")
        self.positions_ = []
        for a in axes:
            if positions is not None:
                kw = style(
                    {
                        "color": "white",
                        "edgecolor": "black",
                        "s": 14,
                        "marker": "o",
                        "linewidths": 0.5,
                        "label": "training positions",
                    },
                    position_kwargs,
                )
                self.positions_.append(a.scatter(*positions.T, **kw))
            a.set_xlabel("x")
            a.set_ylabel("y")
            a.set_aspect("equal", adjustable="box")
        self.ax_, self.figure_ = axes, fig
        return self

    def _checked_data(self):
        """The grid axes, the two panels and the positions, validated."""
        gx = as_float(self.grid_x, "grid_x", ndim=1)
        gy = as_float(self.grid_y, "grid_y", ndim=1)
        panels = {}
        for name, arr in (("mean", self.mean), ("std", self.std)):
            arr = as_float(arr, name, ndim=2)
            if arr.shape != (len(gy), len(gx)):
                raise ValueError(
                    f"{name} must have shape (len(grid_y), len(grid_x)) = "
                    f"({len(gy)}, {len(gx)}); got {arr.shape}."
                )
            panels[name] = arr
        if np.any(panels["std"] < 0):
            raise ValueError("std must be non-negative.")
        positions = None
        if self.positions is not None:
            positions = as_float(self.positions, "positions", ndim=2)
            if positions.shape[1] != 2:
                raise ValueError(
                    f"positions must have shape (n_samples, 2); got {positions.shape}."
                )
        return gx, gy, panels, positions

    @classmethod
    def from_estimator(
        cls,
        estimator,
        feature=0,
        *,
        grid_resolution=50,
        bounds=None,
        ax=None,
        name=None,
        **kwargs,
    ):
        """Maps of one feature of a fitted GPFieldLocalizer with 2-D positions.

        Evaluates ``estimator.predict_field`` on a regular grid (mean, and the
        square root of the latent variance) and marks ``estimator.positions_``.

        Parameters
        ----------
        estimator : GPFieldLocalizer
            Fitted on 2-D positions.
        feature : int or str, default=0
            Column index, or name when the estimator saw feature names.
        grid_resolution : int or (int, int), default=50
            Grid points along x and y. The memory guard
            (:func:`sklearn_predmodels.utils.memory_budget`) refuses a grid
            whose maps exceed the budget before they are computed.
        bounds : ((x_min, y_min), (x_max, y_max)) or None, default=None
            Region drawn; None is the bounding box of the training positions.
        ax : sequence of two Axes or None, default=None
            Axes of the mean and of the standard deviation.
        name : str or None, default=None
            Name in the panels' titles; None uses the feature's name.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : GPFieldDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        if not hasattr(estimator, "predict_field"):
            raise TypeError(
                "estimator must be a GPFieldLocalizer (with predict_field); got "
                f"{type(estimator).__name__}."
            )
        check_is_fitted(estimator)
        positions = np.asarray(estimator.positions_, dtype=float)
        if positions.ndim != 2 or positions.shape[1] != 2:
            raise ValueError(
                "GPFieldDisplay draws 2-D positions; the estimator was fitted on "
                f"positions of shape {positions.shape}."
            )
        index, feature_name = _feature_index(estimator, feature)
        res = _resolution(grid_resolution)
        n_grid = float(res[0]) * float(res[1])
        n_train, m = positions.shape[0], estimator.n_features_in_
        check_memory(
            8.0 * n_grid * (5.0 + 4.0 * n_train + 2.0 * m),
            f"the {res[0]} x {res[1]} grid of grid_resolution={grid_resolution!r} and the "
            f"maps of {m} features on it ({n_train} training positions)",
            "lower grid_resolution",
        )
        gx, gy = _grid_axes(positions, res, bounds)
        xx, yy = np.meshgrid(gx, gy)  # (n_y, n_x)
        mean, var = estimator.predict_field(np.column_stack([xx.ravel(), yy.ravel()]))
        display = cls(
            grid_x=gx,
            grid_y=gy,
            mean=mean[:, index].reshape(xx.shape),
            std=np.sqrt(np.maximum(var[:, index], 0.0)).reshape(xx.shape),
            positions=positions,
            feature_name=feature_name,
        )
        return display.plot(ax=ax, name=name, **kwargs)

    @classmethod
    def from_predictions(
        cls,
        grid_x,
        grid_y,
        mean,
        std,
        *,
        positions=None,
        ax=None,
        name=None,
        **kwargs,
    ):
        """Maps of a field predicted on a grid by any model.

        Parameters
        ----------
        grid_x, grid_y : array-like of shape (n_x,) and (n_y,)
            Axes of the position grid.
        mean : array-like of shape (n_y, n_x) or (n_y * n_x,)
            Predictive mean at ``(grid_x[j], grid_y[i])``; a flat array is in
            the order of ``np.meshgrid(grid_x, grid_y)`` raveled, the rows of
            ``np.column_stack([xx.ravel(), yy.ravel()])`` given to the model.
        std : array-like of the shape of mean
            Predictive standard deviation.
        positions : array-like of shape (n_samples, 2) or None, default=None
            Training positions to mark.
        ax : sequence of two Axes or None, default=None
            Axes of the mean and of the standard deviation.
        name : str or None, default=None
            Name in the panels' titles (None: ``"feature"``).
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : GPFieldDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_predictions")
        n_x, n_y = np.size(grid_x), np.size(grid_y)
        panels = []
        for label, arr in (("mean", mean), ("std", std)):
            arr = as_float(arr, label, ndim=(1, 2))
            if arr.ndim == 1:
                if arr.size != n_x * n_y:
                    raise ValueError(
                        f"{label} as a flat array must have len(grid_x) * len(grid_y) "
                        f"= {n_x * n_y} values; got {arr.size}."
                    )
                arr = arr.reshape(n_y, n_x)
            panels.append(arr)
        display = cls(
            grid_x=grid_x,
            grid_y=grid_y,
            mean=panels[0],
            std=panels[1],
            positions=positions,
            feature_name=name,
        )
        return display.plot(ax=ax, **kwargs)
