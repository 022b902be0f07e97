"""Real data: Victoria Park (car, GPS with gaps) and TUC Labyrinth (robot, UWB ranges)."""

import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.datasets import load_tuc_labyrinth, load_victoria_park
from sklearn_predmodels.filtering import KalmanSmoother


def _rmse(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


@pytest.fixture(scope="module")
def victoria_park():
    return load_victoria_park(shared_data("localization", "victoria_park"))


@pytest.fixture(scope="module")
def tuc():
    return load_tuc_labyrinth(shared_data("localization", "tuc_labyrinth_uwb"))


def test_victoria_park_loader(victoria_park):
    d = victoria_park
    assert d.X.shape == (61945, 5)
    assert d.gps.shape == (4466, 2)
    assert d.time[-1] == pytest.approx(1548.6, abs=0.1)  # 1,548 s at 40 Hz
    assert int(np.sum(np.diff(d.gps_time) > 5.0)) == 41  # the documented gaps
    # every fix within the run sits at its nearest 40 Hz row
    kept = d.gps_row >= 0
    assert kept.sum() >= 4460
    assert np.max(np.abs(d.time[d.gps_row[kept]] - d.gps_time[kept])) <= 0.0125 + 1e-9
    assert np.isfinite(d.X[:, 0]).sum() == kept.sum()
    np.testing.assert_allclose(d.X[d.gps_row[kept], :2], d.gps[kept])
    assert d.wheelbase == 2.83
    # the centre speed exceeds the encoder's when turning left (tan(eta) > 0)
    left = d.steering > 0.05
    assert np.all(d.controls[left & (d.speed > 1), 0] > d.speed[left & (d.speed > 1)])


def _every_fourth(X):
    """10 Hz version of the 40 Hz sequence (controls averaged, dt summed, last fix)."""
    n = len(X) // 4 * 4
    blocks = X[:n].reshape(-1, 4, X.shape[1])
    obs = np.full((len(blocks), 2), np.nan)
    for k in range(4):
        has = np.isfinite(blocks[:, k, 0])
        obs[has] = blocks[has, k, :2]
    return np.c_[obs, blocks[:, :, 2:4].mean(1), blocks[:, :, 4].sum(1)]


def test_victoria_park_filters_beat_open_loop_at_hidden_fixes(victoria_park):
    """Hide alternate 30 s blocks of GPS; score every method at the hidden fixes."""
    d = victoria_park
    hidden = (d.time // 30.0).astype(int) % 2 == 1
    X = d.X.copy()
    X[hidden, :2] = np.nan
    scored = hidden & np.isfinite(d.X[:, 0])
    truth = d.X[scored, :2]
    # noises by maximum likelihood on the first 300 s (10 Hz), no ground truth
    head = _every_fourth(X[: int(300 * 40)])
    common = dict(motion_model="bicycle", wheelbase=d.wheelbase)
    noise = KalmanSmoother(**common).fit(head)
    assert 0.05 < noise.observation_noise_ < 10.0  # GPS error in metres
    rmse = {}
    for method in ("open_loop", "ekf", "rts"):
        model = KalmanSmoother(
            method=method,
            observation_noise=noise.observation_noise_,
            process_noise=noise.process_noise_,
            **common,
        ).fit(X)
        rmse[method] = _rmse(model.predict(X)[scored], truth)
    print(
        f"\nVictoria Park, hidden fixes ({scored.sum()}): "
        + ", ".join(f"{k} {v:.2f} m" for k, v in rmse.items())
        + f"; sigma_e {noise.observation_noise_:.2f} m, q {noise.process_noise_}"
    )
    assert rmse["ekf"] < 0.5 * rmse["open_loop"]
    assert rmse["rts"] < 0.5 * rmse["open_loop"]
    assert rmse["rts"] < rmse["ekf"]  # smoothing uses the fixes after the gap


def test_tuc_loader(tuc):
    d = tuc
    assert d.X.shape == (233, 7)
    assert d.beacons.shape == (4, 2)
    np.testing.assert_allclose(d.beacons[0], [-0.02, -0.01])
    # one range per row, round robin over the 4 anchors
    assert np.all(np.isfinite(d.ranges).sum(axis=1) == 1)
    assert set(np.unique(d.anchor)) == {0, 1, 2, 3}
    assert d.wheel_distance == pytest.approx(0.0785)
    assert d.time[-1] == pytest.approx(29.9, abs=0.2)
    # the ranges agree with the ground truth to about 0.2 m
    dist = np.linalg.norm(d.positions[:, None] - d.beacons, axis=2)
    assert np.sqrt(np.nanmean((d.ranges - dist) ** 2)) < 0.25


def test_tuc_uwb_tracking_beats_open_loop(tuc):
    d = tuc
    # sigma_e from the ground truth (the dissertation's rule), process noise by ML
    noise = KalmanSmoother(beacons=d.beacons).fit(d.X, d.positions)
    rmse = {}
    for method in ("open_loop", "ekf", "rts", "pf"):
        model = KalmanSmoother(
            method=method,
            beacons=d.beacons,
            process_noise=noise.process_noise_,
            n_particles=800,
            n_runs=5,
            random_state=0,
        ).fit(d.X, d.positions)
        rmse[method] = _rmse(model.predict(d.X), d.positions)
    print(
        "\nTUC Labyrinth UWB RMSE: "
        + ", ".join(f"{k} {v:.3f} m" for k, v in rmse.items())
        + f"; sigma_e {model.observation_noise_:.3f} m"
    )
    for method in ("ekf", "rts", "pf"):
        assert rmse[method] < 0.5 * rmse["open_loop"]
    assert rmse["rts"] < rmse["ekf"]
    assert rmse["rts"] < 0.3  # metres, in a 2.4 m x 2.4 m arena


def test_loaders_name_a_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_victoria_park(tmp_path / "nowhere")
    with pytest.raises(FileNotFoundError, match="lacks"):
        load_tuc_labyrinth(tmp_path)


def test_tuc_loader_names_a_malformed_record(tmp_path):
    (tmp_path / "Indoor_UWB_GT.txt").write_text("point2 0.1 1.0 2.0 0 0 0 0\n")
    (tmp_path / "Indoor_UWB_Input.txt").write_text(
        "range2 0.1 2.9 0.01 -0.02 -0.01 105 0\n"
        "odom2diff 0.1 0.2 0.2 0.0 0.3\n"
        "range2 0.1 2.9 0.01\n"
    )
    with pytest.raises(ValueError, match="line 3: a range2 record needs 6 numbers"):
        load_tuc_labyrinth(tmp_path)
    (tmp_path / "Indoor_UWB_Input.txt").write_text(
        "range2 0.1 2.9 0.01 -0.02 -0.01 105 0\nodom2diff 0.1 0.2 0.2 0.0 0.3\n"
    )
    data = load_tuc_labyrinth(tmp_path)
    assert data.X.shape == (1, 4) and data.X[0, 0] == 2.9
    np.testing.assert_allclose(data.controls[0], [0.2, 0.0, 0.0])


def test_victoria_park_loader_names_a_missing_variable(tmp_path):
    from scipy.io import savemat

    savemat(tmp_path / "aa3_dr.mat", {"time": np.arange(3.0), "speed": np.ones(3)})
    savemat(
        tmp_path / "aa3_gpsx.mat",
        {"timeGps": np.arange(2.0), "Lo_m": np.zeros(2), "La_m": np.zeros(2)},
    )
    with pytest.raises(ValueError, match=r"lacks the variables \['steering'\]"):
        load_victoria_park(tmp_path)
    (tmp_path / "aa3_dr.mat").write_bytes(b"not a mat file")
    with pytest.raises(ValueError, match="not a readable MATLAB file"):
        load_victoria_park(tmp_path)
