"""TrajectoryDisplay: estimated trajectories with covariance ellipses (dissertation ch. 3)."""

import math

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, check_positive, get_axes, style

__all__ = ["TrajectoryDisplay", "ellipse_geometry"]

_CONTROL_NAMES = ("u", "eta", "dt")


def _check_covariances(covariances, name="covariances"):
    """Refuse covariances that are not symmetric positive semi-definite.

    Symmetric and PSD up to rounding: a relative tolerance of 1e-10 of each
    matrix's largest entry (a zero matrix, the spread of one particle-filter
    run, is a valid covariance: its ellipse is a point).
    """
    cov = np.asarray(covariances, dtype=float)
    scale = np.max(np.abs(cov), axis=(1, 2)) if cov.size else np.zeros(0)
    tol = 1e-10 * scale
    asym = np.max(np.abs(cov - np.swapaxes(cov, 1, 2)), axis=(1, 2)) > tol
    with np.errstate(over="ignore", invalid="ignore"):
        lowest = np.linalg.eigvalsh(0.5 * (cov + np.swapaxes(cov, 1, 2)))[:, 0]
    bad = asym | ~(lowest >= -tol)
    if bad.any():
        i = int(np.argmax(bad))
        what = "symmetric" if asym[i] else "positive semi-definite"
        raise ValueError(
            f"{name}[{i}] is not {what}: {cov[i].tolist()} (smallest eigenvalue "
            f"{lowest[i]:.3g}); a covariance matrix is symmetric with no negative "
            f"eigenvalue ({int(bad.sum())} of {len(cov)} matrices affected)."
        )
    return cov


def ellipse_geometry(covariances, n_std=2.0):
    """Angle and semi-axes of the ``n_std``-sigma ellipse of each 2 x 2 covariance.

    The semi-axes are ``n_std`` times the square roots of the eigenvalues of
    the covariance, the angle is that of the principal eigenvector: the
    geometry of filterpy's ``filterpy.stats.covariance_ellipse``, batched over
    the matrices (one ``eigh`` of the stack).

    Parameters
    ----------
    covariances : ndarray of shape (n, 2, 2)
        Symmetric positive semi-definite position covariances (else a
        ``ValueError`` naming ``covariances``).
    n_std : float, default=2.0
        Number of standard deviations of the ellipse.

    Returns
    -------
    angle : ndarray of shape (n,)
        Orientation of the major axis, radians counter-clockwise from x.
    width, height : ndarray of shape (n,)
        Major and minor semi-axes (``width >= height``).
    """
    covariances = _check_covariances(covariances)
    if len(covariances) == 0:
        empty = np.zeros(0)
        return empty, empty.copy(), empty.copy()
    values, vectors = np.linalg.eigh(
        0.5 * (covariances + np.swapaxes(covariances, 1, 2))
    )
    values = np.clip(values, 0.0, None)  # PSD up to rounding
    major = vectors[:, :, 1]
    angle = np.arctan2(major[:, 1], major[:, 0])
    # the axis has no sign: report the angle in (-pi/2, pi/2]
    angle = np.where(angle > np.pi / 2, angle - np.pi, angle)
    angle = np.where(angle <= -np.pi / 2, angle + np.pi, angle)
    return angle, n_std * np.sqrt(values[:, 1]), n_std * np.sqrt(values[:, 0])


def _fitted_setting(estimator, name):
    """The value of parameter ``name`` that the fitted ``estimator`` uses."""
    settings = getattr(estimator, "_settings_", None)
    return getattr(settings, name) if settings is not None else getattr(estimator, name)


def _observation_columns(estimator, X):
    """Observation part of ``X`` by the column layout of KalmanSmoother's docstring."""
    names = getattr(estimator, "feature_names_in_", None)
    n_cols = X.shape[1]
    if names is not None and set(_CONTROL_NAMES) <= set(names):
        controls = [list(names).index(c) for c in _CONTROL_NAMES]
    else:
        controls = [n_cols - 3, n_cols - 2, n_cols - 1]
    return X[:, [j for j in range(n_cols) if j not in controls]]


def _observed_positions(estimator, X):
    """Position observations of ``X``, or None when they are ranges to beacons."""
    Z = _observation_columns(estimator, X)
    if getattr(estimator, "estimator_", None) is not None:
        rows = np.isfinite(Z).all(axis=1)
        obs = np.full((len(Z), 2), np.nan)
        if rows.any():
            obs[rows] = np.asarray(estimator.estimator_.predict(Z[rows]), dtype=float)
        return obs
    if _fitted_setting(estimator, "beacons") is not None or Z.shape[1] != 2:
        return None
    return Z


class TrajectoryDisplay:
    """Estimated 2-D trajectory against ground truth, with covariance ellipses.

    The picture of [1]_ Figure 3.5 (true track, localizer observations,
    filtered/smoothed track) with the position uncertainty of Figure 3.3 drawn
    as ``n_std``-sigma ellipses of the state covariances ``P_i`` of (3.11)-(3.15)
    (their position block), by ``ellipse_geometry``.

    Build it with :meth:`from_estimator` (a fitted
    :class:`~sklearn_predmodels.filtering.KalmanSmoother`), with
    :meth:`from_predictions` (arrays from any tracker) or with the constructor
    and :meth:`plot`.

    Parameters
    ----------
    estimate : array-like of shape (n_steps, 2)
        Estimated positions.
    covariances : array-like of shape (n_steps, 2, 2) or None, default=None
        Their position covariances, symmetric positive semi-definite (else
        ``plot`` raises a ``ValueError`` naming the first bad one); None draws
        no ellipses.
    truth : array-like of shape (n_steps, 2) or None, default=None
        True positions.
    observations : array-like of shape (n_steps, 2) or None, default=None
        Observed positions (NaN rows are missing observations, not drawn).
    open_loop : array-like of shape (n_steps, 2) or None, default=None
        The dead-reckoning track (the open-loop baseline of [1]_).
    beacons : array-like of shape (n_beacons, 2) or None, default=None
        Beacon positions, for range observations.
    estimator_name : str or None, default=None
        Label of the estimated track.

    Attributes
    ----------
    line_ : matplotlib Line2D
        The estimated track.
    truth_line_ : matplotlib Line2D or None
    observations_ : matplotlib PathCollection or None
    open_loop_line_ : matplotlib Line2D or None
    beacons_ : matplotlib PathCollection or None
    ellipses_ : list of matplotlib Ellipse
        One per row of ``ellipse_rows_``.
    ellipse_rows_ : ndarray of int
        Rows whose covariance ellipse is drawn.
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.filtering.KalmanSmoother : The filters and smoother.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 3, eqs. (3.11)-(3.15), Figures 3.3 and
       3.5.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from sklearn_predmodels.plotting import TrajectoryDisplay
    >>> t = np.linspace(0, 3, 30)
    >>> truth = np.c_[np.cos(t), np.sin(t)]
    >>> cov = np.tile(np.diag([0.01, 0.0025]), (30, 1, 1))
    >>> disp = TrajectoryDisplay(estimate=truth + 0.01, covariances=cov, truth=truth)
    >>> disp = disp.plot(ellipse_every=10)
    >>> [round(float(e.width), 3) for e in disp.ellipses_]  # 2 sigma, full axis: 4 * 0.1
    [0.4, 0.4, 0.4]
    """

    def __init__(
        self,
        *,
        estimate,
        covariances=None,
        truth=None,
        observations=None,
        open_loop=None,
        beacons=None,
        estimator_name=None,
    ):
        self.estimate = estimate
        self.covariances = covariances
        self.truth = truth
        self.observations = observations
        self.open_loop = open_loop
        self.beacons = beacons
        self.estimator_name = estimator_name

    def _checked(self):
        estimate = as_float(self.estimate, "estimate", ndim=2)
        n = len(estimate)
        if estimate.shape[1] != 2:
            raise ValueError(
                f"estimate must have shape (n_steps, 2); got {estimate.shape}."
            )
        arrays = {"estimate": estimate}
        for name in ("truth", "observations", "open_loop"):
            value = getattr(self, name)
            if value is None:
                arrays[name] = None
                continue
            arr = as_float(value, name, ndim=2, allow_nan=name == "observations")
            if arr.shape != (n, 2):
                raise ValueError(
                    f"{name} must have the shape of estimate, ({n}, 2); got {arr.shape}."
                )
            arrays[name] = arr
        cov = self.covariances
        if cov is not None:
            cov = as_float(cov, "covariances", ndim=3)
            if cov.shape != (n, 2, 2):
                raise ValueError(
                    f"covariances must have shape ({n}, 2, 2); got {cov.shape}."
                )
            cov = _check_covariances(cov)
        arrays["covariances"] = cov
        beacons = self.beacons
        if beacons is not None:
            beacons = as_float(beacons, "beacons", ndim=2)
            if beacons.shape[1] != 2:
                raise ValueError(
                    f"beacons must have shape (n_beacons, 2); got {beacons.shape}."
                )
        arrays["beacons"] = beacons
        return arrays

    def plot(
        self,
        ax=None,
        *,
        n_std=2.0,
        ellipse_every=None,
        name=None,
        truth_kwargs=None,
        observation_kwargs=None,
        open_loop_kwargs=None,
        ellipse_kwargs=None,
        legend_kwargs=None,
        **kwargs,
    ):
        """Draw the tracks and the ellipses.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        n_std : float, default=2.0
            Ellipses at ``n_std`` standard deviations (2: about 86% of a 2-D
            Gaussian's mass).
        ellipse_every : int or None, default=None
            Draw the ellipse of every ``ellipse_every``-th row (from row 0);
            None chooses about 10 ellipses.
        name : str or None, default=None
            Label of the estimated track (default: ``estimator_name``).
        truth_kwargs, observation_kwargs, open_loop_kwargs, ellipse_kwargs : \
                dict or None, default=None
            Keywords for the true track (``plot``), the observations
            (``scatter``), the open-loop track (``plot``) and the ellipses
            (``Ellipse``; by default an outline of width 1.5 in the track's
            colour over a light fill of it, drawn above the tracks).
        legend_kwargs : dict or None, default=None
            Keywords of ``ax.legend``. By default the legend is outside the
            axes, to their right, so that it hides no part of the tracks; pass
            ``{"loc": "best"}`` to draw it inside.
        **kwargs : dict
            Keywords of the estimated track's ``plot``.

        Returns
        -------
        display : TrajectoryDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        arrays = self._checked()
        n_std = check_positive(n_std, "n_std")
        n = len(arrays["estimate"])
        if ellipse_every is None:
            ellipse_every = max(1, n // 10)
        if not isinstance(ellipse_every, (int, np.integer)) or ellipse_every < 1:
            raise ValueError(
                f"ellipse_every must be a positive int or None; got {ellipse_every!r}."
            )
        ax, fig = get_axes(ax)
        name = self.estimator_name if name is None else name

        self._draw_references(
            ax, arrays, truth_kwargs, observation_kwargs, open_loop_kwargs
        )
        kw = style(
            {"color": "tab:red", "linestyle": "-.", "label": name or "estimate"}, kwargs
        )
        (self.line_,) = ax.plot(*arrays["estimate"].T, **kw)

        self._draw_ellipses(ax, arrays, n_std, ellipse_every, ellipse_kwargs)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        ax.legend(
            **style(
                {
                    "loc": "upper left",
                    "bbox_to_anchor": (1.02, 1.0),
                    "borderaxespad": 0,
                },
                legend_kwargs,
            )
        )
        self.ax_, self.figure_ = ax, fig
        return self

    def _draw_references(
        self, ax, arrays, truth_kwargs, observation_kwargs, open_loop_kwargs
    ):
        """Draw the truth, the observations, the open-loop track and the beacons."""
        self.truth_line_ = self.observations_ = self.open_loop_line_ = None
        self.beacons_ = None
        if arrays["truth"] is not None:
            kw = style(
                {"color": "black", "linewidth": 1.5, "label": "truth"}, truth_kwargs
            )
            (self.truth_line_,) = ax.plot(*arrays["truth"].T, **kw)
        if arrays["observations"] is not None:
            obs = arrays["observations"]
            obs = obs[np.isfinite(obs).all(axis=1)]
            kw = style(
                {
                    "color": "tab:green",
                    "marker": "s",
                    "s": 12,
                    "alpha": 0.6,
                    "label": "observations",
                },
                observation_kwargs,
            )
            self.observations_ = ax.scatter(*obs.T, **kw)
        if arrays["open_loop"] is not None:
            kw = style(
                {"color": "tab:gray", "linestyle": ":", "label": "open loop"},
                open_loop_kwargs,
            )
            (self.open_loop_line_,) = ax.plot(*arrays["open_loop"].T, **kw)
        if arrays["beacons"] is not None:
            self.beacons_ = ax.scatter(
                *arrays["beacons"].T, marker="^", color="tab:purple", label="beacons"
            )

    def _draw_ellipses(self, ax, arrays, n_std, ellipse_every, ellipse_kwargs):
        """Draw the ellipses of every ``ellipse_every``-th row, in the track's colour."""
        from matplotlib.colors import to_rgba
        from matplotlib.patches import Ellipse

        n = len(arrays["estimate"])
        self.ellipses_ = []
        self.ellipse_rows_ = np.arange(0, n, ellipse_every)
        if arrays["covariances"] is None:
            self.ellipse_rows_ = self.ellipse_rows_[:0]
        else:
            cov = arrays["covariances"][self.ellipse_rows_]
            angle, width, height = ellipse_geometry(cov, n_std)
            color = self.line_.get_color()
            kw = style(
                {
                    "facecolor": to_rgba(color, 0.15),
                    "edgecolor": to_rgba(color, 1.0),
                    "linewidth": 1.5,
                    "zorder": 2.5,
                },
                ellipse_kwargs,
            )
            for i, row in enumerate(self.ellipse_rows_):
                e = Ellipse(
                    arrays["estimate"][row],
                    width=2.0 * width[i],
                    height=2.0 * height[i],
                    angle=math.degrees(angle[i]),
                    **kw,
                )
                ax.add_patch(e)
                self.ellipses_.append(e)
            if self.ellipses_:
                self.ellipses_[0].set_label(f"{n_std:g}-sigma ellipses")

    @classmethod
    def from_estimator(
        cls, estimator, X, y=None, *, open_loop=False, ax=None, name=None, **kwargs
    ):
        """Trajectory of a fitted KalmanSmoother on one sequence ``X``.

        Draws ``predict_states(X)`` (position part of the states and of their
        covariances: filtered, smoothed, particle-run spread or open-loop,
        following the estimator's ``method``), the observations read from ``X``
        by the estimator's column layout (its localizer's predictions in
        composed mode; none for beacon ranges, whose beacons are drawn), the
        truth ``y`` and optionally the open-loop track.

        Parameters
        ----------
        estimator : KalmanSmoother
            Fitted.
        X : array-like of shape (n_steps, n_columns)
            One sequence, as given to ``predict``.
        y : array-like of shape (n_steps, 2) or None, default=None
            True positions.
        open_loop : bool, default=False
            Also draw the dead-reckoning track of the same fitted model (what
            it predicts with ``method="open_loop"``, the start fitted to the
            observations).
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label of the estimate; None uses the class name and ``method``.
        **kwargs : dict
            Passed to :meth:`plot` (``n_std``, ``ellipse_every``, style keywords).

        Returns
        -------
        display : TrajectoryDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        if not hasattr(estimator, "predict_states"):
            raise TypeError(
                "estimator must be a KalmanSmoother (with predict_states); got "
                f"{type(estimator).__name__}."
            )
        check_is_fitted(estimator)
        states, cov = estimator.predict_states(X)
        X_arr = np.asarray(X, dtype=float)
        observations = _observed_positions(estimator, X_arr)
        track = None
        if open_loop:
            track = estimator._positions(X, "open_loop")
        if name is None:
            method = _fitted_setting(estimator, "method")
            name = f"{type(estimator).__name__} ({method})"
        display = cls(
            estimate=states[:, :2],
            covariances=cov[:, :2, :2],
            truth=None if y is None else np.asarray(y, dtype=float),
            observations=observations,
            open_loop=track,
            beacons=_fitted_setting(estimator, "beacons"),
            estimator_name=name,
        )
        return display.plot(ax=ax, **kwargs)

    @classmethod
    def from_predictions(
        cls,
        estimate,
        *,
        covariances=None,
        truth=None,
        observations=None,
        open_loop=None,
        beacons=None,
        ax=None,
        name=None,
        **kwargs,
    ):
        """Trajectory given as arrays, from any tracker or filter.

        Parameters
        ----------
        estimate : array-like of shape (n_steps, 2)
            Estimated positions.
        covariances : array-like of shape (n_steps, 2, 2) or None, default=None
            Their position covariances (symmetric positive semi-definite); None
            draws no ellipses.
        truth : array-like of shape (n_steps, 2) or None, default=None
            True positions.
        observations : array-like of shape (n_steps, 2) or None, default=None
            Observed positions (NaN rows are not drawn).
        open_loop : array-like of shape (n_steps, 2) or None, default=None
            A dead-reckoning track.
        beacons : array-like of shape (n_beacons, 2) or None, default=None
            Beacon positions.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Label of the estimated track (None: ``"estimate"``).
        **kwargs : dict
            Passed to :meth:`plot` (``n_std``, ``ellipse_every``, style keywords).

        Returns
        -------
        display : TrajectoryDisplay
        """
        check_matplotlib_support(f"{cls.__name__}.from_predictions")
        display = cls(
            estimate=estimate,
            covariances=covariances,
            truth=truth,
            observations=observations,
            open_loop=open_loop,
            beacons=beacons,
            estimator_name=name,
        )
        return display.plot(ax=ax, **kwargs)
