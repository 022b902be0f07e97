"""Loaders for two real localization recordings (dissertation ch. 3, on real data).

Both return a :class:`~sklearn.utils.Bunch` whose ``X`` is ready for
:class:`~sklearn_predmodels.filtering.KalmanSmoother`: observation columns,
then the controls ``(u, eta, dt)`` of each row (``dt`` since the previous row).
The data are not shipped with the package: pass the folder that holds them.

Every file is checked before it is parsed: a MAT-file's headers are walked and
every size they declare is compared with the bytes present (compressed
variables are inflated with a bound) before :func:`scipy.io.loadmat` reads it,
so a damaged or hostile file is refused with a ``ValueError`` that names it
before any large allocation.
"""

import re
import struct
import zlib
from decimal import Decimal, InvalidOperation

import numpy as np
from sklearn.utils import Bunch

from ..utils._memory import check_memory
from ._files import data_folder

__all__ = ["load_victoria_park", "load_tuc_labyrinth"]


def _check_bool(value, name):
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool; got {value!r}.")
    return bool(value)


# --------------------------------------------------------------------------- #
# MAT-files: every declared size checked before scipy reads the file           #
# --------------------------------------------------------------------------- #

_MI_MATRIX, _MI_COMPRESSED = 14, 15
# bytes per element of the MAT v5 storage types (miINT8 ... miUINT64, miUTF*)
_MI_SIZES = {1: 1, 2: 1, 3: 2, 4: 2, 5: 4, 6: 4, 7: 4, 9: 8, 12: 8, 13: 8, 16: 1}
_MI_SIZES.update({17: 2, 18: 4})
# bytes per element of the MAT v5 numeric array classes (mxDOUBLE ... mxUINT64)
_MX_SIZES = {6: 8, 7: 4, 8: 1, 9: 1, 10: 2, 11: 2, 12: 4, 13: 4, 14: 8, 15: 8}
_MX_CHAR = 4
# bytes per element of the MAT v4 precisions (double, single, int32, int16, ...)
_V4_SIZES = (8, 4, 4, 2, 2, 1)
_MAT_HEAD = 4096  # bytes of a variable read to check its header
_MAX_DIMS = 64


def _not_mat(file, why):
    return ValueError(f"{file} is not a readable MATLAB file: {why}")


def _mat_tag(file, data, pos, order, what):
    """``(type, n_bytes, data start)`` of the MAT v5 data element at ``pos``."""
    if len(data) < pos + 8:
        raise _not_mat(file, f"{what} is truncated (no complete tag)")
    mdtype, n_bytes = struct.unpack(order + "II", data[pos : pos + 8])
    if mdtype >> 16:  # small data element: 2-byte size, 2-byte type, 4 data bytes
        return mdtype & 0xFFFF, mdtype >> 16, pos + 4
    return mdtype, n_bytes, pos + 8


def _check_matrix_header(file, head, n_bytes, order, index):
    """Compare a variable's declared dimensions with the bytes of its element.

    ``head`` is the start of the miMATRIX element's data (after its tag),
    ``n_bytes`` the size that tag declares (already bounded by the file).
    """
    what = f"variable {index}"
    mdtype, size, pos = _mat_tag(file, head, 0, order, f"{what} (array flags)")
    if mdtype != 6 or size != 8:
        raise _not_mat(file, f"{what} has no array-flags element")
    (flags,) = struct.unpack(order + "I", head[pos : pos + 4])
    mclass, is_complex = flags & 0xFF, bool(flags & 0x800)
    mdtype, size, pos = _mat_tag(file, head, pos + 8, order, f"{what} (dimensions)")
    n_dims = size // 4
    if mdtype != 5 or size % 4 or not 2 <= n_dims <= _MAX_DIMS:
        raise _not_mat(file, f"{what} has no valid dimensions element")
    if len(head) < pos + size:
        raise _not_mat(file, f"{what} is truncated in its dimensions")
    dims = struct.unpack(order + f"{n_dims}i", head[pos : pos + size])
    if min(dims) < 0:
        raise _not_mat(file, f"{what} declares negative dimensions {dims}")
    pos += size + (-size % 8)
    mdtype, size, name_pos = _mat_tag(file, head, pos, order, f"{what} (name)")
    if mdtype != 1 or len(head) < name_pos + size:
        raise _not_mat(file, f"{what} has no valid name element")
    name = bytes(head[name_pos : name_pos + size]).decode("latin-1")
    what = f"variable {name!r}"
    # a small element (a name of up to 4 bytes) takes 8 bytes in all
    pos = name_pos + size + (-size % 8) if name_pos == pos + 8 else pos + 8
    n_values = int(np.prod(dims, dtype=object))
    if mclass in _MX_SIZES or mclass == _MX_CHAR:
        itemsize = _MX_SIZES.get(mclass, 2)
        check_memory(
            float(n_values) * itemsize * (1 + is_complex),
            f"{what} of {file} ({' x '.join(map(str, dims))})",
            "the file declares a variable far larger than the recording",
        )
        mdtype, size, data_pos = _mat_tag(file, head, pos, order, f"{what} (data)")
        if mdtype not in _MI_SIZES:
            raise _not_mat(file, f"{what} has data of unknown type {mdtype}")
        # characters may be stored as UTF-8 (a variable number of bytes each)
        exact = mclass != _MX_CHAR
        if (
            exact and size != n_values * _MI_SIZES[mdtype]
        ) or data_pos + size > n_bytes:
            raise _not_mat(
                file,
                f"{what} declares {' x '.join(map(str, dims))} values, but its "
                f"data element declares {size} bytes of type {mdtype} within a "
                f"variable of {n_bytes} bytes (a damaged or hostile file)",
            )


def _inflated_head(file, data, start, n_compressed, order, index):
    """Inflate a compressed variable with a bound, returning its first bytes.

    The inflated stream must be exactly the miMATRIX element that its tag
    declares; the inflation stops as soon as it would exceed that size.
    """
    inflater = zlib.decompressobj()
    source = memoryview(data)[start : start + n_compressed]
    try:
        head = inflater.decompress(source, 8)
        source = inflater.unconsumed_tail
        if len(head) < 8:
            raise _not_mat(file, f"variable {index} is truncated (compressed)")
        mdtype, n_bytes = struct.unpack(order + "II", head)
        if mdtype != _MI_MATRIX:
            raise _not_mat(file, f"variable {index} is not a miMATRIX element")
        check_memory(
            float(n_bytes),
            f"variable {index} of {file} (compressed, {n_bytes} bytes inflated)",
            "the file declares a variable far larger than the recording",
        )
        total, kept = len(head), bytearray(head)
        while not inflater.eof:
            chunk = inflater.decompress(source, min(1 << 20, 8 + n_bytes - total + 1))
            source = inflater.unconsumed_tail
            total += len(chunk)
            if len(kept) < _MAT_HEAD:
                kept += chunk[: _MAT_HEAD - len(kept)]
            if total > 8 + n_bytes:
                raise _not_mat(
                    file,
                    f"variable {index} inflates to more than the {n_bytes} bytes "
                    "its tag declares (a damaged file or a zlib bomb)",
                )
            if not chunk and not source:
                raise _not_mat(file, f"variable {index} is truncated (compressed)")
    except zlib.error as exc:
        raise _not_mat(file, f"variable {index} is damaged zlib data ({exc})") from None
    if total != 8 + n_bytes:
        raise _not_mat(
            file,
            f"variable {index} inflates to {total - 8} bytes where its tag "
            f"declares {n_bytes}",
        )
    return memoryview(kept)[8:], n_bytes


def _scan_mat5(file, data):
    """Walk the data elements of a MAT v5 file and check every declared size."""
    order = {b"IM": "<", b"MI": ">"}.get(bytes(data[126:128]))
    if order is None:
        raise _not_mat(file, "no MAT-file header")
    pos, index = 128, 0
    while pos < len(data):
        if len(data) - pos < 8 and not bytes(data[pos:]).strip(b"\x00"):
            break  # padding at the end of the file
        mdtype, n_bytes, start = _mat_tag(file, data, pos, order, f"element {index}")
        if start + n_bytes > len(data):
            raise _not_mat(
                file,
                f"element {index} at byte {pos} declares {n_bytes} bytes, only "
                f"{len(data) - start} remain (a truncated or damaged file)",
            )
        if mdtype == _MI_COMPRESSED:
            head, size = _inflated_head(file, data, start, n_bytes, order, index)
            _check_matrix_header(file, head, size, order, index)
        elif mdtype == _MI_MATRIX and n_bytes:
            head = memoryview(data)[start : start + min(n_bytes, _MAT_HEAD)]
            _check_matrix_header(file, head, n_bytes, order, index)
        pos, index = start + n_bytes, index + 1


def _scan_mat4(file, data):
    """Walk the matrices of a MAT v4 file and check every declared size."""
    pos = 0
    while pos < len(data):
        if len(data) - pos < 20:
            raise _not_mat(file, f"the matrix header at byte {pos} is truncated")
        for order in "<>":
            mopt, rows, cols, imag, namelen = struct.unpack(
                order + "5i", data[pos : pos + 20]
            )
            if 0 <= mopt < 5000:
                break
        else:
            raise _not_mat(file, f"no MAT v4 matrix header at byte {pos}")
        precision = (mopt // 10) % 10
        if mopt % 1000 // 100 or precision >= len(_V4_SIZES) or min(rows, cols) < 0:
            raise _not_mat(file, f"no valid MAT v4 matrix header at byte {pos}")
        size = rows * cols * _V4_SIZES[precision] * (2 if imag else 1)
        if namelen < 0 or pos + 20 + namelen + size > len(data):
            raise _not_mat(
                file,
                f"the {rows} x {cols} matrix at byte {pos} needs {size} bytes, "
                "more than remain (a truncated or damaged file)",
            )
        pos += 20 + namelen + size


def _scan_mat(file):
    """Refuse a MAT-file whose headers declare sizes that its content lacks."""
    size = file.stat().st_size
    if size == 0:
        raise _not_mat(file, "it is empty")
    check_memory(2.0 * size, f"reading {file} ({size} bytes)")
    data = file.read_bytes()
    if len(data) >= 4 and 0 in data[:4]:
        _scan_mat4(file, data)
    elif len(data) >= 128 and data[124:126] in (b"\x00\x01", b"\x01\x00"):
        _scan_mat5(file, data)
    elif len(data) >= 128 and data[124:126] in (b"\x00\x02", b"\x02\x00"):
        raise _not_mat(file, "MATLAB v7.3 (HDF5) files are not supported")
    else:
        raise _not_mat(file, "no MAT-file header")


def _load_mat(loadmat, file, variables):
    """``loadmat`` with a clear error for a damaged file or a missing variable."""
    _scan_mat(file)
    try:
        content = loadmat(file, variable_names=list(variables))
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
_MAX_TIME = 1e15  # a time stamp's magnitude (ms or s)
_WHEEL_DISTANCE_RANGE = (1e-3, 10.0)  # m, a differential drive's track width
_TINY = np.finfo(np.float64).tiny  # smallest normal float: below it, denormals
_TEXT_BYTES_FACTOR = 16  # parsing memory per byte of a libRSF text file


def _text(file):
    """The text of ``file``; a ``ValueError`` naming it when empty or not text."""
    size = file.stat().st_size
    check_memory(_TEXT_BYTES_FACTOR * float(size), f"parsing {file} ({size} bytes)")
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
    """Variable ``name`` of a loaded MAT file as a finite float vector (a copy)."""
    value = content[name]
    if not isinstance(value, np.ndarray):
        raise ValueError(
            f"{file}: variable {name} is not a numeric array ({type(value).__name__})"
        )
    if value.dtype.kind == "c":
        raise ValueError(
            f"{file}: variable {name} is complex; a recorded {name} is real "
            "(the imaginary part is never dropped): the file is damaged"
        )
    if value.dtype.kind not in "iuf":
        raise ValueError(
            f"{file}: variable {name} is not numeric (dtype {value.dtype})"
        )
    if value.ndim > 2 or (value.ndim == 2 and min(value.shape) > 1):
        raise ValueError(
            f"{file}: variable {name} is a {value.shape} matrix; a vector expected"
        )
    values = value.astype(np.float64).ravel()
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


def _check_finite_controls(controls, file):
    """A last guard: the controls handed to a filter must be finite."""
    bad = ~np.isfinite(controls)
    if np.any(bad):
        row, col = np.argwhere(bad)[0]
        raise ValueError(
            f"{file}: the control {('u', 'eta', 'dt')[col]} of row {row} is "
            f"{controls[row, col]}; the file holds values that overflow"
        )


# --------------------------------------------------------------------------- #
# Victoria Park                                                                #
# --------------------------------------------------------------------------- #


def _nearest_rows(time, gps_time):
    """Dead-reckoning row nearest each fix, -1 farther than half a period."""
    right = np.clip(np.searchsorted(time, gps_time), 1, len(time) - 1)
    left = right - 1
    nearest = np.where(
        np.abs(time[left] - gps_time) <= np.abs(time[right] - gps_time), left, right
    )
    half_period = 0.5 * float(np.median(np.diff(time)))
    return np.where(np.abs(time[nearest] - gps_time) <= half_period + 1e-9, nearest, -1)


def _check_victoria_values(dr_file, gps_file, raw_time, speed, steering, gps_raw):
    """Refuse GPS records of unequal lengths and implausible recorded values."""
    if (
        not (gps_raw[0].size == gps_raw[1].size == gps_raw[2].size)
        or not gps_raw[0].size
    ):
        raise ValueError(
            f"{gps_file}: timeGps, Lo_m and La_m must have the same length (>= 1); "
            f"got {[v.size for v in gps_raw]}"
        )
    _check_bound(raw_time, _MAX_TIME, dr_file, "a time stamp (ms)")
    _check_bound(gps_raw[0], _MAX_TIME, gps_file, "a GPS time stamp (ms)")
    _check_increasing(raw_time, dr_file, "time stamps")
    _check_increasing(gps_raw[0], gps_file, "GPS time stamps timeGps")
    _check_bound(speed, _MAX_SPEED, dr_file, "a speed (m/s)")
    _check_bound(steering, _MAX_STEERING, dr_file, "a steering angle (rad)")
    _check_bound(gps_raw[1], _MAX_COORDINATE, gps_file, "a GPS coordinate Lo_m (m)")
    _check_bound(gps_raw[2], _MAX_COORDINATE, gps_file, "a GPS coordinate La_m (m)")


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

    Raises
    ------
    TypeError
        When ``path`` is not a str or path-like, or ``speed_correction`` is not a
        bool.
    FileNotFoundError
        When the folder or one of its two files is missing.
    ValueError
        When ``path`` is an empty string or a file, or a data file is a
        directory; and naming the file, see Notes.

    Notes
    -----
    Times are shifted so that the first dead-reckoning row is at 0 s. A fix is
    at most half a 40 Hz period (12.5 ms) from its row. Two fixes nearest the
    same row keep the later one. The GPS failed at times: there are jumps and
    41 gaps longer than 5 s.

    The loader verifies what it reads and raises a ``ValueError`` naming the
    file for an empty, truncated or unreadable file, a MAT-file header that
    declares more bytes than the file holds or a compressed variable that
    inflates beyond its declared size (both refused before the file is
    loaded), a missing, non-numeric, complex or matrix-shaped variable (named),
    variables of different lengths, NaN or infinite values, non-increasing time
    stamps (dead reckoning or GPS), no GPS fix inside the drive's time span
    (both spans named), and implausible values: speeds above 50 m/s, steering
    angles above 1 rad, GPS coordinates beyond 100 km, time stamps beyond
    1e15 ms. The variables are copied: the loaded arrays are never modified.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_victoria_park
    >>> data = load_victoria_park("../shared/data/localization/victoria_park")  # doctest: +SKIP
    >>> data.X.shape  # doctest: +SKIP
    (61945, 5)
    """
    speed_correction = _check_bool(speed_correction, "speed_correction")
    from scipy.io import loadmat

    folder = data_folder(path, ["aa3_dr.mat", "aa3_gpsx.mat"])
    dr_file, gps_file = folder / "aa3_dr.mat", folder / "aa3_gpsx.mat"
    dr = _load_mat(loadmat, dr_file, ["time", "speed", "steering"])
    gps = _load_mat(loadmat, gps_file, ["timeGps", "Lo_m", "La_m"])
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
    _check_victoria_values(dr_file, gps_file, raw_time, speed, steering, gps_raw)
    t0 = float(raw_time[0])
    time = (raw_time - t0) / 1000.0
    wheelbase, H, a, b = 2.83, 0.76, 0.95, 0.5
    u = speed / (1.0 - np.tan(steering) * H / wheelbase) if speed_correction else speed
    dt = np.r_[0.0, np.diff(time)]
    controls = np.c_[u, steering, dt]
    _check_finite_controls(controls, dr_file)

    gps_time = (gps_raw[0] - t0) / 1000.0
    fixes = np.c_[gps_raw[1], gps_raw[2]]
    # fixes outside the dead-reckoning span (farther than half a period) are dropped
    nearest = _nearest_rows(time, gps_time)
    kept = nearest >= 0
    if not np.any(kept):
        raise ValueError(
            f"{gps_file}: no GPS fix falls inside the drive: timeGps spans "
            f"[{gps_raw[0][0]:.6g}, {gps_raw[0][-1]:.6g}] ms, the dead-reckoning "
            f"time of {dr_file} spans [{raw_time[0]:.6g}, {raw_time[-1]:.6g}] ms "
            "(another recording, or times in other units)"
        )
    obs = np.full((len(time), 2), np.nan)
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


# --------------------------------------------------------------------------- #
# TUC Labyrinth                                                                #
# --------------------------------------------------------------------------- #

_INTEGER = re.compile(r"[+-]?[0-9]{1,19}")


def _records(file, tag, n_fields, text=None):
    """The first ``n_fields`` fields of every ``tag`` line, with line numbers."""
    rows, lines = [], []
    text = _text(file) if text is None else text
    for number, line in enumerate(text.splitlines(), start=1):
        fields = line.split()
        if not fields or fields[0] != tag:
            continue
        if len(fields) < 1 + n_fields:
            raise ValueError(
                f"{file} line {number}: a {tag} record needs {n_fields} "
                f"numbers, got {line.strip()[:100]!r}"
            )
        rows.append(fields[1 : 1 + n_fields])
        lines.append(number)
    return rows, lines


def _float_records(file, tag, rows, lines, columns):
    """The ``columns`` of ``tag`` records as a finite float array."""
    values = np.empty((len(rows), len(columns)))
    for k, (row, number) in enumerate(zip(rows, lines)):
        try:
            values[k] = [float(row[j]) for j in columns]
        except ValueError:
            raise ValueError(
                f"{file} line {number}: a {tag} record needs numbers, got "
                f"{' '.join(row)[:100]!r}"
            ) from None
    if not np.all(np.isfinite(values)):
        bad = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0])
        raise ValueError(
            f"{file}: {tag} record {bad + 1} holds NaN or infinity; the file is damaged"
        )
    return values


def _parse_label(text):
    """The integer written in ``text``, exactly (never through a float), or None."""
    if _INTEGER.fullmatch(text):
        value = int(text)
    else:
        try:
            value = Decimal(text)
        except InvalidOperation:
            return None
        if not value.is_finite() or value != value.to_integral_value():
            return None
        if value.adjusted() > 18:  # beyond int64: no need to build the integer
            return None
        value = int(value)
    return value if -(2**63) <= value < 2**63 else None


def _label_records(file, tag, rows, lines, column, what):
    """Column ``column`` of ``tag`` records as exact int64 labels."""
    labels = []
    for row, number in zip(rows, lines):
        value = _parse_label(row[column])
        if value is None:
            raise ValueError(
                f"{file} line {number}: the {what} {row[column][:40]!r} of a {tag} "
                "record is not an integer label (or not within the int64 range)"
            )
        labels.append(value)
    return np.array(labels, dtype=np.int64)


def _beacons(file, ranges, anchor_ids):
    """Anchor ids and positions; every record of an anchor at the same position."""
    beacon_ids, first, anchor = np.unique(
        anchor_ids, return_index=True, return_inverse=True
    )
    beacons = ranges[first, 3:5]
    moved = np.any(np.abs(ranges[:, 3:5] - beacons[anchor]) > 1e-9, axis=1)
    if np.any(moved):
        k = int(np.flatnonzero(moved)[0])
        j = int(first[anchor[k]])
        raise ValueError(
            f"{file}: anchor {anchor_ids[k]} is at ({ranges[k, 3]:g}, "
            f"{ranges[k, 4]:g}) in range2 record {k + 1} but at ({ranges[j, 3]:g}, "
            f"{ranges[j, 4]:g}) in record {j + 1}; the file is damaged"
        )
    return beacon_ids, beacons, anchor


def _wheel_distance(file, odom):
    distance = odom[:, 4]
    low, high = _WHEEL_DISTANCE_RANGE
    bad = ~((distance >= low) & (distance <= high))
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{file}: odom2diff record {k + 1} has a wheel distance of "
            f"{distance[k]:.6g} m, outside the plausible [{low:g}, {high:g}] m "
            "(zero, negative, denormal or huge values give infinite or absurd "
            "turn rates); the file is damaged"
        )
    if np.any(distance != distance[0]):
        k = int(np.flatnonzero(distance != distance[0])[0])
        raise ValueError(
            f"{file}: the odom2diff wheel distance is {distance[0]:.6g} m in record "
            f"1 but {distance[k]:.6g} m in record {k + 1}; a robot's wheel "
            "distance is a constant"
        )
    return float(distance[0])


def _read_tuc_records(input_file, gt_file):
    """The range2, odom2diff and point2 records of the Labyrinth files, parsed."""
    text = _text(input_file)
    range_rows, range_lines = _records(input_file, "range2", 6, text)
    odom_rows, odom_lines = _records(input_file, "odom2diff", 5, text)
    truth_rows, truth_lines = _records(gt_file, "point2", 3)
    for file, tag, rows in (
        (input_file, "range2", range_rows),
        (input_file, "odom2diff", odom_rows),
        (gt_file, "point2", truth_rows),
    ):
        if len(rows) == 0:
            raise ValueError(f"{file} holds no {tag} record; the file is damaged")
    ranges = _float_records(input_file, "range2", range_rows, range_lines, range(5))
    anchor_ids = _label_records(
        input_file, "range2", range_rows, range_lines, 5, "anchor id"
    )
    odom = _float_records(input_file, "odom2diff", odom_rows, odom_lines, range(5))
    truth = _float_records(gt_file, "point2", truth_rows, truth_lines, range(3))
    if len(odom) != len(truth):
        raise ValueError(
            f"{input_file} has {len(odom)} odom2diff records but {gt_file} has "
            f"{len(truth)} point2 rows (one each per time stamp): a file is truncated"
        )
    return ranges, anchor_ids, odom, truth


def _check_tuc_values(input_file, gt_file, ranges, odom, truth):
    """Refuse implausible time stamps, positions, speeds, ranges and variances."""
    _check_bound(truth[:, 0], _MAX_TIME, gt_file, "a point2 time stamp (s)")
    _check_increasing(truth[:, 0], gt_file, "point2 time stamps")
    _check_bound(truth[:, 1:3], _MAX_COORDINATE, gt_file, "a position (m)")
    _check_bound(odom[:, 1:3], _MAX_SPEED, input_file, "a wheel speed (m/s)")
    if not np.all((ranges[:, 1] >= 0) & (ranges[:, 1] <= _MAX_RANGE)):
        i = int(np.flatnonzero((ranges[:, 1] < 0) | (ranges[:, 1] > _MAX_RANGE))[0])
        raise ValueError(
            f"{input_file}: range2 record {i + 1} has range {ranges[i, 1]:.6g} m, "
            f"outside the plausible [0, {_MAX_RANGE:g}]; the file is damaged"
        )
    variance = ranges[:, 2]
    bad = ~((variance >= _TINY) & (variance <= _MAX_RANGE**2))
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{input_file}: range2 record {i + 1} has a variance of "
            f"{variance[i]:.6g} m^2, not a positive normal number up to "
            f"{_MAX_RANGE**2:g} (a variance <= 0 or denormal); the file is damaged"
        )
    _check_bound(ranges[:, 3:5], _MAX_COORDINATE, input_file, "an anchor position (m)")


def _ground_truth_rows(time, t, tag, input_file, gt_file):
    """The ground-truth row of each sensor time stamp ``t``, one record per row."""
    idx = np.clip(np.searchsorted(time, t), 0, len(time) - 1)
    prev = np.clip(idx - 1, 0, len(time) - 1)
    idx = np.where(np.abs(time[prev] - t) < np.abs(time[idx] - t), prev, idx)
    if np.max(np.abs(time[idx] - t)) > 1e-6:
        raise ValueError(
            f"the sensor time stamps of {input_file} do not match the ground "
            f"truth ones of {gt_file}: a file is truncated or damaged"
        )
    counts = np.bincount(idx, minlength=len(time))
    if np.any(counts > 1):
        row = int(np.flatnonzero(counts > 1)[0])
        raise ValueError(
            f"{input_file}: two {tag} records have the time stamp "
            f"{time[row]:.6g} s of ground-truth row {row + 1}; the file is "
            "damaged"
        )
    return idx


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
        ranged; ``beacons`` (4, 2) anchor positions (m); ``beacon_ids`` (int64
        labels); ``wheel_speeds`` (n, 2) right and left (m/s);
        ``wheel_distance`` (m); ``controls`` (n, 3) unicycle ``(u, omega, dt)``
        with ``u = (v_r + v_l) / 2`` and ``omega = (v_r - v_l) / wheel_distance``;
        ``positions`` (n, 2) ground truth; ``X`` (n, 7)
        ``[r_1, r_2, r_3, r_4, u, eta, dt]``; ``feature_names``; ``DESCR``.

    Raises
    ------
    TypeError
        When ``path`` is not a str or path-like.
    FileNotFoundError
        When the folder or one of its two files is missing.
    ValueError
        When ``path`` is an empty string or a file, or a data file is a
        directory; and naming the file, see Notes.

    Notes
    -----
    The odometry reported at a row's time stamp drives the state from the
    previous row to that row.

    The loader verifies what it reads and raises a ``ValueError`` naming the
    file for an empty or non-text file, a record with too few numbers (a
    truncated line), a missing record type, NaN or infinite values, an anchor
    id that is not an integer (ids are exact labels), an anchor at two
    positions, a number of odometry records other than the number of
    ground-truth rows (a truncated file), sensor time stamps without a
    ground-truth row or two records of one sensor at the same row,
    non-increasing time stamps, and implausible values: wheel speeds above
    50 m/s, ranges outside [0, 10 km], positions beyond 100 km, time stamps
    beyond 1e15 s, range variances that are not positive normal numbers
    (zero, negative, denormal) or above (10 km)^2, wheel distances outside
    [1 mm, 10 m] (zero, negative, denormal) or that differ between records, and
    controls that would not be finite.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_tuc_labyrinth
    >>> data = load_tuc_labyrinth("../shared/data/localization/tuc_labyrinth_uwb")  # doctest: +SKIP
    >>> data.X.shape  # doctest: +SKIP
    (233, 7)
    """
    folder = data_folder(path, ["Indoor_UWB_Input.txt", "Indoor_UWB_GT.txt"])
    input_file, gt_file = folder / "Indoor_UWB_Input.txt", folder / "Indoor_UWB_GT.txt"
    ranges, anchor_ids, odom, truth = _read_tuc_records(input_file, gt_file)
    _check_tuc_values(input_file, gt_file, ranges, odom, truth)
    wheel_distance = _wheel_distance(input_file, odom)

    # one row per ground-truth time stamp; sensors matched by time stamp
    time = truth[:, 0]
    files = (input_file, gt_file)
    beacon_ids, beacons, anchor = _beacons(input_file, ranges, anchor_ids)
    r_rows = _ground_truth_rows(time, ranges[:, 0], "range2", *files)
    R = np.full((len(time), len(beacon_ids)), np.nan)
    R[r_rows, anchor] = ranges[:, 1]
    range_variance = np.full(len(time), np.nan)
    range_variance[r_rows] = ranges[:, 2]
    anchor_of_row = np.full(len(time), -1)
    anchor_of_row[r_rows] = anchor

    o_rows = _ground_truth_rows(time, odom[:, 0], "odom2diff", *files)
    wheel_speeds = np.zeros((len(time), 2))
    wheel_speeds[o_rows] = odom[:, 1:3]
    u = wheel_speeds.mean(axis=1)
    omega = (wheel_speeds[:, 0] - wheel_speeds[:, 1]) / wheel_distance
    controls = np.c_[u, omega, np.r_[0.0, np.diff(time)]]
    _check_finite_controls(controls, input_file)
    names = [f"r_{int(i)}" for i in beacon_ids] + ["u", "eta", "dt"]
    return Bunch(
        time=time,
        ranges=R,
        range_variance=range_variance,
        anchor=anchor_of_row,
        beacons=beacons,
        beacon_ids=beacon_ids,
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
