"""Loaders for two real localization recordings (seed ch. 3 experiments on real data).

Both return a :class:`~sklearn.utils.Bunch` whose ``X`` is ready for
:class:`~sklearn_predmodels.filtering.KalmanSmoother`: observation columns,
then the controls ``(u, eta, dt)`` of each row (``dt`` since the previous row).
The data are not shipped with the package: pass the folder that holds them.
"""

from pathlib import Path

import numpy as np
from sklearn.utils import Bunch

__all__ = ["load_victoria_park", "load_tuc_labyrinth"]


def _folder(path, required):
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"data folder not found: {folder}")
    missing = [name for name in required if not (folder / name).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {missing}")
    return folder


def _load_mat(loadmat, file, variables):
    """``loadmat`` with a clear error for a damaged file or a missing variable."""
    try:
        content = loadmat(file)
    except Exception as exc:  # scipy raises several types for a damaged file
        raise ValueError(f"{file} is not a readable MATLAB file: {exc}") from exc
    missing = [v for v in variables if v not in content]
    if missing:
        raise ValueError(f"{file} lacks the variables {missing}")
    return content


def _records(file, tag, n_fields):
    """The first ``n_fields`` numbers of every ``tag`` line of a libRSF file."""
    rows = []
    for number, line in enumerate(file.read_text().splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0] != tag:
            continue
        try:
            values = [float(v) for v in fields[1 : 1 + n_fields]]
        except ValueError:
            values = []
        if len(values) != n_fields:
            raise ValueError(
                f"{file.name} line {number}: a {tag} record needs {n_fields} "
                f"numbers, got {line.strip()!r}"
            )
        rows.append(values)
    return np.array(rows).reshape(-1, n_fields)


def load_victoria_park(path, *, speed_correction=True):
    """Victoria Park (Sydney) car run: 40 Hz speed and steering, GPS with gaps.

    Parameters
    ----------
    path : str or path-like
        Folder holding ``aa3_dr.mat`` and ``aa3_gpsx.mat`` (ACFR, University of
        Sydney; free for research use).
    speed_correction : bool, default=True
        Translate the rear-left wheel encoder speed ``v_e`` to the rear-axle
        centre, ``u = v_e / (1 - tan(eta) H / L)`` (the dataset's car model,
        H = 0.76 m, L = 2.83 m).

    Returns
    -------
    data : Bunch
        ``time`` (s, n = 61,945 rows), ``speed`` (m/s, as recorded), ``steering``
        (front-wheel angle, rad), ``controls`` (n, 3) ``(u, eta, dt)``;
        ``gps_time`` (s), ``gps`` (4,466, 2) (``Lo_m``, ``La_m`` in metres);
        ``gps_row``: the dead-reckoning row nearest each fix (-1 for a fix
        outside the dead-reckoning span); ``X`` (n, 5)
        ``[obs_x, obs_y, u, eta, dt]`` with each fix at its nearest row and NaN
        elsewhere; ``feature_names``; ``wheelbase`` (2.83), ``H``, ``a``, ``b``
        (car dimensions, m); ``DESCR``.

    Notes
    -----
    Times are shifted so that the first dead-reckoning row is at 0 s. A fix is
    at most half a 40 Hz period (12.5 ms) from its row. Two fixes nearest the
    same row keep the later one. The GPS failed at times: there are jumps and
    41 gaps longer than 5 s.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_victoria_park
    >>> data = load_victoria_park("../shared/data/localization/victoria_park")  # doctest: +SKIP
    >>> data.X.shape  # doctest: +SKIP
    (61945, 5)
    """
    from scipy.io import loadmat

    folder = _folder(path, ["aa3_dr.mat", "aa3_gpsx.mat"])
    dr = _load_mat(loadmat, folder / "aa3_dr.mat", ["time", "speed", "steering"])
    gps = _load_mat(loadmat, folder / "aa3_gpsx.mat", ["timeGps", "Lo_m", "La_m"])
    n_dr = dr["time"].size
    if n_dr < 2 or dr["speed"].size != n_dr or dr["steering"].size != n_dr:
        raise ValueError(
            "aa3_dr.mat: time, speed and steering must have the same length (>= 2)"
        )
    if not (gps["timeGps"].size == gps["Lo_m"].size == gps["La_m"].size):
        raise ValueError("aa3_gpsx.mat: timeGps, Lo_m and La_m differ in length")
    t0 = float(dr["time"].ravel()[0])
    time = (dr["time"].ravel().astype(float) - t0) / 1000.0
    speed = dr["speed"].ravel().astype(float)
    steering = dr["steering"].ravel().astype(float)
    wheelbase, H, a, b = 2.83, 0.76, 0.95, 0.5
    u = speed / (1.0 - np.tan(steering) * H / wheelbase) if speed_correction else speed
    dt = np.r_[0.0, np.diff(time)]
    controls = np.c_[u, steering, dt]

    gps_time = (gps["timeGps"].ravel().astype(float) - t0) / 1000.0
    fixes = np.c_[gps["Lo_m"].ravel(), gps["La_m"].ravel()].astype(float)
    right = np.clip(np.searchsorted(time, gps_time), 1, len(time) - 1)
    left = right - 1
    nearest = np.where(
        np.abs(time[left] - gps_time) <= np.abs(time[right] - gps_time), left, right
    )
    # fixes outside the dead-reckoning span (farther than half a period) are dropped
    half_period = 0.5 * float(np.median(np.diff(time)))
    nearest = np.where(
        np.abs(time[nearest] - gps_time) <= half_period + 1e-9, nearest, -1
    )
    obs = np.full((len(time), 2), np.nan)
    kept = nearest >= 0
    obs[nearest[kept]] = fixes[kept]
    X = np.c_[obs, controls]
    return Bunch(
        time=time,
        speed=speed,
        steering=steering,
        controls=controls,
        gps_time=gps_time,
        gps=fixes,
        gps_row=nearest,
        X=X,
        feature_names=["obs_x", "obs_y", "u", "eta", "dt"],
        wheelbase=wheelbase,
        H=H,
        a=a,
        b=b,
        DESCR=(
            "Victoria Park, Sydney (ACFR, Nebot and Guivant): car dead reckoning "
            "(speed, steering, 40 Hz) and GPS fixes (metres); bicycle model, "
            "wheelbase 2.83 m. Free for research use."
        ),
    )


def load_tuc_labyrinth(path):
    """TU Chemnitz "Labyrinth" indoor robot: odometry, UWB ranges, ground truth.

    Parameters
    ----------
    path : str or path-like
        Folder holding ``Indoor_UWB_Input.txt`` and ``Indoor_UWB_GT.txt``
        (libRSF datasets, Tim Pfeifer, CC BY-SA 4.0).

    Returns
    -------
    data : Bunch
        One row per time stamp (233 rows, 30 s): ``time`` (s); ``ranges``
        (n, 4), the UWB range of that row's anchor in its column, NaN in the
        others; ``range_variance`` (n,); ``anchor`` (n,) column of the anchor
        ranged; ``beacons`` (4, 2) anchor positions (m); ``beacon_ids``;
        ``wheel_speeds`` (n, 2) right and left (m/s); ``wheel_distance`` (m);
        ``controls`` (n, 3) unicycle ``(u, omega, dt)`` with
        ``u = (v_r + v_l) / 2`` and ``omega = (v_r - v_l) / wheel_distance``;
        ``positions`` (n, 2) ground truth; ``X`` (n, 7)
        ``[r_1, r_2, r_3, r_4, u, eta, dt]``; ``feature_names``; ``DESCR``.

    Notes
    -----
    The odometry reported at a row's time stamp drives the state from the
    previous row to that row.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_tuc_labyrinth
    >>> data = load_tuc_labyrinth("../shared/data/localization/tuc_labyrinth_uwb")  # doctest: +SKIP
    >>> data.X.shape  # doctest: +SKIP
    (233, 7)
    """
    folder = _folder(path, ["Indoor_UWB_Input.txt", "Indoor_UWB_GT.txt"])
    ranges = _records(folder / "Indoor_UWB_Input.txt", "range2", 6)
    odom = _records(folder / "Indoor_UWB_Input.txt", "odom2diff", 5)
    truth = _records(folder / "Indoor_UWB_GT.txt", "point2", 3)
    if len(ranges) == 0 or len(odom) == 0 or len(truth) == 0:
        raise ValueError(f"no range2, odom2diff or point2 records in {folder}")

    # one row per ground-truth time stamp; sensors matched by time stamp
    time = truth[:, 0]

    def rows_of(t):
        idx = np.clip(np.searchsorted(time, t), 0, len(time) - 1)
        prev = np.clip(idx - 1, 0, len(time) - 1)
        idx = np.where(np.abs(time[prev] - t) < np.abs(time[idx] - t), prev, idx)
        if np.max(np.abs(time[idx] - t)) > 1e-6:
            raise ValueError("sensor time stamps do not match the ground truth ones")
        return idx

    beacon_ids, first = np.unique(ranges[:, 5], return_index=True)
    beacons = ranges[first, 3:5]
    anchor = np.searchsorted(beacon_ids, ranges[:, 5])
    r_rows = rows_of(ranges[:, 0])
    R = np.full((len(time), len(beacon_ids)), np.nan)
    R[r_rows, anchor] = ranges[:, 1]
    range_variance = np.full(len(time), np.nan)
    range_variance[r_rows] = ranges[:, 2]
    anchor_of_row = np.full(len(time), -1)
    anchor_of_row[r_rows] = anchor

    o_rows = rows_of(odom[:, 0])
    wheel_speeds = np.zeros((len(time), 2))
    wheel_speeds[o_rows] = odom[:, 1:3]
    wheel_distance = float(odom[0, 4])
    u = wheel_speeds.mean(axis=1)
    omega = (wheel_speeds[:, 0] - wheel_speeds[:, 1]) / wheel_distance
    controls = np.c_[u, omega, np.r_[0.0, np.diff(time)]]
    names = [f"r_{int(i)}" for i in beacon_ids] + ["u", "eta", "dt"]
    return Bunch(
        time=time,
        ranges=R,
        range_variance=range_variance,
        anchor=anchor_of_row,
        beacons=beacons,
        beacon_ids=beacon_ids.astype(int),
        wheel_speeds=wheel_speeds,
        wheel_distance=wheel_distance,
        controls=controls,
        positions=truth[:, 1:3],
        X=np.c_[R, controls],
        feature_names=names,
        DESCR=(
            "TU Chemnitz Labyrinth dataset (Pfeifer, libRSF): differential-drive "
            "odometry, UWB ranges to 4 anchors and ground truth, 30 s. "
            "CC BY-SA 4.0."
        ),
    )
