"""Localization metrics of seed chapter 2 (2.12), e_max and the compression ratio."""

import numpy as np
import pytest
from sklearn.metrics import root_mean_squared_error

from sklearn_predmodels.metrics import (
    compression_ratio,
    localization_rmse,
    max_position_error,
)


def test_localization_rmse_is_the_euclidean_rmse_of_2_12():
    rng = np.random.default_rng(0)
    S = rng.normal(size=(50, 2))
    S_hat = S + rng.normal(scale=0.3, size=(50, 2))
    expected = np.sqrt(np.mean(np.sum((S - S_hat) ** 2, axis=1)))
    assert localization_rmse(S, S_hat) == pytest.approx(expected, rel=1e-14)
    # = sqrt(d) * RMSE of the flattened coordinates, not sklearn's per-output average
    flat = root_mean_squared_error(S.ravel(), S_hat.ravel())
    assert localization_rmse(S, S_hat) == pytest.approx(np.sqrt(2) * flat, rel=1e-12)
    # a 3-4-5 triangle by hand
    assert localization_rmse([[0, 0]], [[3, 4]]) == 5.0
    assert localization_rmse([1.0, 2.0], [1.0, 4.0]) == pytest.approx(np.sqrt(2.0))


def test_max_position_error():
    assert max_position_error([[0, 0], [1, 1], [2, 2]], [[0, 1], [4, 5], [2, 2]]) == 5.0
    assert max_position_error([0.0, 1.0], [0.5, -1.0]) == 2.0


def test_compression_ratio_matches_seed_table_2_1():
    # Table 2.1: 128 FFT features, 77 kept -> 1.7; 20 kept -> 6.4; 156/9 -> 17.3
    assert compression_ratio(128, 77) == pytest.approx(1.66, abs=0.01)
    assert compression_ratio(128, 20) == 6.4
    assert round(compression_ratio(156, 9), 1) == 17.3
    mask = np.zeros(72, dtype=bool)
    mask[:15] = True
    assert compression_ratio(mask) == 4.8


def test_bad_input():
    with pytest.raises(ValueError, match="different position dimensions"):
        localization_rmse(np.zeros((3, 2)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        localization_rmse(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN"):
        max_position_error([[np.nan, 0.0]], [[0.0, 0.0]])
    with pytest.raises(ValueError, match="n_selected is required"):
        compression_ratio(10)
    with pytest.raises(ValueError, match="exceeds"):
        compression_ratio(10, 11)
    with pytest.raises(ValueError, match="selects no feature"):
        compression_ratio(np.zeros(4, dtype=bool))
    with pytest.raises(TypeError, match="support mask"):
        compression_ratio([1.5, 2.5])
