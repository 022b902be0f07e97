"""Progress of DGPIS fits and the grid EM goes through the "sklearn_predmodels" logger."""

import logging

import numpy as np
import pytest

from sklearn_predmodels import DGPISRegressor
from sklearn_predmodels.datasets import make_aaa_scans
from sklearn_predmodels.filtering import em_diagonal


def test_dgpis_verbose_logs_and_is_silent_by_default(caplog, capsys):
    X = make_aaa_scans([0.0, 1.0, 2.0], n_points=60, random_state=0).points
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        DGPISRegressor(grid_shape=6, optimizer=None, max_iter=2).fit(X)
        assert not caplog.records
        DGPISRegressor(grid_shape=6, optimizer=None, max_iter=2, verbose=2).fit(X)
    lines = [r.getMessage() for r in caplog.records]
    assert lines and all(line.startswith("[") for line in lines)
    assert any(line.startswith("[DGPISRegressor]") for line in lines)
    assert not capsys.readouterr().out  # a configured logger gets the lines, not stdout


def test_em_iterations_are_logged(caplog):
    rng = np.random.default_rng(0)
    y = np.cumsum(rng.normal(size=(6, 4)), axis=0)
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        em_diagonal(
            y,
            np.ones((6, 4)),
            np.arange(6.0),
            initial_mean=np.zeros(4),
            initial_var=np.full(4, 10.0),
            n_iter=3,
            verbose=1,
        )
    assert any("[em_diagonal] iteration" in r.getMessage() for r in caplog.records)


def _aaa_estimators():
    from sklearn_predmodels import (
        DBNRegressor,
        MDCForecaster,
        MixedEffectsGrowth,
        PCMSurrogate,
    )

    return [
        DGPISRegressor(),
        PCMSurrogate(),
        DBNRegressor(),
        MDCForecaster(),
        MixedEffectsGrowth(),
    ]


@pytest.mark.parametrize("estimator", _aaa_estimators(), ids=lambda e: type(e).__name__)
def test_sample_weight_is_documented_and_refused(estimator):
    """No half-working weights: fit has no sample_weight, the docstring says why."""
    from sklearn.utils.validation import has_fit_parameter

    assert not has_fit_parameter(estimator, "sample_weight")
    doc = " ".join(type(estimator).__doc__.split())
    assert "takes no ``sample_weight``" in doc
    assert "not implemented" in doc.split("takes no ``sample_weight``")[1][:400]
    X = np.random.default_rng(0).normal(size=(20, 4))
    with pytest.raises(TypeError, match="sample_weight"):
        estimator.fit(X, X[:, 0], sample_weight=np.ones(20))


def test_pcm_and_forecaster_verbose_log_their_stages(caplog):
    from scipy import stats
    from sklearn.linear_model import Ridge

    from sklearn_predmodels import MDCForecaster, PCMSurrogate

    dists = [stats.uniform(-1, 2), stats.uniform(-1, 2)]
    pcm = PCMSurrogate(dists, order=3)
    nodes = pcm.collocation_points()
    rng = np.random.default_rng(0)
    curves = 2.0 + np.cumsum(rng.uniform(0, 0.05, size=(30, 5, 7)), axis=1)
    X = np.concatenate([curves[:, :3].reshape(30, -1)], axis=1)
    y = curves[:, 3]
    with caplog.at_level(logging.INFO, logger="sklearn_predmodels"):
        pcm.fit(nodes, nodes.sum(axis=1))
        MDCForecaster(Ridge()).fit(X, y)
        assert not caplog.records  # silent by default
        PCMSurrogate(dists, order=3, verbose=1).fit(nodes, nodes.sum(axis=1))
        MDCForecaster(Ridge(), verbose=1).fit(X, y)
    lines = [r.getMessage() for r in caplog.records]
    assert any(
        m.startswith("[PCMSurrogate] coefficients by collocation") for m in lines
    )
    assert any(m.startswith("[MDCForecaster] scale model fitted") for m in lines)
    assert any(m.startswith("[MDCForecaster] shape model Ridge") for m in lines)
