"""Localization metrics of the dissertation's chapter 2 (2.12), e_max and the compression ratio."""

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


def test_compression_ratio_matches_dissertation_table_2_1():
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


def test_more_bad_input():
    with pytest.raises(ValueError, match="at least one coordinate"):
        localization_rmse(np.zeros((3, 0)), np.zeros((3, 0)))
    with pytest.raises(ValueError, match="at least one position"):
        max_position_error([], [])
    with pytest.raises(ValueError, match="1-D or 2-D"):
        localization_rmse(np.zeros((2, 2, 1)), np.zeros((2, 2, 1)))
    # a 1-D y_true is n positions on a line, not one 2-D position
    with pytest.raises(ValueError, match="different position dimensions: 1 and 2"):
        localization_rmse(np.zeros(3), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN or infinity"):
        localization_rmse([[0.0, np.inf]], [[0.0, 0.0]])
    with pytest.raises(TypeError, match="not booleans"):
        compression_ratio(True, 1)
    with pytest.raises(TypeError, match="not booleans"):
        compression_ratio(10, True)


def test_metrics_take_lists_and_dataframes_and_are_scale_equivariant():
    pd = pytest.importorskip("pandas")
    S = np.array([[0.0, 0.0], [1.0, 2.0], [3.0, 1.0]])
    S_hat = S + np.array([[0.3, 0.4], [0.0, 0.0], [-1.2, 0.5]])
    rmse = localization_rmse(S, S_hat)
    assert rmse == pytest.approx(np.sqrt((0.25 + 0.0 + 1.69) / 3), rel=1e-14)
    assert localization_rmse(S.tolist(), pd.DataFrame(S_hat)) == rmse
    # metres -> millimetres multiplies both errors by 1000
    assert localization_rmse(1e3 * S, 1e3 * S_hat) == pytest.approx(1e3 * rmse)
    assert max_position_error(1e3 * S, 1e3 * S_hat) == pytest.approx(1.3e3)


def test_max_error_is_the_euclidean_e_max():
    """``metrics.max_error``, an alias of ``max_position_error``, is e_max over
    positions, not sklearn's per-coordinate ``max_error``."""
    from sklearn.metrics import max_error as sklearn_max_error

    from sklearn_predmodels.metrics import max_error, max_position_error

    y_true = np.array([[0.0, 0.0], [1.0, 1.0]])
    y_pred = np.array([[3.0, 4.0], [1.0, 2.0]])
    assert max_error(y_true, y_pred) == max_position_error(y_true, y_pred) == 5.0
    assert sklearn_max_error(y_true[:, 0], y_pred[:, 0]) == 3.0
