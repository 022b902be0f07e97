"""DGPISRegressor (dissertation chapter 4) on a sphere growing at a known rate."""

import pickle

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from sklearn_predmodels.gaussian_process import DGPISRegressor

RATE = 0.1  # radius = 1 + RATE * t


@pytest.fixture(autouse=True, scope="module")
def _one_blas_thread():
    # small dense factorisations: two BLAS threads on a shared 2-core machine
    # oversubscribe it
    with threadpool_limits(limits=1, user_api="blas"):
        yield


TIMES = (0.0, 1.0, 2.0, 3.0)


def _sphere_scans(n=500, seed=0, times=TIMES):
    rng = np.random.default_rng(seed)
    rows = []
    for t in times:
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        rows.append(np.column_stack([(1.0 + RATE * t) * u, np.full(n, t)]))
    return np.vstack(rows)


@pytest.fixture(scope="module")
def sphere_model():
    X = _sphere_scans(n=300)
    model = DGPISRegressor(
        grid_shape=16, max_iter=20, max_points=200, subsample=300, random_state=0
    )
    return X, model.fit(X)


def test_growing_sphere_radius_and_growth_rate(sphere_model):
    X, model = sphere_model
    # the signed field: 0 on the sphere, negative inside, positive outside (4.7)
    t = np.full(3, 3.0)
    inside_out = model.predict(np.c_[[[0.0, 0.0, 0.0], [1.3, 0, 0], [1.8, 0, 0]], t])
    assert inside_out[0] < 0 and abs(inside_out[1]) < 0.02 and inside_out[2] > 0
    # predicted radius one and two time units ahead (true 1.4 and 1.5)
    for t in (4.0, 5.0):
        radius = np.linalg.norm(model.predict_point_cloud(t), axis=1)
        assert abs(np.median(radius) - (1.0 + RATE * t)) < 0.05, (t, np.median(radius))
    # A(x) ~ -|grad f| * dR/dt: the surface speed from (4.11) recovers the rate
    v = model.surface_velocity(3.0).reshape(-1, 3)
    sites = model._sites()
    r = np.linalg.norm(sites, axis=1)
    band = (r > 1.2) & (r < 1.5)
    radial = np.sum(v * sites / r[:, None], axis=1)[band]
    assert 0.07 < np.median(radial) < 0.14, np.median(radial)
    # A is negative just outside the surface (the field falls as it approaches)
    assert np.median(model.growth_rate_.ravel()[band]) < 0


def test_em_log_likelihood_never_decreases(sphere_model):
    _, model = sphere_model
    ll = np.asarray(model.em_log_likelihood_)
    assert len(ll) == model.n_iter_ + 1
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[:-1]))


def test_predictive_variance_grows_with_horizon(sphere_model):
    _, model = sphere_model
    last = model.scan_times_[-1]
    variances = [
        model.predict_field(last + h, return_std=True)[1] ** 2
        for h in (0.0, 1.0, 2.0, 4.0)
    ]
    for a, b in zip(variances, variances[1:]):
        assert np.all(b >= a) and np.mean(b) > np.mean(a)
    # (4.10): Cov grows by Sigma_w * Delta^2
    # plus the posterior variance of the shrunk growth rate
    np.testing.assert_allclose(
        variances[2] - variances[0],
        4.0 * (model.process_var_ + model.growth_rate_var_),
        rtol=1e-10,
    )
    # the GP alone is bounded by its prior variance (the dissertation's argument)
    _, gp_std = model.predict_gp_field(last + 50.0, return_std=True)
    assert np.all(gp_std**2 <= model.hyperparameters_[0] ** 2 + 1e-12)
    assert np.mean(variances[-1]) > 0


def test_predict_interpolates_the_grid_and_std(sphere_model):
    _, model = sphere_model
    mean, std = model.predict_field(4.5, return_std=True)
    g = model.grid_
    idx = [(3, 4, 5), (10, 10, 10), (0, 15, 7)]
    Xq = np.array([[g[0][i], g[1][j], g[2][k], 4.5] for i, j, k in idx])
    mu, sd = model.predict(Xq, return_std=True)
    np.testing.assert_allclose(mu, [mean[i] for i in idx], atol=1e-12)
    np.testing.assert_allclose(sd, [std[i] for i in idx], atol=1e-12)
    # at a scan time the field is the smoothed state; between scans it is in between
    m1 = model.predict_field(1.0)
    m2 = model.predict_field(2.0)
    m15, s15 = model.predict_field(1.5, return_std=True)
    np.testing.assert_allclose(m15, 0.5 * (m1 + m2), atol=1e-12)
    assert np.all(s15 >= 0)


def test_mesh_is_in_data_units(sphere_model):
    pytest.importorskip("skimage")
    _, model = sphere_model
    mesh = model.predict_mesh(3.0)
    radius = np.linalg.norm(mesh.vertices, axis=1)
    assert abs(np.median(radius) - 1.3) < 0.06
    assert mesh.is_watertight


def test_mesh_of_a_given_field_and_the_gp_field(sphere_model):
    pytest.importorskip("skimage")
    _, model = sphere_model
    given = model.predict_mesh(field=model.predict_field(3.0))
    np.testing.assert_array_equal(given.vertices, model.predict_mesh(3.0).vertices)
    with pytest.raises(ValueError, match="refine"):
        model.predict_mesh(field=model.predict_field(3.0), refine=2)
    with pytest.raises(TypeError, match="time t or a field"):
        model.predict_mesh()
    # the GP's mean alone equals the mean of (mean, std)
    mean, std = model.predict_gp_field(3.0, return_std=True)
    np.testing.assert_allclose(model.predict_gp_field(3.0), mean, atol=1e-10)
    assert std.shape == mean.shape and np.all(std >= 0)


def test_refined_mesh_follows_the_continuous_field(sphere_model):
    pytest.importorskip("skimage")
    _, model = sphere_model
    coarse = model.predict_mesh(3.0, largest_component=True)
    fine = model.predict_mesh(3.0, refine=2, largest_component=True)
    assert len(fine.vertices) > 3 * len(coarse.vertices)
    # the vertices lie on the zero level set of the field of ``predict``
    t = np.full(len(fine.vertices), 3.0)
    values = model.predict(np.column_stack([fine.vertices, t]))
    # the field is +-offset_ at offset_ from the wall: |f| is the distance there
    assert np.median(np.abs(values)) < 0.05 * model.offset_
    assert abs(np.median(np.linalg.norm(fine.vertices, axis=1)) - 1.3) < 0.05
    with pytest.raises(ValueError, match="refine"):
        model.predict_mesh(3.0, refine=0)


def test_surface_points_stay_within_the_scans_axial_extent(sphere_model):
    X, model = sphere_model
    axis = int(np.argmax([g[-1] - g[0] for g in model.grid_]))
    last = X[X[:, 3] == 3.0, axis]
    clipped = model.predict_point_cloud(5.0)  # the sphere has grown past the scan
    free = model.predict_point_cloud(5.0, clip=False)
    assert clipped[:, axis].min() >= last.min() - 1e-12
    assert clipped[:, axis].max() <= last.max() + 1e-12
    assert free[:, axis].max() > last.max()
    np.testing.assert_array_equal(np.delete(clipped, axis, 1), np.delete(free, axis, 1))


def test_sampled_fields_match_the_predictive_moments(sphere_model):
    _, model = sphere_model
    fields = model.sample_fields(5.0, 200, random_state=0)
    mean, std = model.predict_field(5.0, return_std=True)
    assert fields.shape == (200,) + mean.shape
    z = (fields.mean(0) - mean) / (std / np.sqrt(200))
    assert np.abs(z).mean() < 1.2
    np.testing.assert_array_equal(fields, model.sample_fields(5.0, 200, random_state=0))
    surfaces = model.sample_surfaces(5.0, 3, random_state=0)
    assert len(surfaces) == 3 and all(s.shape[1] == 3 for s in surfaces)


def test_pickle_and_reproducibility(sphere_model):
    X, model = sphere_model
    restored = pickle.loads(pickle.dumps(model))
    Xq = X[::97].copy()
    Xq[:, 3] += 1.5
    np.testing.assert_array_equal(restored.predict(Xq), model.predict(Xq))
    small = X[::4]
    fast = dict(max_iter=3, max_points=60, subsample=100)
    a = DGPISRegressor(grid_shape=8, random_state=1, **fast).fit(small)
    b = DGPISRegressor(grid_shape=8, random_state=1, **fast).fit(small)
    np.testing.assert_array_equal(a.growth_rate_, b.growth_rate_)
    X_copy = small.copy()
    DGPISRegressor(grid_shape=6, **fast).fit(small)
    np.testing.assert_array_equal(small, X_copy)


def test_block_covariance_recovers_growth():
    X = _sphere_scans(n=150, seed=1)
    model = DGPISRegressor(
        grid_shape=12,
        covariance="block",
        block_size=4,
        max_iter=10,
        max_points=150,
        subsample=200,
        random_state=0,
    ).fit(X)
    ll = np.asarray(model.em_log_likelihood_)
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[:-1]))
    radius = np.linalg.norm(model.predict_point_cloud(4.0), axis=1)
    assert abs(np.median(radius) - 1.4) < 0.1
    fields = model.sample_fields(4.0, 5, random_state=0)
    assert np.all(np.isfinite(fields))
    # blocks are independent: n_jobs over blocks gives the same EM
    threaded = DGPISRegressor(**{**model.get_params(), "n_jobs": 2}).fit(X)
    np.testing.assert_allclose(threaded.growth_rate_, model.growth_rate_, atol=1e-12)
    np.testing.assert_allclose(threaded.em_log_likelihood_, model.em_log_likelihood_)


def test_off_surface_values_shift_the_field():
    """y may give off-surface field values (the default is 0 on the surface)."""
    X = _sphere_scans(n=150, seed=2)
    fast = dict(grid_shape=8, max_iter=2, subsample=200, max_points=150, random_state=0)
    on_surface = DGPISRegressor(**fast).fit(X)
    explicit_zeros = DGPISRegressor(**fast).fit(X, np.zeros(len(X)))
    np.testing.assert_allclose(explicit_zeros.growth_rate_, on_surface.growth_rate_)
    # points inside the sphere labelled -1: the field there is pulled below 0
    inner = X.copy()
    inner[:, :3] *= 0.5
    both = DGPISRegressor(**fast).fit(
        np.vstack([X, inner]), np.r_[np.zeros(len(X)), -np.ones(len(inner))]
    )
    t_last = X[:, 3].max()
    centre = both.predict(np.array([[0.0, 0.0, 0.0, t_last]]))
    assert centre[0] < on_surface.predict(np.array([[0.0, 0.0, 0.0, t_last]]))[0]
    with pytest.raises(ValueError):
        DGPISRegressor(**fast).fit(X, np.zeros(len(X) - 1))


def test_last_k_scans_and_time_bins():
    X = _sphere_scans(n=100, times=(0.0, 1.0, 2.0, 3.0, 4.0))
    fast = dict(max_iter=2, max_points=60, subsample=100)
    model = DGPISRegressor(grid_shape=6, last_k_scans=3, **fast).fit(X)
    np.testing.assert_array_equal(model.scan_times_, [2.0, 3.0, 4.0])
    Xc = X.copy()
    Xc[:, 3] += np.random.default_rng(0).uniform(0, 0.1, len(X))
    binned = DGPISRegressor(grid_shape=6, n_time_bins=5, **fast).fit(Xc)
    assert len(binned.scan_times_) == 5


def test_bad_input():
    with pytest.raises(ValueError, match="1 feature"):
        DGPISRegressor().fit(np.zeros((10, 1)))
    with pytest.raises(ValueError, match="grid has"):
        DGPISRegressor(grid_shape=200).fit(
            np.random.default_rng(0).normal(size=(20, 4))
        )
    with pytest.raises(ValueError, match="length_scale_bounds"):
        DGPISRegressor(length_scale_bounds=(1.0, 0.1)).fit(_sphere_scans(n=20))
    with pytest.raises(ValueError, match="grid_shape"):
        DGPISRegressor(grid_shape=(4, 4)).fit(_sphere_scans(n=20))
    model2d = DGPISRegressor(grid_shape=6, max_iter=2).fit(
        _sphere_scans(n=30)[:, [0, 1, 3]]
    )
    with pytest.raises(ValueError, match="3 spatial axes"):
        model2d.predict_mesh(1.0)
    with pytest.raises(TypeError, match="finite real"):
        model2d.predict_field("soon")


def test_bad_starting_hyperparameters_name_the_key():
    X = _sphere_scans(n=20)
    fast = dict(grid_shape=4, max_iter=1, optimizer=None)
    with pytest.raises(ValueError, match="one value per spatial axis"):
        DGPISRegressor(**fast, hyperparameters={"length_scales": [0.3, 0.3]}).fit(X)
    with pytest.raises(ValueError, match=r"'noise_std'\] must be positive"):
        DGPISRegressor(**fast, hyperparameters={"noise_std": -1.0}).fit(X)
    with pytest.raises(ValueError, match=r"'signal_std'\] must be positive"):
        DGPISRegressor(**fast, hyperparameters={"signal_std": "big"}).fit(X)
    with pytest.raises(ValueError, match=r"'time_scale'\] must be a float"):
        DGPISRegressor(**fast, hyperparameters={"time_scale": [0.1, 0.2]}).fit(X)
    given = {"signal_std": 0.5, "time_scale": 0.2, "length_scales": 0.3}
    model = DGPISRegressor(**fast, hyperparameters=given).fit(X)
    # (sigma_f, sigma_t, sigma_1..3, sigma_eps), the dissertation's order
    assert model.hyperparameters_.shape == (6,)
    np.testing.assert_allclose(model.hyperparameters_[0], 0.5)
    np.testing.assert_allclose(model.hyperparameters_[1], 0.2)
    np.testing.assert_allclose(model.hyperparameters_[2:5], [0.3] * 3)


def test_single_scan_and_row_order():
    X = _sphere_scans(n=40, times=(0.0, 1.0))
    fast = dict(grid_shape=5, max_iter=2, subsample=1000, max_points=100)
    model = DGPISRegressor(**fast, random_state=0).fit(X)
    # unsorted rows: with every row used (no subsampling) the fit is the same
    perm = np.random.default_rng(1).permutation(len(X))
    shuffled = DGPISRegressor(**fast, random_state=0).fit(X[perm])
    np.testing.assert_allclose(shuffled.predict(X), model.predict(X), atol=1e-10)
    # one scan: no growth, and the variance grows with the horizon (4.10)
    single = DGPISRegressor(**fast, random_state=0).fit(X[X[:, 3] == 0.0])
    np.testing.assert_array_equal(single.scan_times_, [0.0])
    assert np.all(single.growth_rate_ == 0.0)
    std1 = single.predict_field(1.0, return_std=True)[1]
    std2 = single.predict_field(2.0, return_std=True)[1]
    assert np.all(std2 > std1)


def test_grid_shape_as_a_list_per_axis():
    """grid_shape per axis as a tuple or a list (e.g. read from a config file)."""
    rng = np.random.default_rng(0)
    t = np.repeat([0.0, 1.0, 2.0], 60)
    u = rng.normal(size=(180, 2))
    X = np.c_[u / np.linalg.norm(u, axis=1, keepdims=True) * (1 + 0.1 * t[:, None]), t]
    fast = dict(max_iter=3, subsample=60, max_points=120, random_state=0)
    as_list = DGPISRegressor(grid_shape=[9, 7], **fast).fit(X)
    as_tuple = DGPISRegressor(grid_shape=(9, 7), **fast).fit(X)
    assert as_list.growth_rate_.shape == (9, 7)
    np.testing.assert_array_equal(as_list.growth_rate_, as_tuple.growth_rate_)
    with pytest.raises(ValueError, match="tuple of 2 such ints"):
        DGPISRegressor(grid_shape=[9, 7, 5], **fast).fit(X)


@pytest.fixture(scope="module")
def unsigned_model():
    """The dissertation's pipeline: zero-value observations, prior mean 1, EM's A."""
    X = _sphere_scans(n=300)
    model = DGPISRegressor(
        field="unsigned",
        growth="em",
        forecast_origin="smoothed",
        grid_shape=16,
        max_iter=20,
        max_points=600,
        subsample=300,
        length_scale_bounds=(0.02, 0.25),
        random_state=0,
    )
    return X, model.fit(X)


def test_unsigned_field_surface_is_a_threshold_not_a_zero_crossing(unsigned_model):
    """The dissertation's field (zero-value observations, prior mean 1): its surface is the
    Appendix-B threshold lambda > 0 found by search, not the zero level of (4.7)."""
    _, model = unsigned_model
    assert model.threshold_ > 0.01
    radius = np.linalg.norm(model.predict_point_cloud(3.0), axis=1)
    assert abs(np.median(radius) - 1.3) < 0.1


def test_jaccard_test_threshold_matches_the_training_site_pattern(unsigned_model):
    """Appendix B's Jaccard rule: the threshold whose site pattern best matches the
    last scan's, so the extracted surface stays near that scan (documented Notes).
    The rule is fixed at fit: a model fitted with it (set_params after fit
    changes nothing until the next fit)."""
    from sklearn.base import clone

    X, model = unsigned_model
    jaccard = clone(model).set_params(test_threshold="jaccard").fit(X)
    # at the last scan time both rules give the same cloud
    np.testing.assert_allclose(
        jaccard.predict_point_cloud(3.0), model.predict_point_cloud(3.0)
    )
    for t in (4.0, 5.0):
        radius = np.median(np.linalg.norm(jaccard.predict_point_cloud(t), axis=1))
        assert abs(radius - (1.0 + RATE * 3.0)) < 0.05  # the last scan's sphere
        grown = np.median(np.linalg.norm(model.predict_point_cloud(t), axis=1))
        assert grown > radius + 0.05  # the training threshold follows the growth


def test_pipeline_is_chosen_at_fit_and_survives_old_pickles(
    sphere_model, unsigned_model
):
    """``fit`` picks the field's pipeline once; ``set_params(field=...)`` after fit
    changes nothing, and a pickle from before the pipelines (a ``_signed`` flag)
    loads with the pipeline it was fitted with."""
    from sklearn_predmodels.gaussian_process._dgpis_pipelines import (
        _SignedField,
        _UnsignedField,
    )

    _, signed = sphere_model
    _, unsigned = unsigned_model
    assert isinstance(signed._pipeline, _SignedField)
    assert isinstance(unsigned._pipeline, _UnsignedField)
    expected = unsigned.predict_point_cloud(3.0)

    class Old:  # the state an earlier release pickled, then set_params(field=...)
        def __reduce__(self):
            state = dict(unsigned.__getstate__())
            del state["_pipeline"]
            state.update(_signed=False, field="signed")
            return (DGPISRegressor.__new__, (DGPISRegressor,), state)

    loaded = pickle.loads(pickle.dumps(Old()))
    assert isinstance(loaded._pipeline, _UnsignedField)
    np.testing.assert_array_equal(loaded.predict_point_cloud(3.0), expected)


@pytest.mark.parametrize(
    "params, error, match",
    [
        ({"prior_mean": float("nan")}, ValueError, "prior_mean"),
        ({"subsample": True}, TypeError, "subsample"),
        ({"max_points": True}, TypeError, "max_points"),
    ],
)
def test_scalar_parameters_are_named_in_errors(params, error, match):
    from sklearn_predmodels.datasets import make_aaa_scans

    X = make_aaa_scans([0.0, 1.0], n_points=60, random_state=0).points
    with pytest.raises(error, match=match):
        DGPISRegressor(grid_shape=6, optimizer=None, **params).fit(X)
