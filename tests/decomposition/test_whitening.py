"""WhiteningSVD (dissertation eq. (2.1)) against its definition and sklearn's PCA."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.decomposition import PCA
from sklearn.utils.estimator_checks import check_estimator

from sklearn_predmodels import WhiteningSVD
from sklearn_predmodels.decomposition._whitening import whitening_basis


@pytest.fixture
def correlated():
    rng = np.random.default_rng(0)
    mixing = rng.normal(size=(6, 6))
    return rng.normal(size=(200, 6)) @ mixing + rng.normal(size=6)


def test_whitened_learning_set_has_identity_covariance(correlated):
    Z = WhiteningSVD().fit_transform(correlated)
    np.testing.assert_allclose(Z.mean(axis=0), 0, atol=1e-12)
    np.testing.assert_allclose(np.cov(Z, rowvar=False), np.eye(6), atol=1e-10)


def test_equals_eq_2_1_with_the_covariance_svd(correlated):
    """z = S^{-1/2} U^T (y - mu) with U S U^T = SVD of the sample covariance."""
    mu = correlated.mean(axis=0)
    sigma = (correlated - mu).T @ (correlated - mu) / (len(correlated) - 1)
    U, S, _ = np.linalg.svd(sigma)
    expected = (correlated - mu) @ U / np.sqrt(S)
    Z = WhiteningSVD().fit_transform(correlated)
    signs = np.sign(np.sum(Z * expected, axis=0))
    np.testing.assert_allclose(Z, expected * signs, atol=1e-9)


def test_equals_pca_whiten_up_to_sign(correlated):
    Z = WhiteningSVD().fit_transform(correlated)
    Z_pca = PCA(whiten=True).fit_transform(correlated)
    signs = np.sign(np.sum(Z * Z_pca, axis=0))
    np.testing.assert_allclose(Z, Z_pca * signs, atol=1e-10)
    np.testing.assert_allclose(
        WhiteningSVD().fit(correlated).explained_variance_,
        PCA().fit(correlated).explained_variance_,
        rtol=1e-12,
    )


def test_rank_deficient_more_features_than_samples():
    """n < m, the dissertation's normal case: rank n - 1, whitened exactly on that span."""
    rng = np.random.default_rng(1)
    Y = rng.normal(size=(100, 128))
    model = WhiteningSVD().fit(Y)
    assert model.rank_ == model.n_components_ == 99
    Z = model.transform(Y)
    assert np.all(np.isfinite(Z))
    np.testing.assert_allclose(np.cov(Z, rowvar=False), np.eye(99), atol=1e-9)
    np.testing.assert_allclose(model.inverse_transform(Z), Y, atol=1e-9)


def test_constant_and_duplicate_columns_are_null_directions():
    rng = np.random.default_rng(2)
    base = rng.normal(size=(50, 3))
    Y = np.column_stack([base, np.full(50, 7.0), base[:, 0]])  # constant + duplicate
    model = WhiteningSVD().fit(Y)
    assert model.rank_ == 3
    np.testing.assert_allclose(model.components_[:, 3], 0, atol=1e-12)
    # the two copies of column 0 share their weight equally
    np.testing.assert_allclose(model.components_[:, 0], model.components_[:, 4])
    Z = model.transform(Y)
    np.testing.assert_allclose(np.cov(Z, rowvar=False), np.eye(3), atol=1e-10)
    np.testing.assert_allclose(model.inverse_transform(Z), Y, atol=1e-10)


def test_all_constant_columns_raise():
    with pytest.raises(ValueError, match="constant"):
        WhiteningSVD().fit(np.ones((10, 3)))


def test_one_sample_raises():
    with pytest.raises(ValueError, match="at least 2 samples"):
        WhiteningSVD().fit(np.ones((1, 3)))


def test_n_components_int_float_and_too_many(correlated):
    assert WhiteningSVD(n_components=2).fit(correlated).n_components_ == 2
    model = WhiteningSVD(n_components=0.9).fit(correlated)
    ratio = np.cumsum(PCA().fit(correlated).explained_variance_ratio_)
    assert model.n_components_ == np.searchsorted(ratio, 0.9) + 1
    assert model.explained_variance_ratio_.sum() >= 0.9
    with pytest.raises(ValueError, match="exceeds the rank 2"):
        WhiteningSVD(n_components=3).fit(correlated[:, :2])


def test_float32_preserved_and_input_untouched(correlated):
    Y = correlated.astype(np.float32)
    before = Y.copy()
    Z = WhiteningSVD().fit_transform(Y)
    assert Z.dtype == np.float32
    np.testing.assert_array_equal(Y, before)
    np.testing.assert_allclose(np.cov(Z, rowvar=False), np.eye(6), atol=1e-3)


def test_inverse_transform_checks_width(correlated):
    model = WhiteningSVD(n_components=2).fit(correlated)
    with pytest.raises(ValueError, match="n_components_=2"):
        model.inverse_transform(np.zeros((3, 5)))


def test_sign_convention_is_deterministic(correlated):
    components = WhiteningSVD().fit(correlated).components_
    largest = components[np.arange(6), np.argmax(np.abs(components), axis=1)]
    assert np.all(largest > 0)
    _, again, _, _, _ = whitening_basis(correlated[::-1])
    np.testing.assert_allclose(again, components, atol=1e-10)


def test_feature_names_out(correlated):
    model = WhiteningSVD(n_components=3).fit(correlated)
    assert list(model.get_feature_names_out()) == [
        "whiteningsvd0",
        "whiteningsvd1",
        "whiteningsvd2",
    ]


def test_check_estimator_without_expected_failures():
    check_estimator(WhiteningSVD())


@settings(max_examples=40, deadline=None)
@given(
    n_samples=st.integers(3, 40),
    n_features=st.integers(1, 30),
    seed=st.integers(0, 2**16),
)
def test_property_whitened_training_data_is_white(n_samples, n_features, seed):
    """Any shape, full rank or not: the kept directions are white on the learning set."""
    rng = np.random.default_rng(seed)
    rank = min(n_samples - 1, n_features, int(rng.integers(1, n_features + 1)))
    Y = rng.normal(size=(n_samples, rank)) @ rng.normal(size=(rank, n_features))
    model = WhiteningSVD().fit(Y)
    assert model.rank_ <= rank
    Z = model.transform(Y)
    np.testing.assert_allclose(model.fit_transform(Y), Z, atol=1e-8)
    np.testing.assert_allclose(
        np.cov(Z, rowvar=False).reshape(model.rank_, model.rank_),
        np.eye(model.rank_),
        atol=1e-6,
    )


def test_same_lapack_svd_as_pca_full_on_tall_data():
    # the SVD is SciPy's gesdd, as in PCA(svd_solver="full"): the whitened values
    # agree to rounding (NumPy's svd differed by ~1e-12 and was 0.7x on tall data)
    rng = np.random.default_rng(3)
    Y = rng.normal(size=(300, 150)) @ rng.normal(size=(150, 150))
    Z = WhiteningSVD().fit_transform(Y)
    Z_pca = PCA(whiten=True, svd_solver="full").fit_transform(Y)
    signs = np.sign(np.sum(Z * Z_pca, axis=0))
    np.testing.assert_allclose(Z, Z_pca * signs, rtol=0, atol=1e-14)


def test_gesdd_failure_falls_back_to_gesvd(correlated, monkeypatch):
    import scipy.linalg

    real_svd = scipy.linalg.svd
    drivers = []

    def flaky_svd(a, *args, lapack_driver="gesdd", **kwargs):
        drivers.append(lapack_driver)
        if lapack_driver == "gesdd":
            raise np.linalg.LinAlgError("SVD did not converge")
        return real_svd(a, *args, lapack_driver=lapack_driver, **kwargs)

    expected = WhiteningSVD().fit_transform(correlated)
    monkeypatch.setattr(scipy.linalg, "svd", flaky_svd)
    Z = WhiteningSVD().fit_transform(correlated)
    assert drivers == ["gesdd", "gesvd"]
    np.testing.assert_allclose(Z, expected, atol=1e-10)
