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


# plausibility bounds: values beyond them mean a damaged file, not a recording
_MAX_SPEED = 50.0  # m/s, car or robot
_MAX_STEERING = 1.0  # rad, front-wheel angle
_MAX_COORDINATE = 1e5  # m, GPS metres or indoor positions
_MAX_RANGE = 1e4  # m, UWB range


def _text(file):
    """The text of ``file``; a ``ValueError`` naming it when empty or not text."""
    data = file.read_bytes()
    if not data.strip():
        raise ValueError(f"{file} is empty")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"{file} is not a libRSF text file (byte {exc.start} is not UTF-8 text); "
            "the file is damaged"
        ) from None


def _numeric(content, file, name):
    """Variable ``name`` of a loaded MAT file as a finite float vector."""
    try:
        values = np.asarray(content[name], dtype=float).ravel()
    except (TypeError, ValueError):
        raise ValueError(f"{file}: variable {name} is not numeric") from None
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values))[0])
        raise ValueError(
            f"{file}: {name} holds NaN or infinity (first at element {bad}); "
            "the file is damaged"
        )
    return values


def _check_bound(values, bound, file, what):
    """Refuse values whose magnitude exceeds a physical bound."""
    if values.size and np.max(np.abs(values)) > bound:
        i = int(np.argmax(np.abs(values)))
        raise ValueError(
            f"{file}: {what} of {values.flat[i]:.6g} at element {i} exceeds the "
            f"plausible {bound:g} in magnitude; the file is damaged"
        )


def _check_increasing(time, file, what):
    if time.size > 1 and not np.all(np.diff(time) > 0):
        i = int(np.flatnonzero(np.diff(time) <= 0)[0])
        raise ValueError(
            f"{file}: the {what} must increase; element {i + 1} "
            f"({time[i + 1]:.6g}) follows {time[i]:.6g}; the file is damaged"
        )


def _records(file, tag, n_fields, text=None):
    """The first ``n_fields`` numbers of every ``tag`` line of a libRSF file."""
    rows = []
    text = _text(file) if text is None else text
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0] != tag:
            continue
        try:
            values = [float(v) for v in fields[1 : 1 + n_fields]]
        except ValueError:
            values = []
        if len(values) != n_fields:
            raise ValueError(
                f"{file} line {number}: a {tag} record needs {n_fields} "
                f"numbers, got {line.strip()[:100]!r}"
            )
        rows.append(values)
    rows = np.array(rows).reshape(-1, n_fields)
    if not np.all(np.isfinite(rows)):
        bad = int(np.flatnonzero(~np.isfinite(rows).all(axis=1))[0])
        raise ValueError(
            f"{file}: {tag} record {bad + 1} holds NaN or infinity; the file is damaged"
        )
    return rows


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

    The loader verifies what it reads and raises a ``ValueError`` naming the
    file for an empty, truncated or unreadable file, a missing or non-numeric
    variable, variables of different lengths, NaN or infinite values,
    non-increasing time stamps, and implausible values: speeds above 50 m/s,
    steering angles above 1 rad, GPS coordinates beyond 100 km.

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
    dr_file, gps_file = folder / "aa3_dr.mat", folder / "aa3_gpsx.mat"
    raw_time, speed, steering = (
        _numeric(dr, dr_file, k) for k in ("time", "speed", "steering")
    )
    n_dr = raw_time.size
    if n_dr < 2 or speed.size != n_dr or steering.size != n_dr:
        raise ValueError(
            f"{dr_file}: time, speed and steering must have the same length (>= 2); "
            f"got {raw_time.size}, {speed.size} and {steering.size}"
        )
    gps_raw = [_numeric(gps, gps_file, k) for k in ("timeGps", "Lo_m", "La_m")]
    if (
        not (gps_raw[0].size == gps_raw[1].size == gps_raw[2].size)
        or not gps_raw[0].size
    ):
        raise ValueError(
            f"{gps_file}: timeGps, Lo_m and La_m must have the same length (>= 1); "
            f"got {[v.size for v in gps_raw]}"
        )
    _check_increasing(raw_time, dr_file, "time stamps")
    _check_bound(speed, _MAX_SPEED, dr_file, "a speed (m/s)")
    _check_bound(steering, _MAX_STEERING, dr_file, "a steering angle (rad)")
    _check_bound(gps_raw[1], _MAX_COORDINATE, gps_file, "a GPS coordinate Lo_m (m)")
    _check_bound(gps_raw[2], _MAX_COORDINATE, gps_file, "a GPS coordinate La_m (m)")
    t0 = float(raw_time[0])
    time = (raw_time - t0) / 1000.0
    wheelbase, H, a, b = 2.83, 0.76, 0.95, 0.5
    u = speed / (1.0 - np.tan(steering) * H / wheelbase) if speed_correction else speed
    dt = np.r_[0.0, np.diff(time)]
    controls = np.c_[u, steering, dt]

    gps_time = (gps_raw[0] - t0) / 1000.0
    fixes = np.c_[gps_raw[1], gps_raw[2]]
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

    The loader verifies what it reads and raises a ``ValueError`` naming the
    file for an empty or non-text file, a record with too few numbers (a
    truncated line), a missing record type, NaN or infinite values, a number
    of odometry records other than the number of ground-truth rows (a
    truncated file), sensor time stamps without a ground-truth row,
    non-increasing time stamps, and implausible values: wheel speeds above
    50 m/s, ranges outside [0, 10 km], positions beyond 100 km, variances or
    wheel distances <= 0.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_tuc_labyrinth
    >>> data = load_tuc_labyrinth("../shared/data/localization/tuc_labyrinth_uwb")  # doctest: +SKIP
    >>> data.X.shape  # doctest: +SKIP
    (233, 7)
    """
    folder = _folder(path, ["Indoor_UWB_Input.txt", "Indoor_UWB_GT.txt"])
    input_file, gt_file = folder / "Indoor_UWB_Input.txt", folder / "Indoor_UWB_GT.txt"
    text = _text(input_file)
    ranges = _records(input_file, "range2", 6, text)
    odom = _records(input_file, "odom2diff", 5, text)
    truth = _records(gt_file, "point2", 3)
    for file, tag, rows in (
        (input_file, "range2", ranges),
        (input_file, "odom2diff", odom),
        (gt_file, "point2", truth),
    ):
        if len(rows) == 0:
            raise ValueError(f"{file} holds no {tag} record; the file is damaged")
    if len(odom) != len(truth):
        raise ValueError(
            f"{input_file} has {len(odom)} odom2diff records but {gt_file} has "
            f"{len(truth)} point2 rows (one each per time stamp): a file is truncated"
        )
    _check_increasing(truth[:, 0], gt_file, "point2 time stamps")
    _check_bound(truth[:, 1:3], _MAX_COORDINATE, gt_file, "a position (m)")
    _check_bound(odom[:, 1:3], _MAX_SPEED, input_file, "a wheel speed (m/s)")
    if not np.all((ranges[:, 1] >= 0) & (ranges[:, 1] <= _MAX_RANGE)):
        i = int(np.flatnonzero((ranges[:, 1] < 0) | (ranges[:, 1] > _MAX_RANGE))[0])
        raise ValueError(
            f"{input_file}: range2 record {i + 1} has range {ranges[i, 1]:.6g} m, "
            f"outside the plausible [0, {_MAX_RANGE:g}]; the file is damaged"
        )
    if not np.all(ranges[:, 2] > 0):
        raise ValueError(
            f"{input_file}: a range2 variance is <= 0; the file is damaged"
        )
    _check_bound(ranges[:, 3:5], _MAX_COORDINATE, input_file, "an anchor position (m)")
    if not np.all(odom[:, 4] > 0):
        raise ValueError(
            f"{input_file}: an odom2diff wheel distance is <= 0; the file is damaged"
        )

    # one row per ground-truth time stamp; sensors matched by time stamp
    time = truth[:, 0]

    def rows_of(t):
        idx = np.clip(np.searchsorted(time, t), 0, len(time) - 1)
        prev = np.clip(idx - 1, 0, len(time) - 1)
        idx = np.where(np.abs(time[prev] - t) < np.abs(time[idx] - t), prev, idx)
        if np.max(np.abs(time[idx] - t)) > 1e-6:
            raise ValueError(
                f"the sensor time stamps of {input_file} do not match the ground "
                f"truth ones of {gt_file}: a file is truncated or damaged"
            )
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
