"""SurfaceSectionDisplay: a cross-section of a predicted implicit-surface field (seed ch. 4)."""

from numbers import Integral, Real

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, check_positive, get_axes, style

__all__ = ["SurfaceSectionDisplay"]


def _section(mean, var, grid, slice_axis, slice_value):
    """The 2-D slice ``(grid_u, grid_v, mean (n_v, n_u), std, slice_value)``."""
    d = len(grid)
    if d == 2:
        if slice_axis is not None or slice_value is not None:
            raise ValueError(
                "slice_axis and slice_value apply to 3-D fields; this field is 2-D."
            )
        return grid[0], grid[1], mean.T, np.sqrt(var).T, None, None
    if d != 3:
        raise ValueError(f"SurfaceSectionDisplay draws 2-D or 3-D fields; got d={d}.")
    if slice_axis is None:
        slice_axis = d - 1
    if isinstance(slice_axis, bool) or not isinstance(slice_axis, Integral):
        raise TypeError(f"slice_axis must be 0, 1 or 2; got {slice_axis!r}.")
    if not 0 <= slice_axis < 3:
        raise ValueError(f"slice_axis must be 0, 1 or 2; got {slice_axis}.")
    axis_grid = np.asarray(grid[slice_axis])
    if slice_value is None:
        index = len(axis_grid) // 2
    else:
        if isinstance(slice_value, (bool, np.bool_)) or not isinstance(
            slice_value, Real
        ):
            raise TypeError(f"slice_value must be a number; got {slice_value!r}.")
        if not np.isfinite(slice_value):
            raise ValueError(f"slice_value must be finite; got {slice_value!r}.")
        lo, hi = axis_grid[0], axis_grid[-1]
        if not lo <= slice_value <= hi:
            raise ValueError(
                f"slice_value must lie in the grid's range [{lo:g}, {hi:g}] along "
                f"axis {slice_axis}; got {slice_value}."
            )
        index = int(np.argmin(np.abs(axis_grid - slice_value)))
    u_axis, v_axis = (a for a in range(3) if a != slice_axis)
    m = np.take(mean, index, axis=slice_axis)  # (n_u, n_v)
    s = np.sqrt(np.take(var, index, axis=slice_axis))
    return grid[u_axis], grid[v_axis], m.T, s.T, slice_axis, float(axis_grid[index])


class SurfaceSectionDisplay:
    """A slice of an implicit-surface field with its level contour and uncertainty band.

    The seed's Figure 4.2: a cross-section of the field ``f(x, t)``, negative
    inside the aorta, with the surface as the contour ``f = level``. The
    ``+-n_std`` standard-deviation band is drawn as the two contours
    ``f - n_std sd = level`` and ``f + n_std sd = level`` and the shaded
    region between them, where ``|f - level| <= n_std sd``: outside it a site
    lies on the side of the surface its mean says with probability at least
    ``Phi(n_std)`` (97.7% for ``n_std=2``, Gaussian marginals), so the band
    holds the sites whose side is uncertain. Points of a scan near the slice
    can be overlaid.

    Parameters
    ----------
    grid_u : array-like of shape (n_u,)
    grid_v : array-like of shape (n_v,)
        Coordinates of the slice's horizontal and vertical axes.
    mean : array-like of shape (n_v, n_u)
        Field mean at ``(grid_u[j], grid_v[i])``.
    std : array-like of shape (n_v, n_u)
        Field standard deviation.
    level : float, default=0.0
        Surface level (DGPISRegressor's threshold ``threshold_``; 0 is the
        seed's zero level set).
    points : array-like of shape (n_points, 2) or None, default=None
        Surface points in the slice's coordinates ``(u, v)``.
    labels : (str, str), default=("x", "y")
        Axis labels.
    title : str or None, default=None

    Attributes
    ----------
    mesh_ : matplotlib QuadMesh
        The mean (``get_array()`` holds ``mean``).
    contour_ : matplotlib ContourSet
        The surface ``mean = level``.
    band_contours_ : tuple of two matplotlib ContourSet
        ``mean - n_std std = level`` (outer edge: the surface may reach out to
        it) and ``mean + n_std std = level`` (inner edge).
    band_fill_ : matplotlib ContourSet
        The shaded band ``|mean - level| <= n_std std``.
    points_ : matplotlib PathCollection or None
    colorbar_ : matplotlib Colorbar
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.gaussian_process.DGPISRegressor : The field's model.

    References
    ----------
    Seed dissertation, chapter 4, eqs. (4.5), (4.10), Figure 4.2, Appendix B.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> import numpy as np
    >>> from sklearn_predmodels.plotting import SurfaceSectionDisplay
    >>> g = np.linspace(-2, 2, 81)
    >>> r = np.hypot(*np.meshgrid(g, g))
    >>> disp = SurfaceSectionDisplay(grid_u=g, grid_v=g, mean=r - 1.0,
    ...                              std=np.full_like(r, 0.05)).plot()
    >>> v = disp.contour_.get_paths()[0].vertices
    >>> bool(np.allclose(np.hypot(v[:, 0], v[:, 1]), 1.0, atol=5e-3))
    True
    """

    def __init__(
        self,
        *,
        grid_u,
        grid_v,
        mean,
        std,
        level=0.0,
        points=None,
        labels=("x", "y"),
        title=None,
    ):
        self.grid_u = grid_u
        self.grid_v = grid_v
        self.mean = mean
        self.std = std
        self.level = level
        self.points = points
        self.labels = labels
        self.title = title

    def plot(
        self,
        ax=None,
        *,
        n_std=2.0,
        cmap="viridis",
        contour_kwargs=None,
        band_kwargs=None,
        point_kwargs=None,
        **kwargs,
    ):
        """Draw the field, its level contour and the uncertainty band.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
        n_std : float, default=2.0
            Half-width of the band in standard deviations.
        cmap : str or Colormap, default="viridis"
        contour_kwargs, band_kwargs, point_kwargs : dict or None, default=None
            Keywords of the level contour, of the two band contours and of the
            points' ``scatter``.
        **kwargs : dict
            Keywords of ``pcolormesh``.

        Returns
        -------
        display : SurfaceSectionDisplay
        """
        check_matplotlib_support(f"{type(self).__name__}.plot")
        n_std = check_positive(n_std, "n_std")
        gu = as_float(self.grid_u, "grid_u", ndim=1)
        gv = as_float(self.grid_v, "grid_v", ndim=1)
        mean = as_float(self.mean, "mean", ndim=2)
        std = as_float(self.std, "std", ndim=2)
        for name, arr in (("mean", mean), ("std", std)):
            if arr.shape != (len(gv), len(gu)):
                raise ValueError(
                    f"{name} must have shape (len(grid_v), len(grid_u)) = "
                    f"({len(gv)}, {len(gu)}); got {arr.shape}."
                )
        if np.any(std < 0):
            raise ValueError("std must be non-negative.")
        if isinstance(self.level, (bool, np.bool_)) or not isinstance(self.level, Real):
            raise TypeError(f"level must be a number; got {self.level!r}.")
        level = float(self.level)
        if not np.isfinite(level):
            raise ValueError(f"level must be a finite number; got {self.level!r}.")
        ax, fig = get_axes(ax)
        self.mesh_ = ax.pcolormesh(
            gu, gv, mean, cmap=cmap, **style({"shading": "auto"}, kwargs)
        )
        self.colorbar_ = fig.colorbar(self.mesh_, ax=ax, label="field mean")
        band = np.abs(mean - level) - n_std * std
        self.band_fill_ = ax.contourf(
            gu,
            gv,
            band,
            levels=[min(band.min(), -1e-12) - 1.0, 0.0],
            colors=["white"],
            alpha=0.3,
        )
        kw = style(
            {"colors": "white", "linewidths": 1.0, "linestyles": "dashed"}, band_kwargs
        )
        self.band_contours_ = (
            ax.contour(gu, gv, mean - n_std * std, levels=[level], **kw),
            ax.contour(gu, gv, mean + n_std * std, levels=[level], **kw),
        )
        kw = style({"colors": "white", "linewidths": 2.0}, contour_kwargs)
        self.contour_ = ax.contour(gu, gv, mean, levels=[level], **kw)
        self.points_ = None
        if self.points is not None:
            pts = as_float(self.points, "points", ndim=2)
            if pts.shape[1] != 2:
                raise ValueError(
                    f"points must have shape (n_points, 2) in the slice's coordinates; "
                    f"got {pts.shape}."
                )
            kw = style(
                {"color": "tab:red", "s": 6, "label": "true points"}, point_kwargs
            )
            self.points_ = ax.scatter(*pts.T, **kw)
        labels = tuple(self.labels)
        if len(labels) != 2:
            raise ValueError(f"labels must be two strings; got {self.labels!r}.")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal", adjustable="box")
        if self.title:
            ax.set_title(self.title)
        self.ax_, self.figure_ = ax, fig
        return self

    @classmethod
    def from_estimator(
        cls,
        estimator,
        t,
        *,
        slice_axis=None,
        slice_value=None,
        level=None,
        points=None,
        slab=None,
        field="dynamic",
        ax=None,
        **kwargs,
    ):
        """Section at time ``t`` of a fitted DGPISRegressor's field.

        Parameters
        ----------
        estimator : DGPISRegressor
            Fitted.
        t : float
            Time of the field (``predict_field(t)``; after the last scan the
            forecast (4.10), whose variance grows with the horizon).
        slice_axis : int or None, default=None
            For 3-D fields, the axis held fixed (None: the last, the seed's
            constant-``z`` sections). Unused for 2-D fields.
        slice_value : float or None, default=None
            Where along ``slice_axis``; the nearest grid plane is drawn (None:
            the middle plane).
        level : float or None, default=None
            Surface level; None is the estimator's training threshold
            ``threshold_`` (the level of ``test_threshold="train"``).
        points : array-like of shape (n_points, d) or (n_points, d + 1) or None
            Surface points of a scan (rows of ``X``; a time column is
            ignored). For 3-D fields only those within ``slab`` of the plane
            are drawn.
        slab : float or None, default=None
            Half-thickness of the slab of points drawn; None is one grid step.
        field : {"dynamic", "gp"}, default="dynamic"
            ``"dynamic"``: the growth model's field (``predict_field``);
            ``"gp"``: the spatio-temporal GP alone (``predict_gp_field``), the
            seed's baseline without dynamics.
        ax : matplotlib Axes or None, default=None
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : SurfaceSectionDisplay
            With ``slice_axis_`` and ``slice_value_`` (None for 2-D fields).
        """
        check_matplotlib_support(f"{cls.__name__}.from_estimator")
        if not hasattr(estimator, "predict_field"):
            raise TypeError(
                "estimator must be a DGPISRegressor (with predict_field); got "
                f"{type(estimator).__name__}."
            )
        check_is_fitted(estimator)
        if field not in ("dynamic", "gp"):
            raise ValueError(f"field must be 'dynamic' or 'gp'; got {field!r}.")
        predict = (
            estimator.predict_field
            if field == "dynamic"
            else estimator.predict_gp_field
        )
        mean, var = predict(t)
        grid = tuple(np.asarray(g, dtype=float) for g in estimator.grid_)
        gu, gv, m, s, axis, value = _section(mean, var, grid, slice_axis, slice_value)
        d = len(grid)
        names = ("x", "y", "z")
        kept = [a for a in range(d) if a != axis]
        pts = None
        if points is not None:
            pts = as_float(points, "points", ndim=2)
            if pts.shape[1] not in (d, d + 1):
                raise ValueError(
                    f"points must have {d} (space) or {d + 1} (space, time) columns; "
                    f"got {pts.shape[1]}."
                )
            if axis is not None:
                step = float(np.abs(np.diff(grid[axis])).min())
                slab = step if slab is None else check_positive(slab, "slab")
                pts = pts[np.abs(pts[:, axis] - value) <= slab]
            pts = pts[:, kept]
        title = f"t = {float(t):g}"
        if axis is not None:
            title += f", {names[axis]} = {value:.3g}"
        display = cls(
            grid_u=gu,
            grid_v=gv,
            mean=m,
            std=s,
            level=float(estimator.threshold_) if level is None else level,
            points=pts,
            labels=(names[kept[0]], names[kept[1]]),
            title=title,
        )
        display.slice_axis_, display.slice_value_ = axis, value
        return display.plot(ax=ax, **kwargs)
