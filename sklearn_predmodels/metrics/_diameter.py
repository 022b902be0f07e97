"""Maximum diameter curves of tubular surfaces (dissertation section 5.1.1).

The dissertation describes an aneurysm by its maximum diameter curve (MDC): the
diameter of the maximally inscribed sphere, "the largest sphere within the outer
arterial wall surface", moved along the vessel, whose centre traces the
centerline (section 5.1.1, after Gharahi et al.), at 221 sites.
:func:`maximum_diameter_curve` computes it from a surface mesh the way vmtk does (Antiga et al. 2003): the centerline is the minimal path through
the interior Voronoi diagram of the surface points, with a cost per unit length
of ``1 / R`` (``R`` the inscribed sphere radius), so it runs through the centres
of the largest inscribed spheres.
"""

import numbers
import warnings
from typing import NamedTuple

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import Delaunay, QhullError, cKDTree

from ..utils._memory import check_memory

__all__ = ["maximum_diameter_curve"]

# the dense surface sampling is refused beyond this many lattice points (memory)
_MAX_SURFACE_POINTS = 10_000_000
# the smoothing Gaussian's width is capped at this many path lengths
_MAX_SMOOTHING_LENGTHS = 10


def _as_mesh(mesh):
    """``(vertices, faces)`` from a trimesh mesh or a ``(vertices, faces)`` pair."""
    if hasattr(mesh, "vertices") and hasattr(mesh, "faces"):
        vertices, faces = mesh.vertices, mesh.faces
    elif isinstance(mesh, (tuple, list)) and len(mesh) == 2:
        vertices, faces = mesh
    else:
        raise TypeError(
            "mesh must be a trimesh.Trimesh or a (vertices, faces) pair; got "
            f"{type(mesh).__name__}."
        )
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 5:
        raise ValueError(
            f"mesh vertices must have shape (n_vertices >= 5, 3); got {vertices.shape}."
        )
    if (
        faces.ndim != 2
        or faces.shape[1] != 3
        or not np.issubdtype(faces.dtype, np.integer)
    ):
        raise ValueError(
            f"mesh faces must be integers of shape (n_faces, 3); got {faces.shape}."
        )
    if len(faces) < 4:
        raise ValueError(f"mesh has {len(faces)} faces: a closed surface needs >= 4.")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError("mesh faces index vertices that do not exist.")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh vertices contain NaN or infinity.")
    faces = faces.astype(np.int64)
    _check_closed(faces)
    _check_volume(vertices, faces)
    return vertices, faces


def _check_closed(faces):
    """Raise unless every edge is shared by exactly two faces (a closed surface).

    An open surface has no inside: the inscribed spheres and the centerline would
    leak out of its open ends.
    """
    if len(faces) < 4:
        raise ValueError(f"mesh has {len(faces)} faces: a closed surface needs >= 4.")
    # faces with a repeated vertex (zero area, as marching cubes makes) bound nothing
    faces = faces[
        (faces[:, 0] != faces[:, 1])
        & (faces[:, 1] != faces[:, 2])
        & (faces[:, 0] != faces[:, 2])
    ]
    edges = np.sort(
        np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1
    )
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if np.any(counts != 2):
        n_open = int(np.sum(counts == 1))
        n_over = int(np.sum(counts > 2))
        raise ValueError(
            "mesh is not a closed (watertight) surface: "
            f"{n_open} edges belong to one face only (open boundary) and {n_over} "
            "to more than two; cap the open ends (e.g. trimesh's fill_holes or "
            "vmtk's capping) before computing the maximum diameter curve."
        )


def _check_volume(vertices, faces):
    """Raise when the closed surface encloses no volume (a flat or collapsed mesh).

    The enclosed volume is compared with the cube of the bounding box's longest
    side, in units of that side (so the test is the same at any scale); a mesh
    flattened onto a plane or a line has no interior for inscribed spheres.
    """
    side = float(np.max(np.ptp(vertices, axis=0)))
    if not side > 0:
        raise ValueError("the mesh vertices coincide: the mesh encloses no volume.")
    unit = (vertices - vertices.min(axis=0)) / side
    v0, v1, v2 = unit[faces[:, 0]], unit[faces[:, 1]], unit[faces[:, 2]]
    volume = abs(np.einsum("ij,ij->", v0, np.cross(v1 - v0, v2 - v0))) / 6.0
    if not volume > 1e-9:
        raise ValueError(
            "the mesh encloses no volume (it is flat: all its vertices lie on a "
            "plane or a line), so it has no interior for inscribed spheres."
        )


def _vertex_normals(vertices, faces):
    """Area-weighted vertex normals, oriented outwards (positive signed volume)."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    face_normals = np.cross(v1 - v0, v2 - v0)  # length = 2 * area
    signed_volume = np.einsum("ij,ij->", v0, face_normals) / 6.0
    normals = np.zeros_like(vertices)
    for k in range(3):
        np.add.at(normals, faces[:, k], face_normals)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    return normals * (1.0 if signed_volume >= 0 else -1.0)


def _dense_surface_points(vertices, faces, spacing):
    """Points on every triangle on a barycentric lattice finer than ``spacing``."""
    tri = vertices[faces]  # (F, 3, 3)
    edges = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    ratio = np.ceil(edges / spacing)
    n_points = float(np.sum((ratio + 1.0) * (ratio + 2.0) / 2.0))
    if n_points > _MAX_SURFACE_POINTS:
        raise ValueError(
            f"spacing={spacing} would sample about {n_points:.3g} surface points "
            f"(more than {_MAX_SURFACE_POINTS:,}) on triangles with edges up to "
            f"{edges.max():.3g}: spacing is in mesh units (the default 0.3 assumes "
            "millimetres); pass a larger spacing for this mesh."
        )
    levels = np.maximum(1, ratio.astype(int))
    points = [vertices]
    for k in np.unique(levels):
        i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
        keep = i + j <= k
        bary = np.column_stack([i[keep], j[keep], k - i[keep] - j[keep]]) / k
        sel = tri[levels == k]
        points.append(np.einsum("bk,fkd->fbd", bary, sel).reshape(-1, 3))
    # shared edges give each point once per triangle: merge points that agree
    # to 1e-10 of the mesh's size (any length unit)
    points = np.vstack(points)
    quantum = 1e-10 * float(np.max(np.ptp(vertices, axis=0)))
    _, first = np.unique(np.round(points / quantum), axis=0, return_index=True)
    return points[np.sort(first)]


def _interior_voronoi(vertices, normals, surface_tree):
    """Interior Voronoi vertices (Delaunay circumcentres) and their adjacency.

    A circumcentre is kept when it lies behind the outward normal of each of its
    tetrahedron's four vertices and its ball is (nearly) empty of surface points,
    i.e. it is the centre of an inscribed sphere.
    """
    # a tiny deterministic joggle (1e-7 of the bounding-box diagonal) breaks the
    # co-spherical ties of symmetric meshes (every ring of a trimesh cylinder is
    # co-circular with the next), whose degenerate Delaunay tetrahedra otherwise
    # give spurious circumcentres near the wall and a zigzag centerline. The
    # generator is seeded with a constant on purpose: this is a tie-breaking
    # perturbation inside a metric, not a random draw, so the same mesh must
    # always give the same curve (there is no fit and no random_state to honour)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    jitter = np.random.default_rng(0).normal(scale=1e-7 * diagonal, size=vertices.shape)
    vertices = vertices + jitter
    try:
        tri = Delaunay(vertices)
    except QhullError as exc:
        raise ValueError(f"the mesh vertices are degenerate (flat?): {exc}") from exc
    T = tri.simplices
    origin = vertices[T[:, 0]]
    M = vertices[T[:, 1:]] - origin[:, None, :]  # (m, 3, 3)
    rhs = 0.5 * np.einsum("mkd,mkd->mk", M, M)
    det = np.linalg.det(M)
    ok = np.abs(det) > 1e-12 * max(np.abs(det).max(), 1e-300)
    centres = np.zeros((len(T), 3))
    centres[ok] = np.linalg.solve(M[ok], rhs[ok][..., None])[..., 0]
    radius = np.linalg.norm(centres, axis=1)
    centres += origin
    behind = np.einsum("mkd,mkd->mk", centres[:, None, :] - vertices[T], normals[T])
    inner = ok & np.all(behind < 0, axis=1)
    # an inscribed ball holds no surface point (the Delaunay property guarantees it
    # for the vertices only): search up to 0.8 R, which keeps the KD-tree query cheap
    keep = inner.copy()
    found = surface_tree.query_ball_point(
        centres[inner], 0.8 * radius[inner], return_length=True
    )
    keep[inner] = found == 0
    index = np.flatnonzero(keep)
    if len(index) < 2:
        raise ValueError("the mesh has no interior: is it a closed tubular surface?")
    position = -np.ones(len(T), dtype=np.int64)
    position[index] = np.arange(len(index))
    neighbours = tri.neighbors[index]
    rows = np.repeat(np.arange(len(index)), 4)
    cols = position[np.where(neighbours >= 0, neighbours, 0)].ravel()
    valid = (neighbours.ravel() >= 0) & (cols >= 0)
    return centres[index], radius[index], rows[valid], cols[valid]


def _path(graph, source, target):
    _, predecessors = dijkstra(graph, indices=source, return_predecessors=True)
    if predecessors[target] < 0 and target != source:
        raise ValueError("source and target are not connected through the interior.")
    path = [target]
    while path[-1] != source:
        path.append(predecessors[path[-1]])
    return np.array(path[::-1])


def maximum_diameter_curve(
    mesh,
    n_points=221,
    *,
    source=None,
    target=None,
    spacing=0.3,
    max_edge=None,
    smoothing=1.0,
    return_centerline=False,
):
    """Maximum inscribed sphere diameters along the centerline of a tubular surface.

    The maximum diameter curve of [1]_ (sections 5.1.1-5.2): ``n_points``
    diameters at equal arclength steps along the centerline, from ``source`` to
    ``target``.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        A closed triangulated surface (e.g. a capped vessel), in any length unit;
        the diameters come back in that unit. Every edge must be shared by exactly
        two faces (faces with a repeated vertex are ignored); an open surface, or
        one that encloses no volume (flattened onto a plane), raises a
        ValueError.
    n_points : int, default=221
        Number of arclength samples (221 in [1]_).
    source, target : array-like of shape (3,), default=None
        Points near the two ends of the wanted centerline (vmtk's "seeds"); the
        nearest interior Voronoi vertices are used. By default the two ends of the
        longest centerline through the interior are used (for an aorta with its
        iliac bifurcation: the inlet and the farther iliac outlet, the main
        branch), ordered so that the wider end comes first.
    spacing : float, default=0.3
        Spacing of the surface points used for distances (in mesh units; the
        default suits millimetres, scale it with the unit: 3e-4 for metres). The
        surface is sampled on a lattice this fine on every triangle; a spacing
        that would give more than 10 million points raises a ValueError.
    max_edge : float, default=None
        Triangles are subdivided until no edge is longer than this before the
        Voronoi diagram is built (the diagram needs a dense sampling of the
        surface, with edges well below the vessel radius). None uses the median
        edge length.
    smoothing : float, default=1.0
        Standard deviation (mesh units; the default suits millimetres) of the
        Gaussian that smooths the Voronoi path before resampling; 0 turns it off.
        A value above a quarter of the centerline length warns (wrong unit?);
        widths beyond ten centerline lengths act as ten (the path is flat by
        then).
    return_centerline : bool, default=False
        Also return the centerline points and their arclength.

    Returns
    -------
    diameters : ndarray of shape (n_points,)
        Twice the distance from each centerline sample to the surface.
    points : ndarray of shape (n_points, 3)
        Centerline samples; only when ``return_centerline`` is True.
    arclength : ndarray of shape (n_points,)
        Arclength from the first sample; only when ``return_centerline`` is True.

    Notes
    -----
    The method is vmtk's (Antiga et al. 2003, the tool that produced the
    reference diameters): the Delaunay tetrahedra of the mesh vertices (joggled
    by 1e-7 of the bounding-box diagonal, deterministically, so that co-spherical
    vertices, as on every ring of an exact cylinder, give no degenerate
    tetrahedra) give the
    Voronoi vertices (circumcentres); those inside the surface (behind the outward
    normals of their four vertices, and whose ball holds no surface point) are
    centres of inscribed spheres. The centerline is the Dijkstra minimal path on
    the Voronoi adjacency graph with cost ``|c_a - c_b| / R``, which follows the
    largest inscribed spheres. The path is smoothed, resampled at equal arclength,
    and the radius at each sample is its distance to the surface (a KD-tree on
    surface points ``spacing`` apart, so it is the radius of the largest sphere
    centred there, to about ``spacing**2 / (4 R)``). Without end points the ends are the
    two farthest-apart interior Voronoi vertices (a double sweep of the graph), so
    on a capped tube the curve runs into the caps, where the spheres shrink.

    Memory: the surface sampling is capped at 10 million points, and the
    subdivision (from ``max_edge``) and the resampling (from ``n_points``) are
    estimated first and refused above the memory budget
    (:func:`sklearn_predmodels.utils.memory_budget`) with a
    :class:`~sklearn_predmodels.utils.MemoryBudgetError`.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications", doctoral
       dissertation, chapter 5, section 5.1.1 (maximally inscribed spheres along
       the centerline) and section 5.2 (the 221-site maximum diameter curve).
    .. [2] L. Antiga, B. Ene-Iordache and A. Remuzzi, "Computational geometry for
       patient-specific reconstruction and meshing of blood vessels from MR and
       CT angiography", IEEE TMI 22(5), 2003.

    Examples
    --------
    >>> import numpy as np
    >>> import trimesh
    >>> from sklearn_predmodels.metrics import maximum_diameter_curve
    >>> tube = trimesh.creation.cylinder(radius=3.0, height=20.0, sections=32)
    >>> v, f = trimesh.remesh.subdivide_to_size(tube.vertices, tube.faces, max_edge=1.0)
    >>> v = v + np.random.default_rng(0).normal(scale=0.01, size=v.shape)  # no ties
    >>> d = maximum_diameter_curve((v, f), n_points=11, source=[0, 0, -10], target=[0, 0, 10])
    >>> bool(abs(d[5] - 6.0) < 0.15)  # the tube's diameter, mid-way
    True
    """
    _check_curve_parameters(n_points, spacing, smoothing, max_edge)
    vertices, faces = _subdivided_mesh(*_as_mesh(mesh), max_edge)
    normals = _vertex_normals(vertices, faces)
    surface = cKDTree(
        _dense_surface_points(vertices, faces, spacing),
        leafsize=64,
        balanced_tree=False,
    )
    centres, radius, rows, cols = _interior_voronoi(vertices, normals, surface)
    graphs = _voronoi_graphs(centres, radius, rows, cols)
    path = _centerline_path(graphs, centres, source, target)
    points, arclength = _resampled_centerline(
        centres[path], n_points, spacing, smoothing
    )
    diameters = 2.0 * surface.query(points)[0]
    if source is None:
        k = max(1, n_points // 5)
        if diameters[-k:].mean() > diameters[:k].mean():  # the wider end first
            diameters, points = diameters[::-1].copy(), points[::-1].copy()
    if return_centerline:
        return diameters, points, arclength
    return diameters


def _check_curve_parameters(n_points, spacing, smoothing, max_edge):
    """Refuse the arguments of :func:`maximum_diameter_curve` that it cannot use."""
    if (
        not isinstance(n_points, numbers.Integral)
        or isinstance(n_points, bool)
        or n_points < 2
    ):
        raise ValueError(f"n_points must be an integer >= 2; got {n_points!r}.")
    # the path is resampled on ~4 n_points steps (3 coordinates, smoothed copies)
    check_memory(
        8.0 * 48 * n_points,
        f"the centerline resampling for n_points={n_points}",
        "ask for fewer n_points (the dissertation uses 221)",
    )
    for name, value in (("spacing", spacing), ("smoothing", smoothing)):
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            raise TypeError(
                f"{name} must be a real number; got {type(value).__name__}."
            )
    if not (spacing > 0 and np.isfinite(spacing)):
        raise ValueError(f"spacing must be finite and > 0; got {spacing}.")
    if not (smoothing >= 0 and np.isfinite(smoothing)):
        raise ValueError(f"smoothing must be finite and >= 0; got {smoothing}.")
    if max_edge is not None:
        if isinstance(max_edge, bool) or not isinstance(max_edge, numbers.Real):
            raise TypeError(
                f"max_edge must be a real number or None; got {type(max_edge).__name__}."
            )
        if not (max_edge > 0 and np.isfinite(max_edge)):
            raise ValueError(f"max_edge must be finite and > 0; got {max_edge}.")


def _subdivided_mesh(vertices, faces, max_edge):
    """The mesh with no edge longer than ``max_edge`` (None: the median edge)."""
    edges = np.linalg.norm(
        vertices[faces] - vertices[np.roll(faces, 1, axis=1)], axis=2
    )
    if max_edge is None:
        max_edge = float(np.median(edges))
    if edges.max() > max_edge:
        from trimesh.remesh import subdivide_to_size

        # each face splits into about (longest edge / max_edge)^2 faces
        n_faces = float(np.sum(np.ceil(edges.max(axis=1) / max_edge) ** 2))
        check_memory(
            8.0 * 40 * n_faces,
            f"the subdivision to max_edge={max_edge} (about {n_faces:.3g} faces)",
            "pass a larger max_edge (it is in mesh units)",
        )

        vertices, faces = subdivide_to_size(vertices, faces, max_edge=max_edge)
    return vertices, faces


class _VoronoiGraphs(NamedTuple):
    """Adjacency of the interior Voronoi vertices, weighted two ways."""

    length: object  # CSR matrix: edge lengths |c_a - c_b|
    cost: object  # CSR matrix: |c_a - c_b| / R, R the mean inscribed radius
    main: np.ndarray  # bool mask of the largest connected component


def _voronoi_graphs(centres, radius, rows, cols):
    length = np.linalg.norm(centres[rows] - centres[cols], axis=1)
    n = len(centres)
    length_graph = coo_matrix((length, (rows, cols)), shape=(n, n)).tocsr()
    cost = length * 2.0 / np.maximum(radius[rows] + radius[cols], 1e-12)
    cost_graph = coo_matrix((cost, (rows, cols)), shape=(n, n)).tocsr()
    _, labels = connected_components(length_graph, directed=False)
    main = labels == np.bincount(labels).argmax()
    return _VoronoiGraphs(length_graph, cost_graph, main)


def _nearest_vertex(point, name, centres, main):
    """Index of the Voronoi vertex of the main component nearest ``point``."""
    point = np.asarray(point, dtype=np.float64)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(
            f"{name} must be a finite point of shape (3,); got {point.shape}."
        )
    candidates = np.flatnonzero(main)
    return candidates[np.argmin(np.linalg.norm(centres[candidates] - point, axis=1))]


def _centerline_path(graphs, centres, source, target):
    """Voronoi vertices of the minimal-cost path from ``source`` to ``target``.

    Without end points, the path joins the two farthest-apart vertices of the
    main component (a double sweep of the length graph).
    """
    if (source is None) != (target is None):
        raise ValueError("give both source and target, or neither.")
    if source is None:
        start = np.flatnonzero(graphs.main)[0]
        d = dijkstra(graphs.length, indices=start)
        end_a = int(np.argmax(np.where(np.isfinite(d), d, -1.0)))
        d = dijkstra(graphs.length, indices=end_a)
        end_b = int(np.argmax(np.where(np.isfinite(d), d, -1.0)))
        path = _path(graphs.cost, end_a, end_b)
    else:
        path = _path(
            graphs.cost,
            _nearest_vertex(source, "source", centres, graphs.main),
            _nearest_vertex(target, "target", centres, graphs.main),
        )
    if len(path) < 2:
        raise ValueError("source and target fall on the same Voronoi vertex.")
    return path


def _resampled_centerline(P, n_points, spacing, smoothing):
    """Smooth the path ``P`` and resample it at ``n_points`` equal arclength steps.

    Returns the samples, of shape ``(n_points, 3)``, and their arclength.
    """
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    if not s[-1] > 0:
        raise ValueError("the centerline has zero length: source and target coincide.")
    if smoothing > 0.25 * s[-1]:
        warnings.warn(
            f"smoothing={smoothing} is more than a quarter of the centerline length "
            f"{s[-1]:.3g}: it is in mesh units (the defaults spacing=0.3, "
            "smoothing=1.0 assume millimetres); scale them to the mesh's unit.",
            UserWarning,
            stacklevel=3,
        )
    step = min(spacing, s[-1] / (4 * n_points))
    u = np.linspace(0.0, s[-1], max(int(np.ceil(s[-1] / step)) + 1, 2))
    Q = np.column_stack([np.interp(u, s, P[:, k]) for k in range(3)])
    if smoothing > 0:
        # a Gaussian wider than many path lengths has flattened the path
        # already: its width is capped there, which bounds the filter's kernel
        sigma = min(smoothing / (u[1] - u[0]), _MAX_SMOOTHING_LENGTHS * len(u))
        Q = gaussian_filter1d(Q, sigma, axis=0, mode="nearest")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(Q, axis=0), axis=1))])
    arclength = np.linspace(0.0, s[-1], n_points)
    points = np.column_stack([np.interp(arclength, s, Q[:, k]) for k in range(3)])
    return points, arclength
