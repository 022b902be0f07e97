"""Distances between point clouds and surfaces (dissertation Appendix B, eq. (6))."""

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["directed_hausdorff_distance", "hausdorff_distance", "mean_surface_distance"]


def _as_points(P, name):
    if hasattr(P, "vertices") and not isinstance(P, np.ndarray):  # a trimesh
        P = P.vertices
    P = np.asarray(P, dtype=float)
    if P.ndim != 2 or P.shape[0] == 0 or P.shape[1] == 0:
        raise ValueError(
            f"{name} must be a non-empty array of shape (n_points, n_dims); "
            f"got shape {P.shape}."
        )
    if not np.all(np.isfinite(P)):
        raise ValueError(f"{name} must contain only finite coordinates.")
    return P


def _as_point_pair(P, O):  # noqa: E741 (the dissertation's names)
    P, O = _as_points(P, "P"), _as_points(O, "O")  # noqa: E741
    if P.shape[1] != O.shape[1]:
        raise ValueError(
            f"P and O must have the same number of dimensions; got {P.shape[1]} "
            f"and {O.shape[1]}."
        )
    return P, O


def _common_frame(a, b):
    """Both clouds centred on their common box and divided by a power of two.

    The k-d tree squares coordinate differences, which overflow beyond ~1e154 and
    underflow below ~1e-154. Centring on the middle of the common bounding box
    (computed without overflow) keeps differences of nearby points exact however
    far from the origin they lie, and dividing by a power of two that brings the
    coordinates near 1 is exact, so any finite coordinates work. Returns the two
    clouds in that frame and the scale to multiply the distances back by.
    """
    lo = np.minimum(a.min(axis=0), b.min(axis=0))
    hi = np.maximum(a.max(axis=0), b.max(axis=0))
    centre = 0.5 * lo + 0.5 * hi
    a, b = a - centre, b - centre
    top = max(float(np.max(np.abs(a))), float(np.max(np.abs(b))))
    if top == 0.0:
        return a, b, 1.0
    scale = float(np.ldexp(1.0, int(np.frexp(top)[1]) - 1))
    return a / scale, b / scale, scale


def _nearest_distances(source, target):
    source, target, scale = _common_frame(source, target)
    with np.errstate(over="ignore"):
        distances = cKDTree(target).query(source, k=1)[0] * scale
    if not np.all(np.isfinite(distances)):
        raise ValueError(
            "a distance between P and O exceeds float64's range (points on "
            "opposite sides near +-1e308); rescale the coordinates."
        )
    return distances


def directed_hausdorff_distance(P, O):  # noqa: E741 (the dissertation's names)
    """Directed Hausdorff distance ``h(P, O) = max_{p in P} min_{o in O} ||p - o||``.

    Parameters
    ----------
    P : array-like of shape (n_points, n_dims) or trimesh.Trimesh
        Source points (a mesh contributes its vertices).
    O : array-like of shape (m_points, n_dims) or trimesh.Trimesh
        Target points.

    Returns
    -------
    distance : float

    See Also
    --------
    hausdorff_distance : The symmetric distance (6).
    scipy.spatial.distance.directed_hausdorff : The same value by early-break search.

    Notes
    -----
    Exact, by nearest-neighbour queries on a k-d tree of ``O``; ``h`` enters the
    Hausdorff distance of [1]_ eq. (6).

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, Appendix B, eq. (6).

    Examples
    --------
    >>> from sklearn_predmodels.metrics import directed_hausdorff_distance
    >>> u = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]
    >>> v = [(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0), (0.0, -4.0)]
    >>> round(directed_hausdorff_distance(u, v), 6)
    2.236068
    """
    P, O = _as_point_pair(P, O)  # noqa: E741
    return float(np.max(_nearest_distances(P, O)))


def hausdorff_distance(P, O):  # noqa: E741 (the dissertation's names)
    """Hausdorff distance ``H(P, O) = max(h(P, O), h(O, P))`` ([1]_ Appendix B eq. (6)).

    Parameters
    ----------
    P : array-like of shape (n_points, n_dims) or trimesh.Trimesh
        Predicted points.
    O : array-like of shape (m_points, n_dims) or trimesh.Trimesh
        Observed (true) points.

    Returns
    -------
    distance : float

    See Also
    --------
    directed_hausdorff_distance : The one-sided distance.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, Appendix B, eq. (6).
    .. [2] D. P. Huttenlocher, G. A. Klanderman and W. J. Rucklidge (1993),
       "Comparing images using the Hausdorff distance", IEEE TPAMI 15(9).

    Examples
    --------
    >>> from sklearn_predmodels.metrics import hausdorff_distance
    >>> u = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]
    >>> v = [(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0), (0.0, -4.0)]
    >>> hausdorff_distance(u, v)
    3.0
    """
    return max(directed_hausdorff_distance(P, O), directed_hausdorff_distance(O, P))


def mean_surface_distance(P, O):  # noqa: E741 (the dissertation's names)
    """Symmetric mean nearest-neighbour distance between two point clouds.

    ``0.5 * (mean_{p in P} min_{o in O} ||p - o|| + mean_{o in O} min_{p in P} ||p - o||)``
    (the symmetric chamfer distance with unsquared distances). Unlike the
    Hausdorff distance ([1]_ Appendix B eq. (6)), which is the worst point,
    it scores the whole surface; a fresh sample of the same surface sets its
    floor (both shrink like ``n^(-1/2)`` in 3-D for a fixed area).

    Parameters
    ----------
    P : array-like of shape (n_points, n_dims) or trimesh.Trimesh
        Predicted points (a mesh contributes its vertices).
    O : array-like of shape (m_points, n_dims) or trimesh.Trimesh
        Observed (true) points.

    Returns
    -------
    distance : float

    See Also
    --------
    hausdorff_distance : The largest nearest-neighbour distance.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, Appendix B, eq. (6).

    Examples
    --------
    >>> from sklearn_predmodels.metrics import mean_surface_distance
    >>> u = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]
    >>> v = [(2.0, 0.0), (0.0, 2.0), (-2.0, 0.0), (0.0, -4.0)]
    >>> round(mean_surface_distance(u, v), 6)
    1.404508
    """
    P, O = _as_point_pair(P, O)  # noqa: E741
    d_po = _nearest_distances(P, O)
    d_op = _nearest_distances(O, P)
    return float(0.5 * (d_po.mean() + d_op.mean()))
