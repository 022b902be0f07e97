"""SurfaceSectionDisplay: a cross-section of a predicted implicit-surface field (dissertation chapter 4)."""

from numbers import Integral, Real

import numpy as np
from sklearn.utils.validation import check_is_fitted

from ._base import as_float, check_matplotlib_support, check_positive, get_axes, style

__all__ = ["SurfaceSectionDisplay"]


def _section(mean, std, grid, slice_axis, slice_value):
    """The 2-D slice ``(grid_u, grid_v, mean (n_v, n_u), std, slice_value)``."""
    d = len(grid)
    if d == 2:
        if slice_axis is not None or slice_value is not None:
            raise ValueError(
                "slice_axis and slice_value apply to 3-D fields; this field is 2-D."
            )
        return grid[0], grid[1], mean.T, std.T, None, None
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
    s = np.take(std, index, axis=slice_axis)
    return grid[u_axis], grid[v_axis], m.T, s.T, slice_axis, float(axis_grid[index])


def _band_coordinate(mean, std, level, n_std):
    """``(mean - level) / (n_std std)``: the band is where it lies in [-1, 1].

    A smooth field (unlike ``|mean - level| - n_std std``, whose kink on the
    surface falls between grid nodes), so that the band's contours interpolate
    between nodes on either side of the surface and a band narrower than a
    grid step still fills the strip between its edges ``mean -+ n_std std =
    level``. Nodes of zero standard deviation lie outside the band (or on the
    surface itself, at 0).
    """
    offset = mean - level
    scale = n_std * std
    outside = np.where(offset == 0, 0.0, np.sign(offset) * 1e6)
    with np.errstate(over="ignore"):
        z = np.divide(offset, scale, out=outside, where=scale > 0)
    return np.clip(z, -1e6, 1e6)


class SurfaceSectionDisplay:
    """A slice of an implicit-surface field with its level contour and uncertainty band.

    Figure 4.2 of [1]_: a cross-section of the field ``f(x, t)``, negative
    inside the aorta, with the surface as the contour ``f = level``. The
    ``+-n_std`` standard-deviation band is drawn as the two contours
    ``f - n_std sd = level`` and ``f + n_std sd = level`` and the shaded
    region between them, where ``|f - level| <= n_std sd``: outside it a site
    lies on the side of the surface its mean says with probability at least
    ``Phi(n_std)`` (97.7% for ``n_std=2``, Gaussian marginals), so the band
    holds the sites whose side is uncertain. Points of a scan near the slice
    can be overlaid.

    Build it with :meth:`from_estimator` (a fitted
    :class:`~sklearn_predmodels.gaussian_process.DGPISRegressor`), with
    :meth:`from_predictions` (a 2-D or 3-D field predicted on a grid by any
    model) or with the constructor and :meth:`plot`. By default the surface
    is a black contour, the band an orange shade with dashed orange edges
    (so that a thin band still shows beside the surface), and the legend sits
    below the axes.

    Parameters
    ----------
    grid_u, grid_v : array-like of shape (n_u,) and (n_v,)
        Coordinates of the slice's horizontal and vertical axes.
    mean : array-like of shape (n_v, n_u)
        Field mean at ``(grid_u[j], grid_v[i])``.
    std : array-like of shape (n_v, n_u)
        Field standard deviation.
    level : float, default=0.0
        Surface level (DGPISRegressor's threshold ``threshold_``; 0 is the
        zero level set of [1]_).
    points : array-like of shape (n_points, 2) or None, default=None
        Surface points in the slice's coordinates ``(u, v)``.
    labels : (str, str), default=("x", "y")
        Axis labels.
    title : str or None, default=None
        Title of the axes.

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
    legend_ : matplotlib Legend
        Entries for the surface, the band and the points (proxy artists: a
        contour set has no legend handle of its own).
    points_ : matplotlib PathCollection or None
    colorbar_ : matplotlib Colorbar
    ax_ : matplotlib Axes
    figure_ : matplotlib Figure

    See Also
    --------
    sklearn_predmodels.gaussian_process.DGPISRegressor : The field's model.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation; chapter 4, eqs. (4.5), (4.10), Figure 4.2,
       Appendix B.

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
        name=None,
        contour_kwargs=None,
        band_kwargs=None,
        band_fill_kwargs=None,
        point_kwargs=None,
        legend_kwargs=None,
        **kwargs,
    ):
        """Draw the field, its level contour and the uncertainty band.

        Parameters
        ----------
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        n_std : float, default=2.0
            Half-width of the band in standard deviations.
        cmap : str or Colormap, default="viridis"
            Colour map of the mean.
        name : str or None, default=None
            Title of the axes, e.g. the model's name; None uses ``title``.
        contour_kwargs, band_kwargs, band_fill_kwargs, point_kwargs : dict or \
                None, default=None
            Keywords of the level contour, of the two band contours, of the
            band's ``contourf`` and of the points' ``scatter``.
        legend_kwargs : dict or None, default=None
            Keywords of ``ax.legend`` (default: below the axes, where it hides
            no part of the field).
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
        for what, arr in (("mean", mean), ("std", std)):
            if arr.shape != (len(gv), len(gu)):
                raise ValueError(
                    f"{what} must have shape (len(grid_v), len(grid_u)) = "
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
        kw = style(
            {"colors": ["tab:orange"], "alpha": 0.45, "zorder": 1.5}, band_fill_kwargs
        )
        self.band_fill_ = ax.contourf(
            gu, gv, _band_coordinate(mean, std, level, n_std), levels=[-1.0, 1.0], **kw
        )
        kw = style(
            {
                "colors": "tab:orange",
                "linewidths": 1.0,
                "linestyles": "dashed",
                "zorder": 2,
            },
            band_kwargs,
        )
        self.band_contours_ = (
            ax.contour(gu, gv, mean - n_std * std, levels=[level], **kw),
            ax.contour(gu, gv, mean + n_std * std, levels=[level], **kw),
        )
        ckw = style(
            {"colors": "black", "linewidths": 1.5, "zorder": 2.5}, contour_kwargs
        )
        self.contour_ = ax.contour(gu, gv, mean, levels=[level], **ckw)
        self.points_ = None
        if self.points is not None:
            pts = as_float(self.points, "points", ndim=2)
            if pts.shape[1] != 2:
                raise ValueError(
                    f"points must have shape (n_points, 2) in the slice's coordinates; "
                    f"got {pts.shape}."
                )
            pkw = style(
                {
                    "color": "white",
                    "edgecolor": "black",
                    "linewidths": 0.5,
                    "s": 12,
                    "zorder": 3,
                    "label": "scan points",
                },
                point_kwargs,
            )
            self.points_ = ax.scatter(*pts.T, **pkw)
        self.legend_ = self._legend(ax, level, n_std, kw, legend_kwargs)
        labels = tuple(self.labels)
        if len(labels) != 2:
            raise ValueError(f"labels must be two strings; got {self.labels!r}.")
        ax.set_xlabel(labels[0])
        ax.set_ylabel(labels[1])
        ax.set_aspect("equal", adjustable="box")
        title = self.title if name is None else name
        if title:
            ax.set_title(title)
        self.ax_, self.figure_ = ax, fig
        return self

    def _legend(self, ax, level, n_std, band_kw, legend_kwargs):
        """Legend of proxies in the drawn styles: surface, band, points."""
        from matplotlib.colors import to_rgba
        from matplotlib.lines import Line2D
        from matplotlib.patches import Patch

        def color(artist):
            rgba = np.atleast_2d(artist.get_edgecolor())
            return to_rgba(rgba[0]) if len(rgba) else "none"

        fill = self.band_fill_
        face = fill.get_facecolor()
        contour = self.contour_
        handles = [
            Line2D(
                [],
                [],
                color=color(contour),
                linewidth=float(np.ravel(contour.get_linewidth())[0]),
            ),
            Patch(
                facecolor=face[0] if len(face) else "none",
                edgecolor=color(self.band_contours_[0]),
                linestyle=band_kw.get("linestyles", "dashed"),
            ),
        ]
        labels = [f"surface (f = {level:g})", f"+-{n_std:g} sd band"]
        if not np.any(np.asarray(self.std, dtype=float) > 0):
            # a field without uncertainty has no band to list
            handles, labels = handles[:1], labels[:1]
        if self.points_ is not None:
            handles.append(self.points_)
            labels.append(self.points_.get_label())
        kw = style(
            {
                "loc": "upper center",
                "bbox_to_anchor": (0.5, -0.12),
                "ncols": len(handles),
                "frameon": False,
            },
            legend_kwargs,
        )
        return ax.legend(handles, labels, **kw)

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
        name=None,
        **kwargs,
    ):
        """Section at time ``t`` of a fitted DGPISRegressor's field.

        Parameters
        ----------
        estimator : DGPISRegressor
            Fitted.
        t : float
            Time of the field (``predict_field(t)``; after the last scan the
            forecast (4.10), whose standard deviation grows with the horizon).
        slice_axis : int or None, default=None
            For 3-D fields, the axis held fixed (None: the last, giving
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
            baseline without dynamics of [1]_ section 4.2.5.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Title of the axes; None gives the time and the slice.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : SurfaceSectionDisplay
            With ``slice_axis_`` and ``slice_value_`` (None for 2-D fields).

        References
        ----------
        .. [1] "Predictive Models for Robotics and Biomedical Applications",
           doctoral dissertation.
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
        mean, std = predict(t, return_std=True)
        display = cls._from_field(
            estimator.grid_,
            mean,
            std,
            slice_axis=slice_axis,
            slice_value=slice_value,
            level=float(estimator.threshold_) if level is None else level,
            points=points,
            slab=slab,
            title=f"t = {float(t):g}",
        )
        return display.plot(ax=ax, name=name, **kwargs)

    @classmethod
    def from_predictions(
        cls,
        grid,
        mean,
        std,
        *,
        slice_axis=None,
        slice_value=None,
        level=0.0,
        points=None,
        slab=None,
        ax=None,
        name=None,
        **kwargs,
    ):
        """Section of a field predicted on a grid by any model.

        Parameters
        ----------
        grid : sequence of 2 or 3 array-like
            The grid's axes (``grid[k]`` of shape ``(n_k,)``), as
            DGPISRegressor's ``grid_``.
        mean : array-like of shape (n_0, n_1) or (n_0, n_1, n_2)
            Field mean, indexed like ``np.meshgrid(*grid, indexing="ij")``.
        std : array-like of the shape of mean
            Field standard deviation.
        slice_axis : int or None, default=None
            For 3-D fields, the axis held fixed (None: the last).
        slice_value : float or None, default=None
            Where along ``slice_axis``; the nearest grid plane is drawn (None:
            the middle plane).
        level : float, default=0.0
            Surface level.
        points : array-like of shape (n_points, d) or (n_points, d + 1) or None
            Surface points (a last time column is ignored); for 3-D fields
            only those within ``slab`` of the plane are drawn.
        slab : float or None, default=None
            Half-thickness of the slab of points drawn; None is one grid step.
        ax : matplotlib Axes or None, default=None
            Axes to draw on; None makes a new figure.
        name : str or None, default=None
            Title of the axes; None describes the slice.
        **kwargs : dict
            Passed to :meth:`plot`.

        Returns
        -------
        display : SurfaceSectionDisplay
            With ``slice_axis_`` and ``slice_value_`` (None for 2-D fields).
        """
        check_matplotlib_support(f"{cls.__name__}.from_predictions")
        grid = list(grid)
        shape = tuple(len(g) for g in grid)
        checked = []
        for what, arr in (("mean", mean), ("std", std)):
            arr = as_float(arr, what, ndim=(2, 3))
            if arr.shape != shape:
                raise ValueError(
                    f"{what} must have the grid's shape {shape}; got {arr.shape}."
                )
            checked.append(arr)
        display = cls._from_field(
            grid,
            *checked,
            slice_axis=slice_axis,
            slice_value=slice_value,
            level=level,
            points=points,
            slab=slab,
            title=None,
        )
        return display.plot(ax=ax, name=name, **kwargs)

    @classmethod
    def _from_field(
        cls, grid, mean, std, *, slice_axis, slice_value, level, points, slab, title
    ):
        """The display of the section of a 2-D or 3-D field on ``grid``."""
        grid = tuple(np.asarray(g, dtype=float) for g in grid)
        gu, gv, m, s, axis, value = _section(mean, std, grid, slice_axis, slice_value)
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
        if axis is not None:
            where = f"{names[axis]} = {value:.3g}"
            title = where if title is None else f"{title}, {where}"
        display = cls(
            grid_u=gu,
            grid_v=gv,
            mean=m,
            std=s,
            level=level,
            points=pts,
            labels=(names[kept[0]], names[kept[1]]),
            title=title,
        )
        display.slice_axis_, display.slice_value_ = axis, value
        return display
