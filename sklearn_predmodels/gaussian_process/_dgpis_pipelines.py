"""The two field pipelines of :class:`DGPISRegressor` (dissertation chapter 4).

``fit`` picks one pipeline from ``field`` (:func:`field_pipeline`) and every
field-specific step of the estimator goes through it, so the estimator's
methods carry no branches on the kind of field:

* :class:`_SignedField` (``field="signed"``, the default): on-surface zeros
  plus off-surface pseudo-observations along the normals ([1]_ eq. (4.7)),
  prior mean 0, one GP field per scan whose continuous mean refines the grid
  field, and surfaces on the sub-voxel zero level set;
* :class:`_UnsignedField` (``field="unsigned"``; with ``growth="em"`` and
  ``forecast_origin="smoothed"`` the pipeline of [1]_ as written):
  zero-value observations only, prior mean 1, the joint spatio-temporal GP
  ([1]_ eqs. (4.5)-(4.6)) on the grid, and Appendix B's threshold extraction.

Both expose the same methods; each takes the fitted estimator as ``model``
and reads its fitted attributes, so the pipelines hold no state of their own
(a fitted model pickles them as they are).

References
----------
.. [1] "Predictive Models for Robotics and Biomedical Applications",
   doctoral dissertation.
"""

import numpy as np
from scipy.spatial import cKDTree

from ..utils._memory import check_memory
from ._dgpis_path import (
    fit_growth,
    fit_scan_fields,
    fit_surface_level,
    scan_observations,
)
from ._surface_extraction import (
    boundary_mask,
    candidate_thresholds,
    extract_level_set,
    matching_threshold,
    multilinear,
    postprocess_slices,
)

# the joint spatio-temporal GP is dense; the signed field uses it only for
# predict_gp_field (the "st_gp" baseline), so it conditions on at most this many
_MAX_JOINT_POINTS = 2000


class _FieldPipeline:
    """The fit steps both pipelines share, parametrised by ``signed``.

    Subclasses set ``signed``, ``prior_mean`` (the default of the
    ``prior_mean`` parameter) and ``default_bounds`` (the default
    hyperparameter bounds: ``sigma_f`` and ``sigma_eps`` in field units,
    ``sigma_t`` in median scan gaps, length scales in fractions of the padded
    extent), and implement the output steps.
    """

    signed: bool
    prior_mean: float
    default_bounds: dict

    def __eq__(self, other):
        return type(self) is type(other)

    def __hash__(self):
        return hash(type(self))

    def __repr__(self):
        return f"{type(self).__name__}()"

    # -- fit ---------------------------------------------------------- #

    def observations(self, scans, box, *, offset, max_points, rng):
        """The GP observations of the scans (:func:`scan_observations`)."""
        return scan_observations(
            scans,
            box,
            signed=self.signed,
            offset=offset,
            max_points=max_points,
            rng=rng,
        )

    def scan_fields(self, obs, theta, n_scans, *, joint, prior_mean, n_jobs):
        """Each scan's field (:func:`fit_scan_fields`)."""
        return fit_scan_fields(
            obs,
            theta,
            n_scans,
            signed=self.signed,
            joint=joint,
            prior_mean=prior_mean,
            n_jobs=n_jobs,
        )

    def growth(self, fields, grid, scan_times, taus, **kwargs):
        """The growth model on the grid (:func:`fit_growth`)."""
        return fit_growth(fields, grid, scan_times, taus, signed=self.signed, **kwargs)

    def fit_level(self, scans, field_last, grid, **kwargs):
        """``threshold_``: the surface level of the fit (:func:`fit_surface_level`)."""
        return fit_surface_level(scans, field_last, grid, signed=self.signed, **kwargs)


class _SignedField(_FieldPipeline):
    """``field="signed"``: pseudo-observations, per-scan GPs, sub-voxel level set.

    The field observes 0 on the surface and ``+-offset`` along the outward
    normals ([1]_ eq. (4.7)), so it is negative inside and positive outside;
    each scan's field is the GP posterior given that scan alone, and the
    outputs add its continuous mean to the growth model's grid correction.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """

    signed = True
    prior_mean = 0.0
    # wide: the optimum is interior on the simulated cohort
    default_bounds = {
        "signal_std_bounds": (1e-2, 1e3),
        "time_scale_bounds": (1e-2, 1e3),
        "length_scale_bounds": (1e-3, 2.0),
        "noise_std_bounds": (1e-4, 1e2),
    }

    def joint_points(self, max_points):
        """Cap on the joint GP's observations (it serves ``predict_gp_field`` only)."""
        return min(max_points, _MAX_JOINT_POINTS)

    def check_chunk_memory(self, model, n_sites, p):
        """No grid posterior of the joint GP at fit: nothing to check."""

    # -- outputs -------------------------------------------------------- #

    def predict_mean(self, model, mean, u, t):
        """The continuous GP mean of the nearest scan plus the grid correction
        of the growth model (sub-voxel detail of that scan)."""
        ref = model._ref_scan(t)
        for k in np.unique(ref):
            rows = ref == k
            base = model._scan_gp[k].mean(u[rows])
            grid_base = multilinear(model.scan_fields_[k], u[rows])
            mean[rows] += base - grid_base
        return mean

    def surface_level(self, model, field):
        """``threshold_`` (0): the zero level set."""
        return model.threshold_

    def point_cloud(
        self, model, field, t, *, n_points, threshold, postprocess, clip, base
    ):
        """Points on the sub-voxel level set, clamped axially with ``clip``."""
        n_points = model._check_n_points(n_points)
        level = 0.0 if threshold is None else threshold
        pts = self.level_set(model, field, t, n_points, level, base=base)[0]
        return self.clip_axial(model, pts, t) if clip else pts

    def check_refine(self, model, refine):
        """Refuse a ``refine`` whose fine grid is above the memory budget."""
        if refine > 1:
            n_fine = float(np.prod([refine * (n - 1) + 1.0 for n in model._grid.shape]))
            check_memory(
                8.0 * 8.0 * n_fine,
                f"the field on a grid refine={refine} times finer ({n_fine:.3g} sites)",
                "lower refine",
            )

    def mesh_field(self, model, mean, t, refine, spacing):
        """The field to march on and its spacing: the continuous field on a
        grid ``refine`` times finer when ``refine > 1``."""
        if refine > 1:
            return self.fine_field(model, mean, t, int(refine)), spacing / refine
        return mean, spacing

    def sample_surfaces(self, model, t, fields, n_points, postprocess):
        """The mean surface moved along the gradient by each draw's deviation
        (one Newton step from the mean surface)."""
        mean = model._field_moments(t)[0]
        pts, grad = self.level_set(model, mean, t, model._check_n_points(n_points), 0.0)
        u = (pts - model._box.lo) / model._box.extent
        g2 = np.maximum(np.sum(grad**2, axis=1), 1e-300)
        out = []
        for f in fields:
            delta = multilinear(f - mean, u)
            out.append(pts - (delta / g2)[:, None] * grad)
        return out

    # -- helpers -------------------------------------------------------- #

    def level_set(self, model, grid_field, t, n_points, level, *, base=True):
        """Sub-voxel zero level set of ``grid_field - level``.

        With ``base`` the field is the continuous GP mean of the scan nearest
        to ``t`` plus the multilinear grid correction ``grid_field - y_k``;
        otherwise ``grid_field`` interpolated alone. Only points within reach
        of that scan's points are kept (``4 * offset_`` plus the largest
        displacement ``|A| * |t - t_k|``): far from the data the field relaxes
        to its prior and its sign carries no information.
        """
        scan_times = model.scan_times_
        k = int(model._ref_scan(t)[0]) if t is not None else len(scan_times) - 1
        t_ref = scan_times[k] if t is None else t
        corr = grid_field - (model.scan_fields_[k] if base else 0.0)
        scan_gp = model._scan_gp[k]
        box = model._box

        def value_fn(u):
            c, gc = multilinear(corr, u, return_grad=True)
            if not base:
                return c - level, gc
            m, g = scan_gp.mean(u, return_grad=True)
            return m + c - level, g + gc

        tree = cKDTree(model._surfaces.points[k])
        # the largest field speed near the wall (within 2 offsets of the scan)
        near = tree.query(model._sites(), k=1)[0] <= 2.0 * model.offset_
        rate = np.abs(model.growth_rate_.ravel())
        speed = float(np.percentile(rate[near] if near.any() else rate, 99.0))
        reach = 1.5 * model.offset_ + speed * abs(t_ref - scan_times[k])
        normals = model._surfaces.normals[k]

        def valid(pts, grad):
            # near the scan, and the field rising outwards (not a spurious
            # crossing where the field rings back beyond the data)
            dist, j = tree.query(pts + box.lo, k=1)
            ok = dist <= reach
            if normals is not None:
                ok &= np.einsum("ij,ij->i", grad, normals[j]) > 0
            return ok

        pts, grad = extract_level_set(
            grid_field - level,
            value_fn,
            n_points,
            scale=box.extent,
            valid=valid,
            rng=np.random.default_rng(model._seed),
        )
        return pts + box.lo, grad

    def clip_axial(self, model, points, t):
        """Clamp points to the axial extent of the scan nearest to ``t``.

        Along the long axis (``slice_axis``, or the axis of largest extent) a
        scan covers ``[min, max]`` of its points: a vessel segment's ends are
        where the field of view cuts it, and beyond them the level set is the
        field relaxing to its prior (a dome over each cap). Points beyond are
        moved onto the end planes.
        """
        if len(points) == 0 or points.shape[1] < 2:
            return points
        slice_axis = model._options["slice_axis"]
        axis = int(np.argmax(model._box.extent)) if slice_axis is None else slice_axis
        if axis >= points.shape[1]:
            raise ValueError(f"slice_axis must be < {points.shape[1]}; got {axis}.")
        k = len(model.scan_times_) - 1 if t is None else int(model._ref_scan(t)[0])
        s = model._surfaces.points[k][:, axis]
        out = points.copy()
        out[:, axis] = np.clip(out[:, axis], s.min(), s.max())
        return out

    def fine_field(self, model, grid_field, t, refine):
        """The continuous field of ``predict`` on a grid ``refine`` times finer."""
        grid = model._grid
        k = int(model._ref_scan(t)[0])
        axes = [np.linspace(0.0, 1.0, refine * (n - 1) + 1) for n in grid.shape]
        shape = tuple(len(a) for a in axes)
        base = model._scan_gp[k].grid_mean(axes).reshape(shape)
        corr = grid_field - model.scan_fields_[k]
        # multilinear interpolation of the coarse correction: one linear
        # interpolation matrix (fine x coarse sites) per axis
        for r, ax in enumerate(axes):
            w = np.column_stack(
                [np.interp(ax, grid.axes_unit[r], e) for e in np.eye(grid.shape[r])]
            )
            corr = np.moveaxis(np.tensordot(w, corr, axes=([1], [r])), 0, r)
        return base + corr


class _UnsignedField(_FieldPipeline):
    """``field="unsigned"``: the zero-value observations of [1]_ and Appendix B.

    Every row is observed as given (surface points with value 0), the prior
    mean is 1, the grid fields are the joint spatio-temporal GP's posterior
    ([1]_ eqs. (4.5)-(4.6)), and a surface is the boundary of
    ``{f <= lambda}`` with Appendix B's threshold ``lambda`` and per-slice
    post-processing.

    References
    ----------
    .. [1] "Predictive Models for Robotics and Biomedical Applications",
       doctoral dissertation.
    """

    signed = False
    prior_mean = 1.0
    # narrow: with zero-value observations and free bounds the signal variance
    # and the length scales run away
    default_bounds = {
        "signal_std_bounds": (0.1, 3.0),
        "time_scale_bounds": (0.05, 0.5),
        "length_scale_bounds": (0.01, 0.1),
        "noise_std_bounds": (1e-3, 0.3),
    }

    def joint_points(self, max_points):
        """The joint GP's observations: ``max_points`` (it makes the grid fields)."""
        return max_points

    def check_chunk_memory(self, model, n_sites, p):
        """Refuse a ``chunk_size`` whose GP posterior chunks are above the budget."""
        chunk = min(model.chunk_size, n_sites)
        check_memory(
            8.0 * 4.0 * chunk * p,
            f"the GP posterior in chunks of chunk_size={model.chunk_size} sites "
            f"against {p} observations",
            "lower chunk_size",
        )

    # -- outputs -------------------------------------------------------- #

    def predict_mean(self, model, mean, u, t):
        """The grid field interpolated multilinearly, as it is."""
        return mean

    def surface_level(self, model, field):
        """The ``test_threshold`` rule applied to ``field``."""
        return self.test_threshold(model, field.ravel())

    def point_cloud(
        self, model, field, t, *, n_points, threshold, postprocess, clip, base
    ):
        """Appendix B's boundary sites (``n_points`` and ``clip`` do not apply)."""
        return self.extract(model, field.ravel(), threshold, postprocess)

    def check_refine(self, model, refine):
        """``refine`` is ignored: nothing to check."""

    def mesh_field(self, model, mean, t, refine, spacing):
        """The grid field itself (``refine`` is ignored)."""
        return mean, spacing

    def sample_surfaces(self, model, t, fields, n_points, postprocess):
        """Appendix B's extraction of each draw."""
        return [self.extract(model, f.ravel(), None, postprocess) for f in fields]

    # -- helpers -------------------------------------------------------- #

    def test_threshold(self, model, field_flat):
        """``threshold_``, or the Jaccard match of [1]_ Appendix B."""
        if model._options["test_threshold"] == "train":
            return model.threshold_
        cands = candidate_thresholds(
            field_flat, model._prior, model._options["n_thresholds"]
        )
        lam, _ = matching_threshold(
            model._state.means[-1], model.threshold_, field_flat, cands
        )
        return lam

    def extract(self, model, field_flat, threshold, postprocess):
        """Boundary sites of ``{f <= lambda}``, post-processed per slice in 3-D."""
        lam = self.test_threshold(model, field_flat) if threshold is None else threshold
        sel = boundary_mask(field_flat <= lam, model._grid.shape)
        pts = model._sites()[sel]
        if postprocess and pts.shape[1] == 3 and len(pts):
            slice_axis = model._options["slice_axis"]
            axis = (
                int(np.argmax(model._box.extent)) if slice_axis is None else slice_axis
            )
            if axis > 2:
                raise ValueError(f"slice_axis must be 0, 1 or 2; got {axis}.")
            pts = postprocess_slices(pts, axis, model._spacing(), model._seed)
        return pts


_PIPELINES = {"signed": _SignedField, "unsigned": _UnsignedField}


def field_pipeline(field):
    """The pipeline of the ``field`` parameter: ``"signed"`` or ``"unsigned"``."""
    return _PIPELINES[field]()
