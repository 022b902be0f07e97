"""Scoring a DGPIS surface forecast against the true scan and the baselines."""

from numbers import Integral, Real

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from sklearn.utils.validation import check_is_fitted

from ..metrics import hausdorff_distance, mean_surface_distance

__all__ = ["evaluate_surface_forecast", "point_cloud_max_diameter"]


def _circle_diameter(xy, max_misfit=0.08):
    """Diameter of the algebraic (Kasa) least-squares circle through 2-D points.

    0 when the part is not round (radial misfit above ``max_misfit`` of the
    radius: a branching cross-section, a cap).
    """
    a = np.column_stack([xy, np.ones(len(xy))])
    rhs = -np.sum(xy**2, axis=1)
    (d, e, f), *_ = np.linalg.lstsq(a, rhs, rcond=None)
    r2 = (d**2 + e**2) / 4.0 - f
    if not r2 > 0:
        return 0.0
    r = float(np.sqrt(r2))
    misfit = np.std(np.linalg.norm(xy + 0.5 * np.array([d, e]), axis=1) - r)
    return 2.0 * r if misfit <= max_misfit * r else 0.0


def point_cloud_max_diameter(points, axis=None, slab=3.0, min_points=12):
    """Largest cross-section diameter of a tubular point cloud.

    The cloud is cut into slabs of width ``slab`` perpendicular to ``axis``;
    in each slab the points are split into connected parts (links shorter
    than 5 times the cloud's median nearest-neighbour spacing), so that two
    iliac branches are two parts, and a part's diameter is that of its
    least-squares (Kasa) circle, counted only where the part is round
    (radial misfit under 8% of the radius). Returns the largest over slabs
    and parts.

    Parameters
    ----------
    points : array-like of shape (n, 3)
        Surface points.
    axis : int or None, default=None
        The vessel's long axis; None takes the axis of largest extent.
    slab : float, default=3.0
        Slab width (data units).
    min_points : int, default=12
        Parts with fewer points are ignored.

    Returns
    -------
    diameter : float
    """
    if (
        isinstance(min_points, (bool, np.bool_))
        or not isinstance(min_points, Integral)
        or min_points < 3
    ):
        raise ValueError(f"min_points must be an int >= 3; got {min_points!r}.")
    if isinstance(slab, (bool, np.bool_)) or not isinstance(slab, Real):
        raise TypeError(f"slab must be a positive number; got {slab!r}.")
    if not (np.isfinite(slab) and slab > 0):
        raise ValueError(f"slab must be a finite number > 0; got {slab!r}.")
    if axis is not None and (
        isinstance(axis, (bool, np.bool_))
        or not isinstance(axis, Integral)
        or not 0 <= axis < 3
    ):
        raise ValueError(f"axis must be 0, 1, 2 or None; got {axis!r}.")
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < min_points:
        raise ValueError(
            f"points must have shape (n >= {min_points}, 3); got {points.shape}."
        )
    if not np.all(np.isfinite(points)):
        raise ValueError("points contain NaN or infinity.")
    axis = int(np.argmax(np.ptp(points, axis=0))) if axis is None else int(axis)
    s = points[:, axis]
    with np.errstate(over="ignore"):
        n_slabs = float(np.ptp(s)) / slab
    if not n_slabs < 2**53:
        raise ValueError(
            f"slab={slab!r} cuts the cloud's extent {float(np.ptp(s)):.3g} along "
            f"axis {axis} into more slabs than can be counted; slab is in the units "
            "of the points."
        )
    other = [r for r in range(3) if r != axis]
    link = 5.0 * float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
    keys = np.floor((s - s.min()) / slab).astype(np.int64)
    best = 0.0
    for key in np.unique(keys):
        xy = points[keys == key][:, other]
        if len(xy) < min_points:
            continue
        tree = cKDTree(xy)
        graph = tree.sparse_distance_matrix(tree, max(link, np.finfo(float).tiny))
        _, labels = connected_components(graph, directed=False)
        for lab in np.unique(labels):
            part = xy[labels == lab]
            if len(part) >= min_points:
                best = max(best, _circle_diameter(part))
    return best


#: options of :func:`~sklearn_predmodels.metrics.maximum_diameter_curve` for
#: the forecast meshes: a coarser centerline sampling than its defaults (see
#: the DGPIS user guide for how closely the largest diameter agrees)
MESH_DIAMETER_OPTIONS = {"spacing": 1.0, "max_edge": 3.0}


def mesh_max_diameter(mesh, **options):
    """Largest maximum-inscribed-sphere diameter along a closed mesh's centerline.

    :func:`~sklearn_predmodels.metrics.maximum_diameter_curve` (the main
    branch, from the wider end) with :data:`MESH_DIAMETER_OPTIONS` unless
    given; NaN when the mesh has no usable interior.
    """
    from ..metrics import maximum_diameter_curve

    try:
        return float(
            np.max(maximum_diameter_curve(mesh, **{**MESH_DIAMETER_OPTIONS, **options}))
        )
    except ValueError:
        return np.nan


def _scores(pred, true, d_pred, d_true):
    if len(pred) == 0:
        return {
            "hausdorff": np.inf,
            "mean_distance": np.inf,
            "max_diameter_error": np.inf,
            "max_diameter": np.nan,
        }
    return {
        "hausdorff": hausdorff_distance(pred, true),
        "mean_distance": mean_surface_distance(pred, true),
        "max_diameter_error": abs(d_pred - d_true),
        "max_diameter": d_pred,
    }


def _point_diameter(points, axis):
    return point_cloud_max_diameter(points, axis) if len(points) >= 12 else np.nan


def evaluate_surface_forecast(
    model,
    t,
    true_points,
    last_points,
    *,
    n_points=None,
    baselines=True,
    true_mesh=None,
    last_mesh=None,
):
    """Score a fitted DGPIS forecast at time ``t`` beside the trivial baselines.

    Methods scored against ``true_points`` (the scan at ``t``):

    * ``"dgpis"``: ``model.predict_point_cloud(t)``;
    * ``"last_scan"``: ``last_points``, reusing the last scan unchanged;
    * ``"zero_growth"``: the model's field with ``A = 0`` (its field at the
      last training scan, same extraction);
    * ``"st_gp"``: the spatio-temporal GP (4.6) alone extrapolated to ``t``
      (section 4.2.5), same extraction from its grid mean.

    Each gets the Hausdorff distance ([1]_ Appendix B eq. (6)), the mean
    surface distance, the maximum diameter and its absolute error. With
    ``true_mesh`` and ``last_mesh`` the diameters are the largest of
    :func:`~sklearn_predmodels.metrics.maximum_diameter_curve` (inscribed
    spheres along the centerline, [1]_ section 5.1.1) on meshes: the given
    ones for the truth and the last scan, ``model.predict_mesh`` (largest
    part) for the model's fields. Without them,
    :func:`point_cloud_max_diameter` on the point clouds (slab circles; it
    can mistake a branching slab for one round part).
    For ``"dgpis"`` also ``"coverage"``: the fraction of true points where the
    predicted field is within ``1.96`` predictive standard deviations of 0
    (field variance plus the fitted noise variance, as for a new observation).

    Parameters
    ----------
    model : DGPISRegressor
        Fitted on the scans before ``t``.
    t : float
        Time of the true scan.
    true_points : array-like of shape (n, 3)
        The true scan.
    last_points : array-like of shape (m, 3)
        The last training scan's points.
    n_points : int or None, default=None
        Points of the predicted clouds; None uses the number of true points.
    baselines : bool, default=True
        Also score ``"zero_growth"`` and ``"st_gp"`` (``"last_scan"`` always).
    true_mesh, last_mesh : trimesh.Trimesh or None, default=None
        Closed surfaces of the true scan and of the last training scan (e.g.
        ``make_aaa_scans(...).meshes``); give both for the mesh diameters.

    Returns
    -------
    scores : dict of str to dict
        ``scores[method][metric]``; ``scores["true_max_diameter"]`` and
        ``scores["diameter_method"]`` (``"mesh"`` or ``"points"``) too.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import make_aaa_scans  # doctest: +SKIP
    >>> from sklearn_predmodels.gaussian_process import (  # doctest: +SKIP
    ...     DGPISRegressor, evaluate_surface_forecast)
    >>> data = make_aaa_scans([0, 1, 2, 3], n_points=600, random_state=0)  # doctest: +SKIP
    >>> train = data.points[data.scan_index < 3]  # doctest: +SKIP
    >>> model = DGPISRegressor(random_state=0).fit(train)  # doctest: +SKIP
    >>> test = data.points[data.scan_index == 3, :3]  # doctest: +SKIP
    >>> last = data.points[data.scan_index == 2, :3]  # doctest: +SKIP
    >>> scores = evaluate_surface_forecast(  # doctest: +SKIP
    ...     model, 3.0, test, last, true_mesh=data.meshes[3], last_mesh=data.meshes[2])
    """
    check_is_fitted(model)
    true = np.asarray(true_points, dtype=float)
    last = np.asarray(last_points, dtype=float)
    for name, arr in (("true_points", true), ("last_points", last)):
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) < 12:
            raise ValueError(f"{name} must have shape (n >= 12, 3); got {arr.shape}.")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} contains NaN or infinity.")
    if isinstance(t, (bool, np.bool_)) or not isinstance(t, Real):
        raise TypeError(f"t must be a finite real number; got {t!r}.")
    if not isinstance(baselines, (bool, np.bool_)):
        raise TypeError(f"baselines must be True or False; got {baselines!r}.")
    if (true_mesh is None) != (last_mesh is None):
        raise ValueError("give both true_mesh and last_mesh, or neither.")
    use_mesh = true_mesh is not None
    n_points = len(true) if n_points is None else n_points
    axis = int(np.argmax(np.ptp(true, axis=0)))
    t = float(t)
    t_last = float(model.scan_times_[-1])

    def model_diameter(points, time, field=None):
        if not use_mesh:
            return _point_diameter(points, axis)
        try:
            if field is None:
                mesh = model.predict_mesh(time, largest_component=True)
            else:
                mesh = model.predict_mesh(field=field, largest_component=True)
        except ValueError:
            return np.nan
        return mesh_max_diameter(mesh)

    if use_mesh:
        d_true, d_last = mesh_max_diameter(true_mesh), mesh_max_diameter(last_mesh)
    else:
        d_true, d_last = _point_diameter(true, axis), _point_diameter(last, axis)
    pred = model.predict_point_cloud(t, n_points=n_points)
    out = {
        "true_max_diameter": d_true,
        "diameter_method": "mesh" if use_mesh else "points",
    }
    out["dgpis"] = _scores(pred, true, model_diameter(pred, t), d_true)
    mean, std = model.predict(
        np.column_stack([true, np.full(len(true), t)]), return_std=True
    )
    sd = np.sqrt(std**2 + model.hyperparameters_[-1] ** 2)
    out["dgpis"]["coverage"] = float(np.mean(np.abs(mean) <= 1.96 * sd))
    out["last_scan"] = _scores(last, true, d_last, d_true)
    if baselines:
        still = model.predict_point_cloud(t_last, n_points=n_points)
        out["zero_growth"] = _scores(still, true, model_diameter(still, t_last), d_true)
        gp_mean = model.predict_gp_field(t)
        gp_pred = model.predict_point_cloud(t_last, n_points=n_points, field=gp_mean)
        d_gp = model_diameter(gp_pred, t_last, gp_mean)
        out["st_gp"] = _scores(gp_pred, true, d_gp, d_true)
    return out
