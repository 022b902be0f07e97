"""Loaders for the real abdominal-aortic-aneurysm data (dissertation chapter 5).

* :func:`load_aneurysm_screening`: the Chichester (UK) AAA ultrasound screening
  trial (R package ``msm``, data set ``aneur``), the full 838-patient table and the
  113-patient subset with at least three scans of 30 mm or more.
* :func:`load_vmtk_aorta`: a CT-derived abdominal aorta from ``vmtk-test-data``:
  the surface (STL, through trimesh), vmtk's centerline with its maximum
  inscribed sphere radii (``.vtp``, parsed here without vtk by ``read_vtp``)
  and those diameters resampled at 221 arclength samples per branch.

The data are never shipped with the package: every loader takes the folder.
Every file is checked before it is parsed: its size against what the published
file can take, every size a header declares against the counts the file
declares and against the bytes present, and every compressed block is inflated
with a bound, so a damaged or hostile file is refused with a ``ValueError`` that
names it before any large allocation.
"""

import base64
import binascii
import csv
import io
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from decimal import Decimal, InvalidOperation
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch

from ..utils._memory import check_memory
from ._files import data_folder, path_text, regular_file

__all__ = ["load_aneurysm_screening", "load_vmtk_aorta"]

_SCREENING_FULL = "aneur.csv"
_SCREENING_SUBSET = "aneur_aaa_subset_ge30mm_ge3scans.csv"
_AORTA_SURFACE = "aorta-surface.stl"
_AORTA_CENTERLINE = "aorta-centerline.vtp"
_AORTA_DIAMETERS = "aorta_centerline_MISdiameter_221.csv"

# --------------------------------------------------------------------------- #
# Paths and files                                                              #
# --------------------------------------------------------------------------- #


def _file_size(file, max_bytes, what):
    """The size of ``file``; a ValueError naming it when empty or above ``max_bytes``."""
    size = file.stat().st_size
    if size == 0:
        raise ValueError(f"{file} is empty.")
    if size > max_bytes:
        raise ValueError(
            f"{file} has {size} bytes, more than {what} can take ({max_bytes} "
            "bytes): not the expected file."
        )
    return size


# --------------------------------------------------------------------------- #
# CSV tables                                                                   #
# --------------------------------------------------------------------------- #

# bytes per CSV row beyond which a file of a known row count cannot be the
# published one (those rows take under 120 bytes)
_MAX_CSV_ROW_BYTES = 1024
_INTEGER = re.compile(r"\s*[+-]?[0-9]{1,19}\s*")
_INT64 = (-(2**63), 2**63 - 1)
_MAX_EXACT_LABEL = 2**53  # float64 holds every integer up to this magnitude


def _float_column(file, name, cells, lines):
    try:
        values = np.array(cells, dtype=np.float64)
    except ValueError:
        for cell, line in zip(cells, lines):
            try:
                float(cell)
            except ValueError:
                raise ValueError(
                    f"{file}: column {name!r}, line {line}: {cell!r} is not a "
                    "number (a non-numeric value)."
                ) from None
        raise
    bad = ~np.isfinite(values)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{file}: column {name!r}, line {lines[k]}: {cells[k]!r} is NaN or "
            "infinite."
        )
    return values


def _parse_integer(cell):
    """The integer written in ``cell``, exactly (never through a float), or None.

    Integer-valued decimals such as ``685.0`` or ``1e3`` are read exactly too; a
    value beyond 19 digits comes back as an integer outside the int64 range.
    """
    if _INTEGER.fullmatch(cell):
        return int(cell)
    try:
        value = Decimal(cell.strip())
    except InvalidOperation:
        return None
    if not value.is_finite() or value != value.to_integral_value():
        return None
    if value.adjusted() > 18:
        return 2**63 if value > 0 else -(2**63) - 1
    return int(value)


def _integer_column(file, name, cells, lines):
    values = []
    for cell, line in zip(cells, lines):
        value = _parse_integer(cell)
        if value is None:
            raise ValueError(
                f"{file}: column {name!r}, line {line}: {cell!r} is not an "
                f"integer; {name} holds integer labels or codes."
            )
        if not _INT64[0] <= value <= _INT64[1]:
            raise ValueError(
                f"{file}: column {name!r}, line {line}: {cell.strip()[:40]!r} does "
                "not fit in a 64-bit integer."
            )
        values.append(value)
    return np.array(values, dtype=np.int64)


def _read_csv_rows(file, n_rows):
    """Header, data rows and their line numbers of a CSV text file."""
    max_bytes = None if n_rows is None else (n_rows + 1) * _MAX_CSV_ROW_BYTES
    size = _file_size(
        file, max_bytes or float("inf"), f"a CSV of {n_rows} rows" if n_rows else ""
    )
    check_memory(16.0 * size, f"parsing {file} ({size} bytes)")
    try:
        text = file.read_bytes().decode("utf-8")
        reader = csv.reader(io.StringIO(text, newline=""))
        header = next(reader, None)
        rows, lines = [], []
        for row in reader:
            if not row:
                continue
            rows.append(row)
            lines.append(reader.line_num)
            if n_rows is not None and len(rows) > n_rows:
                raise ValueError(
                    f"{file} has more than {n_rows} data rows; the published file "
                    f"has {n_rows} (another version of the data)."
                )
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{file} is not a readable CSV text file: {exc}.") from exc
    return header, rows, lines


def _read_csv_columns(file, required=(), n_rows=None, integer=()):
    """Columns of a numeric CSV with a header row.

    Columns named in ``integer`` are parsed as exact int64 labels or codes (a
    non-integer such as 1.5 is refused, never truncated), the others as floats.
    Every failure is a ValueError that names the file: empty, oversized,
    unreadable (binary) or header-only files, missing or repeated columns,
    ragged (truncated) rows, non-numeric or non-integer values (with their
    column and line), non-finite values, and a row count other than ``n_rows``
    when given.
    """
    header, rows, lines = _read_csv_rows(file, n_rows)
    if header is None:
        raise ValueError(f"{file} is empty.")
    header = [name.strip() for name in header]
    repeated = sorted({name for name in header if header.count(name) > 1})
    if repeated:
        raise ValueError(f"{file} has the column(s) {', '.join(repeated)} twice.")
    missing = [name for name in required if name not in header]
    if missing:
        raise ValueError(
            f"{file} lacks the column(s) {', '.join(missing)} (header: {header})."
        )
    if not rows:
        raise ValueError(f"{file} has a header but no data rows.")
    ragged = [k for k, row in enumerate(rows) if len(row) != len(header)]
    if ragged:
        raise ValueError(
            f"{file}: data row {ragged[0] + 1} (line {lines[ragged[0]]}) has "
            f"{len(rows[ragged[0]])} field(s) for {len(header)} columns (a "
            "truncated or damaged file)."
        )
    columns = {}
    for j, name in enumerate(header):
        parse = _integer_column if name in integer else _float_column
        columns[name] = parse(file, name, [row[j] for row in rows], lines)
    if n_rows is not None and len(rows) != n_rows:
        raise ValueError(
            f"{file} has {len(rows)} data rows; the published file has {n_rows} "
            "(a truncated file, or another version of the data)."
        )
    return columns


def _check_range(file, name, values, low, high, what):
    bad = (values < low) | (values > high)
    if np.any(bad):
        raise ValueError(
            f"{file}: column {name!r} has {int(bad.sum())} value(s) outside the "
            f"plausible range of {what} [{low:g}, {high:g}] (first: "
            f"{values[bad][0]:g}); the file is damaged."
        )


def _check_millimetres(file, name, values, low, high, what, convert):
    """Refuse lengths outside the plausible ``[low, high]`` mm.

    When every value lies below ``low`` and the values times 1000 fit the range,
    the message says that the file seems to be in metres and how to convert it.
    """
    lo, hi = float(np.min(values)), float(np.max(values))
    if low <= lo and hi <= high:
        return
    if hi < low and low <= 1000.0 * lo and 1000.0 * hi <= high:
        raise ValueError(
            f"{file}: {name} lies in [{lo:.4g}, {hi:.4g}], but {what} in "
            f"millimetres lie in [{low:g}, {high:g}]: the file seems to be in "
            f"metres; multiply {convert} by 1000 to convert it to millimetres."
        )
    bad = (values < low) | (values > high)
    raise ValueError(
        f"{file}: {name} has {int(np.sum(bad))} value(s) outside the plausible "
        f"range of {what} [{low:g}, {high:g}] mm (first: {values[bad][0]:g}); the "
        "file is damaged or not in millimetres."
    )


# --------------------------------------------------------------------------- #
# Chichester screening trial                                                  #
# --------------------------------------------------------------------------- #

# plausible ranges: a maximum aortic diameter in mm, a screened man's age in years
_DIAMETER_RANGE = (0.0, 200.0)
_MIN_RECORDED_DIAMETER = 1.0  # mm; 0 codes a missing measurement
_AGE_RANGE = (40.0, 110.0)
_SCREENING_COLUMNS = ("ptnum", "age", "diam", "state")
_SCREENING_INTEGER = ("ptnum", "state")
_SCREENING_ROWS = {_SCREENING_FULL: 4337, _SCREENING_SUBSET: 788}
_SUBSET_RANGES = {
    "t": (0.0, _AGE_RANGE[1] - _AGE_RANGE[0], "years since the first scan"),
    "d0": (30.0, _DIAMETER_RANGE[1], "first diameters of 30 mm or more (mm)"),
}


def _check_screening_diameters(file, diam):
    _check_range(file, "diam", diam, *_DIAMETER_RANGE, "diameters (mm)")
    recorded = diam[diam > 0]
    if recorded.size and np.max(recorded) < _MIN_RECORDED_DIAMETER:
        raise ValueError(
            f"{file}: column 'diam' lies in [{recorded.min():.4g}, "
            f"{recorded.max():.4g}], but ultrasound diameters are in millimetres "
            "(up to 200 mm): the file seems to be in metres; multiply the diam "
            "column by 1000 to convert it to millimetres."
        )
    tiny = recorded < _MIN_RECORDED_DIAMETER
    if np.any(tiny):
        raise ValueError(
            f"{file}: column 'diam' has {int(tiny.sum())} value(s) between 0 and "
            f"{_MIN_RECORDED_DIAMETER:g} mm (first: {recorded[tiny][0]:g}): not a "
            "measured diameter (0 codes a missing one); the file is damaged."
        )


def _check_unique_scans(file, table):
    """Refuse two rows of the same patient at the same age."""
    order = np.lexsort((table["age"], table["ptnum"]))
    patient, age = table["ptnum"][order], table["age"][order]
    same = (patient[1:] == patient[:-1]) & (age[1:] == age[:-1])
    if np.any(same):
        k = int(np.flatnonzero(same)[0])
        rows = sorted((int(order[k]) + 1, int(order[k + 1]) + 1))
        raise ValueError(
            f"{file}: patient {patient[k]} has two rows at age {age[k]:g} (data "
            f"rows {rows[0]} and {rows[1]}); the file is damaged."
        )


def _check_exact_labels(file, patient):
    """Refuse patient ids that the float64 ``data[:, 0]`` cannot hold exactly."""
    bad = (patient > _MAX_EXACT_LABEL) | (patient < -_MAX_EXACT_LABEL)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        raise ValueError(
            f"{file}: column 'ptnum', data row {k + 1}: the patient id {patient[k]} "
            "exceeds 2**53 in magnitude, beyond the integers that the float64 "
            "data[:, 0] holds exactly (distinct ids such as 2**60 and 2**60 + 1 "
            "would merge); renumber the patients."
        )


def _read_screening(file, extra=()):
    table = _read_csv_columns(
        file,
        _SCREENING_COLUMNS + tuple(extra),
        _SCREENING_ROWS[file.name],
        integer=_SCREENING_INTEGER,
    )
    _check_screening_diameters(file, table["diam"])
    _check_range(file, "age", table["age"], *_AGE_RANGE, "ages (years)")
    _check_range(file, "state", table["state"], 1, 4, "msm states")
    for name in extra:
        _check_range(file, name, table[name], *_SUBSET_RANGES[name])
    _check_unique_scans(file, table)
    _check_exact_labels(file, table["ptnum"])
    return table


def load_aneurysm_screening(path):
    """Load the Chichester AAA screening data (``msm::aneur``).

    Parameters
    ----------
    path : str or os.PathLike
        Folder holding ``aneur.csv`` and ``aneur_aaa_subset_ge30mm_ge3scans.csv``
        (``shared/data/aaa/msm_aneur`` in this project).

    Returns
    -------
    data : :class:`~sklearn.utils.Bunch`
        The 113-patient subset (788 scans) with:

        - ``data``: ndarray of shape (788, 2), ``[patient, t]`` (years since the
          patient's first scan of 30 mm or more), ready for
          :class:`~sklearn_predmodels.linear_model.MixedEffectsGrowth`;
        - ``target``: ndarray of shape (788,), the maximum diameter in mm;
        - ``patient`` (int64 labels), ``t``, ``age`` (years), ``diameter`` (mm),
          ``state`` (int64, 1-4), ``d0`` (first diameter of 30 mm or more):
          per-scan arrays;
        - ``feature_names`` ``["patient", "t"]``, ``target_names`` ``["diameter_mm"]``;
        - ``full``: a Bunch of the whole trial (838 men, 4,337 rows recorded,
          4,327 after dropping the 10 missing diameters) with ``patient``,
          ``age``, ``diameter``, ``state``, ``artificial`` (bool, the first row of
          every patient, see Notes), ``data`` (``[patient, age]``), ``target``
          (the diameters) and ``n_missing_diameter`` (10: the rows dropped);
        - ``DESCR``.

    Raises
    ------
    TypeError
        When ``path`` is not a str or os.PathLike.
    FileNotFoundError
        When the folder or one of its two files is missing.
    ValueError
        When ``path`` is an empty string or a file, or a data file is a
        directory; and naming the file, when a file is empty, larger than the
        published file can be, not text, header-only, lacks or repeats a column
        (named), has a ragged (truncated) or non-numeric row, another row count
        than the published file (4,337 and 788), a ``ptnum`` or ``state`` that is
        not an integer (column and line named; never truncated), a patient id
        beyond 2**53 in magnitude (``data[:, 0]`` could not hold it exactly),
        two rows of one patient at the same age, or implausible values: diameters outside
        [0, 200] mm or recorded ones below 1 mm (a file in metres is named as
        such), ages outside [40, 110] years, states outside 1-4, ``t`` outside
        [0, 70] years, ``d0`` outside [30, 200] mm.

    Notes
    -----
    Diameters are in millimetres. Rows are sorted by patient then time. Patient
    ids are labels, read as exact integers (never through a float): ``patient``
    holds them as int64 and ``data[:, 0]`` equals it exactly. In the whole trial,
    ``diam == 0`` codes a missing measurement (10 rows): those rows are dropped
    from ``full`` and counted in ``full.n_missing_diameter``. Every patient has
    an artificial first row at age 60 (29 mm, flagged by ``full.artificial``);
    29 mm codes "under 30 mm", and a few values (2, 13 mm) are implausible but
    kept as recorded.

    References
    ----------
    Jackson, Sharples, Thompson, Duffy and Couto (2003), "Multistate Markov models
    for disease progression with classification error", JRSS D 52(2); Couto et al.
    (2002). Data from the R package msm 1.8.2.

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_aneurysm_screening
    >>> data = load_aneurysm_screening("../shared/data/aaa/msm_aneur")  # doctest: +SKIP
    >>> data.data.shape, len(set(data.patient))  # doctest: +SKIP
    ((788, 2), 113)
    >>> data.full.target.shape, data.full.n_missing_diameter  # doctest: +SKIP
    ((4327,), 10)
    """
    folder = data_folder(path, [_SCREENING_FULL, _SCREENING_SUBSET])
    sub = _read_screening(folder / _SCREENING_SUBSET, extra=("t", "d0"))
    order = np.lexsort((sub["t"], sub["ptnum"]))
    sub = {name: values[order] for name, values in sub.items()}
    full = _read_screening(folder / _SCREENING_FULL)
    order = np.lexsort((full["age"], full["ptnum"]))
    full = {name: values[order] for name, values in full.items()}
    first = np.r_[True, full["ptnum"][1:] != full["ptnum"][:-1]]
    artificial = first & (full["age"] == 60.0)
    recorded = full["diam"] > 0  # diam == 0 codes a missing measurement
    full = {name: values[recorded] for name, values in full.items()}
    patient = sub["ptnum"]
    full_patient = full["ptnum"]
    return Bunch(
        data=np.column_stack([patient.astype(np.float64), sub["t"]]),
        target=sub["diam"].copy(),
        patient=patient,
        t=sub["t"],
        age=sub["age"],
        diameter=sub["diam"],
        state=sub["state"],
        d0=sub["d0"],
        feature_names=["patient", "t"],
        target_names=["diameter_mm"],
        full=Bunch(
            patient=full_patient,
            age=full["age"],
            diameter=full["diam"],
            state=full["state"],
            artificial=artificial[recorded],
            data=np.column_stack([full_patient.astype(np.float64), full["age"]]),
            target=full["diam"].copy(),
            n_missing_diameter=int(np.sum(~recorded)),
        ),
        DESCR=(
            "Chichester AAA screening trial (msm::aneur): 113 men with at least 3 "
            "scans of 30 mm or more, 788 ultrasound maximum diameters (mm); t in "
            "years since the first such scan. full: all 838 men, 4,327 recorded "
            "diameters (10 missing ones, coded 0, dropped)."
        ),
    )


# --------------------------------------------------------------------------- #
# VTK XML PolyData (.vtp) without vtk                                          #
# --------------------------------------------------------------------------- #

_VTK_TYPES = {
    "Int8": "<i1",
    "UInt8": "<u1",
    "Int16": "<i2",
    "UInt16": "<u2",
    "Int32": "<i4",
    "UInt32": "<u4",
    "Int64": "<i8",
    "UInt64": "<u8",
    "Float32": "<f4",
    "Float64": "<f8",
}
_VTK_HEADER_TYPES = {"UInt32": ("I", 4), "UInt64": ("Q", 8)}
_VTK_ZLIB = "vtkZLibDataCompressor"
_VTK_CELL_TAGS = ("Verts", "Lines", "Strips", "Polys")
_MAX_COMPONENTS = 1024
_COUNT = re.compile(r"\s*\+?[0-9]{1,19}\s*")


def _b64_chars(n_bytes):
    """Number of base64 characters that encode ``n_bytes`` bytes."""
    return 4 * (-(-n_bytes // 3))


def _count_attribute(node, attribute, label, default=None):
    """A non-negative integer attribute of an XML element."""
    text = node.get(attribute)
    if text is None:
        if default is None:
            raise ValueError(f"{label} lacks the attribute {attribute}.")
        return default
    if not _COUNT.fullmatch(text):
        raise ValueError(
            f"{label}: {attribute}={text[:40]!r} is not a non-negative integer."
        )
    return int(text)


def _block_layout(header, n_bytes, label):
    """Validate a compressed array's ``[n_blocks, block_size, last_size]`` header.

    The sizes it declares must add up to exactly ``n_bytes``, the bytes that the
    element counts declared in the file need. Returns ``(n_blocks, block_size,
    last)``, ``last`` the uncompressed size of the last block.
    """
    n_blocks, block_size, last_size = header
    if n_blocks == 0:
        declared = 0
    else:
        declared = (n_blocks - 1) * block_size + (last_size or block_size)
    if n_bytes == 0 and n_blocks == 0:
        return 0, block_size, 0
    needed = -(-n_bytes // block_size) if block_size else None
    last = n_bytes - (n_blocks - 1) * block_size
    valid = (
        n_bytes > 0
        and needed == n_blocks
        and last_size <= block_size
        and (last_size == last or (last_size == 0 and last == block_size))
    )
    if not valid:
        raise ValueError(
            f"{label}: its compressed header declares {n_blocks} block(s) of "
            f"{block_size} bytes (last block {last_size}), {declared} bytes in "
            f"all, but the element counts declared in the file need {n_bytes} "
            "bytes: a damaged or hostile file, refused before decompressing."
        )
    return n_blocks, block_size, last


def _inflate(payload, compressed_sizes, layout, n_bytes, label):
    """Inflate zlib blocks into a buffer of ``n_bytes``, each bounded by its size.

    A block is never inflated beyond the size its header declares, so a lying
    header cannot make the output grow: it is refused instead.
    """
    n_blocks, block_size, last = layout
    out = bytearray(n_bytes)
    start = position = 0
    for k, size in enumerate(compressed_sizes):
        want = block_size if k < n_blocks - 1 else last
        block = payload[start : start + size]
        start += size
        inflater = zlib.decompressobj()
        try:
            chunk = inflater.decompress(block, want)
            # at most one byte more: enough to tell a block that inflates beyond
            # its declared size, and to read the stream's end after the last byte
            extra = (
                b""
                if inflater.eof
                else inflater.decompress(inflater.unconsumed_tail, 1)
            )
        except zlib.error as exc:
            raise ValueError(
                f"{label}: compressed block {k} is not valid zlib data ({exc}); the "
                "file is damaged."
            ) from None
        if extra:
            raise ValueError(
                f"{label}: compressed block {k} inflates to more than the {want} "
                "bytes its header declares (a damaged file or a zlib bomb); "
                "refused."
            )
        if not inflater.eof:
            raise ValueError(
                f"{label}: compressed block {k} is truncated; the file is damaged."
            )
        if len(chunk) != want:
            raise ValueError(
                f"{label}: compressed block {k} inflates to {len(chunk)} bytes "
                f"where its header declares {want}; the file is damaged."
            )
        if inflater.unused_data:
            raise ValueError(
                f"{label}: compressed block {k} is followed by "
                f"{len(inflater.unused_data)} bytes beyond its zlib stream; the "
                "file is damaged."
            )
        out[position : position + want] = chunk
        position += want
    return out


def _truncated(label, needed, present):
    return ValueError(
        f"{label}: the data need {needed} bytes, only {present} are present (a "
        "truncated or damaged file)."
    )


def _check_uncompressed(declared, n_bytes, label):
    if declared != n_bytes:
        raise ValueError(
            f"{label}: its header declares {declared} bytes, but the element "
            f"counts declared in the file need {n_bytes} bytes; the file is "
            "damaged."
        )


def _base64_payload(text, start, ctx, n_bytes, label):
    """The bytes of a base64 array that begins at character ``start`` of ``text``.

    Header and data may be encoded together or separately (VTK pads a separately
    encoded header, so it ends a base64 block); both are read, as meshio does.
    Only what the validated header announces is decoded.
    """
    code, hsize = ctx.header

    def decode(begin, n_chars):
        if len(text) < begin + n_chars:
            raise _truncated(
                label,
                (begin + n_chars - start) * 3 // 4,
                max(len(text) - start, 0) * 3 // 4,
            )
        try:
            return base64.b64decode(text[begin : begin + n_chars], validate=True)
        except binascii.Error as exc:
            raise ValueError(f"{label}: invalid base64 data ({exc}).") from None

    def data(header_bytes, n_data):
        """The ``n_data`` bytes that follow a header of ``header_bytes`` bytes."""
        header_chars = _b64_chars(header_bytes)
        if len(text) >= start + header_chars and text[start + header_chars - 1] == "=":
            available = (len(text) - start - header_chars) * 3 // 4
            if available < n_data:
                raise _truncated(label, n_data, available)
            return decode(start + header_chars, _b64_chars(n_data))[:n_data]
        available = (len(text) - start) * 3 // 4 - header_bytes
        if available < n_data:
            raise _truncated(label, n_data, max(available, 0))
        return decode(start, _b64_chars(header_bytes + n_data))[header_bytes:]

    if not ctx.compressed:
        (declared,) = struct.unpack(
            "<" + code, decode(start, _b64_chars(hsize))[:hsize]
        )
        _check_uncompressed(declared, n_bytes, label)
        return bytearray(data(hsize, n_bytes)[:n_bytes])
    first = struct.unpack(
        "<" + 3 * code, decode(start, _b64_chars(3 * hsize))[: 3 * hsize]
    )
    layout = _block_layout(first, n_bytes, label)
    n_blocks = layout[0]
    header_bytes = (3 + n_blocks) * hsize
    if (len(text) - start) * 3 // 4 < header_bytes:
        raise _truncated(label, header_bytes, (len(text) - start) * 3 // 4)
    header = decode(start, _b64_chars(header_bytes))[:header_bytes]
    sizes = struct.unpack("<" + n_blocks * code, header[3 * hsize :])
    payload = data(header_bytes, sum(sizes))
    return _inflate(payload, sizes, layout, n_bytes, label)


def _raw_payload(buffer, ctx, n_bytes, label):
    """The bytes of a raw appended array that begins at ``buffer[0]``."""
    code, hsize = ctx.header

    def take(begin, n):
        if len(buffer) < begin + n:
            raise _truncated(label, n, max(len(buffer) - begin, 0))
        return buffer[begin : begin + n]

    if not ctx.compressed:
        (declared,) = struct.unpack("<" + code, take(0, hsize))
        _check_uncompressed(declared, n_bytes, label)
        return bytearray(take(hsize, n_bytes))
    layout = _block_layout(
        struct.unpack("<" + 3 * code, take(0, 3 * hsize)), n_bytes, label
    )
    n_blocks = layout[0]
    header_bytes = (3 + n_blocks) * hsize
    sizes = struct.unpack("<" + n_blocks * code, take(3 * hsize, n_blocks * hsize))
    return _inflate(take(header_bytes, sum(sizes)), sizes, layout, n_bytes, label)


def _ascii_values(text, dtype, n_values, label):
    tokens = (text or "").split()
    if len(tokens) != n_values:
        raise ValueError(
            f"{label}: {len(tokens)} ascii values where the element counts "
            f"declared in the file need {n_values}; the file is damaged."
        )
    try:
        return np.array(tokens, dtype=dtype)
    except (ValueError, OverflowError) as exc:
        raise ValueError(f"{label}: unreadable ascii values ({exc}).") from None


def _data_array(ctx, node, n_tuples, label, n_components=None):
    """Decode one DataArray of ``n_tuples`` tuples (the count the file declares).

    Every size that a binary header declares must match what ``n_tuples`` and
    the array's type and NumberOfComponents need, before anything is decoded or
    inflated; the memory that size needs is checked against the memory budget.
    """
    vtk_type = node.get("type")
    if vtk_type not in _VTK_TYPES:
        raise ValueError(
            f"{label}: unsupported type {vtk_type!r} (supported: "
            f"{', '.join(_VTK_TYPES)})."
        )
    dtype = np.dtype(_VTK_TYPES[vtk_type])
    n_comp = _count_attribute(node, "NumberOfComponents", label, default=1)
    if not 1 <= n_comp <= _MAX_COMPONENTS:
        raise ValueError(
            f"{label}: NumberOfComponents={n_comp} is outside [1, {_MAX_COMPONENTS}]."
        )
    if n_components is not None and n_comp != n_components:
        raise ValueError(
            f"{label}: NumberOfComponents={n_comp}, {n_components} expected."
        )
    n_values = n_tuples * n_comp
    n_bytes = n_values * dtype.itemsize
    check_memory(
        float(n_bytes),
        f"{label} ({n_tuples} tuples of {n_comp} {vtk_type})",
        "the counts that the file declares need this memory",
    )
    fmt = node.get("format", "ascii")
    if fmt == "ascii":
        values = _ascii_values(node.text, dtype, n_values, label)
    elif fmt == "binary":
        text = "".join((node.text or "").split())
        values = np.frombuffer(_base64_payload(text, 0, ctx, n_bytes, label), dtype)
    elif fmt == "appended":
        if ctx.encoding is None:
            raise ValueError(f"{label}: format='appended' but no AppendedData.")
        offset = _count_attribute(node, "offset", label)
        if offset >= len(ctx.appended):
            raise ValueError(
                f"{label}: offset={offset} lies beyond the {len(ctx.appended)} "
                "bytes of AppendedData (a truncated or damaged file)."
            )
        if ctx.encoding == "base64":
            blob = _base64_payload(ctx.appended, offset, ctx, n_bytes, label)
        else:
            blob = _raw_payload(memoryview(ctx.appended)[offset:], ctx, n_bytes, label)
        values = np.frombuffer(blob, dtype)
    else:
        raise ValueError(f"{label}: unknown DataArray format {fmt!r}.")
    return values.reshape(n_tuples, n_comp) if n_comp > 1 else values


def _split_appended(file, content):
    """Cut the (not XML) AppendedData section out of a VTK file's bytes.

    Returns the remaining XML, the appended bytes (raw) or text (base64, without
    surrounding whitespace) and the encoding (None without such a section).
    """
    marker = content.find(b"<AppendedData")
    if marker < 0:
        return content, b"", None
    tag_end = content.find(b">", marker)
    if tag_end < 0:
        raise ValueError(f"{file}: the AppendedData tag is not closed (truncated).")
    match = re.search(rb'encoding\s*=\s*"([^"]*)"', content[marker:tag_end])
    encoding = match.group(1).decode("ascii", "replace") if match else "raw"
    if encoding not in ("raw", "base64"):
        raise ValueError(
            f"{file}: AppendedData encoding {encoding!r} (raw or base64 expected)."
        )
    start = content.find(b"_", tag_end)
    if start < 0 or content[tag_end + 1 : start].strip():
        raise ValueError(f"{file}: the AppendedData section lacks its leading '_'.")
    end = content.rfind(b"</AppendedData>")
    if end < start:
        raise ValueError(
            f"{file}: the AppendedData section is not closed (a truncated file)."
        )
    appended = content[start + 1 : end]
    if encoding == "base64":
        try:
            appended = appended.decode("ascii").strip()
        except UnicodeDecodeError:
            raise ValueError(
                f"{file}: the base64 AppendedData holds non-ASCII bytes."
            ) from None
    return (
        content[:marker] + content[end + len(b"</AppendedData>") :],
        appended,
        encoding,
    )


def _named_arrays(ctx, node, n_tuples, where):
    arrays = {}
    for array in node.findall("DataArray"):
        name = array.get("Name")
        label = f"{ctx.file}: {where} DataArray {name!r}"
        if name is None:
            raise ValueError(f"{ctx.file}: a {where} DataArray has no Name.")
        if name in arrays:
            raise ValueError(f"{label} appears twice.")
        arrays[name] = _data_array(ctx, array, n_tuples, label)
    return arrays


def _integer_array(values, label):
    if values.dtype.kind not in "iu":
        raise ValueError(f"{label} must hold integers, not {values.dtype}.")
    if values.dtype == np.uint64 and values.size and values.max() > 2**63 - 1:
        raise ValueError(f"{label} holds a value beyond 2**63 - 1.")
    return values.astype(np.int64)


def _cells(ctx, piece, tag, n_cells, n_points):
    """The cells of a Verts/Lines/Strips/Polys section, checked against the counts."""
    node = piece.find(tag)
    if node is None:
        if n_cells:
            raise ValueError(
                f"{ctx.file}: the Piece declares NumberOf{tag}={n_cells} but has "
                f"no {tag} section."
            )
        return []
    nodes = {array.get("Name"): array for array in node.findall("DataArray")}
    if n_cells == 0 and not nodes:
        return []
    missing = [name for name in ("connectivity", "offsets") if name not in nodes]
    if missing:
        raise ValueError(f"{ctx.file}: the {tag} section lacks {', '.join(missing)}.")
    label = f"{ctx.file}: {tag} DataArray 'offsets'"
    offsets = _integer_array(
        _data_array(ctx, nodes["offsets"], n_cells, label, n_components=1), label
    )
    if n_cells and (offsets[0] < 0 or np.any(np.diff(offsets) < 0)):
        raise ValueError(f"{label} must be non-negative and non-decreasing.")
    n_conn = int(offsets[-1]) if n_cells else 0
    label = f"{ctx.file}: {tag} DataArray 'connectivity'"
    conn = _integer_array(
        _data_array(ctx, nodes["connectivity"], n_conn, label, n_components=1), label
    )
    if conn.size and (conn.min() < 0 or conn.max() >= n_points):
        raise ValueError(
            f"{label} holds point indices outside [0, {n_points}) (NumberOfPoints="
            f"{n_points})."
        )
    starts = np.concatenate([np.zeros(1, np.int64), offsets[:-1]])
    return [conn[a:b] for a, b in zip(starts, offsets)]


def _check_vtk_root(file, root):
    """The root of a VTK PolyData file we read: ``(header_type, compressor)``."""
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise ValueError(
            f"{file} is not VTK PolyData (root {root.tag!r}, type="
            f"{root.get('type')!r})."
        )
    if root.get("byte_order", "LittleEndian") != "LittleEndian":
        raise ValueError(f"{file}: big-endian .vtp files are not supported.")
    header_type = root.get("header_type", "UInt32")
    if header_type not in _VTK_HEADER_TYPES:
        raise ValueError(
            f"{file}: header_type={header_type!r} (UInt32 or UInt64 expected)."
        )
    compressor = root.get("compressor")
    if compressor not in (None, _VTK_ZLIB):
        raise ValueError(
            f"{file}: compressor={compressor!r} is not supported (only {_VTK_ZLIB})."
        )
    return header_type, compressor


def _read_vtp(file, n_points=None):
    """``read_vtp``, refusing early a file whose NumberOfPoints is not ``n_points``."""
    file = Path(path_text(file, "file"))
    if not file.exists():
        raise FileNotFoundError(f"no such file: {file}")
    regular_file(file)
    size = _file_size(file, float("inf"), "")
    check_memory(4.0 * size, f"parsing {file} ({size} bytes)")
    content, appended, encoding = _split_appended(file, file.read_bytes())
    if b"<!DOCTYPE" in content or b"<!ENTITY" in content:
        raise ValueError(
            f"{file} declares an XML document type or entities, which VTK files "
            "never do; refused."
        )
    try:
        root = ET.fromstring(content)
    except ET.ParseError as exc:
        raise ValueError(f"{file} is not a VTK XML file: {exc}.") from exc
    header_type, compressor = _check_vtk_root(file, root)
    pieces = root.findall("PolyData/Piece")
    if len(pieces) != 1:
        raise ValueError(f"{file} has {len(pieces)} PolyData Pieces; one expected.")
    piece = pieces[0]
    label = f"{file}: Piece"
    declared = _count_attribute(piece, "NumberOfPoints", label)
    if n_points is not None and declared != n_points:
        raise ValueError(
            f"{file} declares NumberOfPoints={declared}; {n_points} expected."
        )
    n_points = declared
    n_cells = {
        tag: _count_attribute(piece, f"NumberOf{tag}", label, default=0)
        for tag in _VTK_CELL_TAGS
    }
    ctx = Bunch(
        file=file,
        appended=appended,
        encoding=encoding,
        header=_VTK_HEADER_TYPES[header_type],
        compressed=compressor is not None,
    )
    points_node = piece.find("Points/DataArray")
    if points_node is None:
        if n_points:
            raise ValueError(f"{file} has no Points DataArray.")
        points = np.zeros((0, 3))
    else:
        label = f"{file}: Points DataArray {points_node.get('Name')!r}"
        points = _data_array(ctx, points_node, n_points, label, n_components=3)
        points = points.reshape(n_points, 3).astype(np.float64)
    sections = {
        tag: (piece.find(tag), count)
        for tag, count in (("PointData", n_points), ("CellData", sum(n_cells.values())))
    }
    data = {
        tag: {} if node is None else _named_arrays(ctx, node, count, tag)
        for tag, (node, count) in sections.items()
    }
    cells = {tag: _cells(ctx, piece, tag, n_cells[tag], n_points) for tag in n_cells}
    return Bunch(
        points=points,
        point_data=data["PointData"],
        cell_data=data["CellData"],
        verts=cells["Verts"],
        lines=cells["Lines"],
        strips=cells["Strips"],
        polys=cells["Polys"],
    )


def read_vtp(file):
    """Read a VTK XML PolyData file into numpy arrays (no vtk needed).

    Supports ``ascii``, inline ``binary`` (base64, optionally zlib-compressed) and
    ``appended`` (raw or base64) data arrays, UInt32 or UInt64 headers, little
    endian, one Piece.

    Parameters
    ----------
    file : str or os.PathLike
        The ``.vtp`` file.

    Returns
    -------
    polydata : Bunch
        ``points`` (n_points, 3), ``point_data`` (dict of arrays), ``cell_data``,
        and for each of ``verts``, ``lines``, ``strips``, ``polys`` a list of index
        arrays (one per cell).

    Raises
    ------
    TypeError
        When ``file`` is not a str or os.PathLike.
    FileNotFoundError
        When ``file`` does not exist.
    ValueError
        Naming the file (and the array), when it is a directory, empty, not VTK
        XML PolyData, declares XML entities, uses another byte order, header
        type or compressor, has several Pieces, a count attribute that is not a
        non-negative integer, an array of unsupported type, or an array whose
        size (its header, its compressed blocks or its ascii values) disagrees
        with the counts the file declares (``NumberOfPoints`` for points and
        point data, the cell counts for cell data and offsets, the last offset
        for the connectivity), truncated or invalid base64 or zlib data, a zlib
        block that inflates beyond its declared size, non-integer or
        decreasing offsets, or point indices outside the points. A
        :class:`~sklearn_predmodels.utils.MemoryBudgetError` (a ``ValueError``)
        when the sizes the file declares exceed the memory budget.

    Notes
    -----
    Every declared size is validated before anything is decoded or inflated,
    and every zlib block is inflated with a bound equal to its declared size, so
    a damaged or hostile header cannot make the reader allocate more than the
    counts the file declares need.
    """
    return _read_vtp(file)


# --------------------------------------------------------------------------- #
# vmtk test aorta                                                              #
# --------------------------------------------------------------------------- #

_AORTA_COUNTS = {"vertices": 6468, "faces": 12932, "points": 409, "samples": 221}
_N_BRANCHES = 2
# plausible sizes of an abdominal aorta and its iliac arteries, in millimetres
_RADIUS_RANGE = (0.5, 100.0)  # inscribed sphere radius
_DIAMETER_MM_RANGE = (1.0, 200.0)
_EXTENT_RANGE = (10.0, 2000.0)  # largest side of a bounding box, a branch length
_CONSISTENCY = 0.01  # relative agreement of the CSV with the centerline
_MAX_ASCII_FACET_BYTES = 1024
_MAX_CENTERLINE_BYTES = 64 * 1024**2
_STL_RECORD = np.dtype(
    [("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attr", "<u2")]
)


def _check_stl_header(file, size, n_faces):
    """Compare the triangles a binary STL declares with its size and the aorta's."""
    with open(file, "rb") as handle:
        start = handle.read(4096)
    if start.lstrip().startswith(b"solid") and b"facet" in start:
        return  # ASCII: its size is bounded by the caller, trimesh parses it
    if size < 84:
        raise ValueError(f"{file} is not an STL file: {size} bytes, no header.")
    (declared,) = struct.unpack("<I", start[80:84])
    if size != 84 + 50 * declared:
        raise ValueError(
            f"{file} is not a complete binary STL: its header announces "
            f"{declared} triangles ({84 + 50 * declared} bytes), the file has "
            f"{size} bytes (truncated or not STL)."
        )
    if declared != n_faces:
        raise ValueError(
            f"{file} declares {declared} triangles; the vmtk test aorta has "
            f"{n_faces} (another or a damaged file)."
        )
    records = np.frombuffer(file.read_bytes(), _STL_RECORD, offset=84)
    if not np.all(np.isfinite(records["vertices"])):
        raise ValueError(f"{file} has non-finite vertex coordinates.")


def _read_stl(file):
    """The surface mesh, after checks that name the file on any damage."""
    import trimesh

    n_faces = _AORTA_COUNTS["faces"]
    size = _file_size(file, n_faces * _MAX_ASCII_FACET_BYTES, "an STL of the aorta")
    _check_stl_header(file, size, n_faces)
    try:
        mesh = trimesh.load_mesh(file, file_type="stl", process=True)
    except Exception as exc:  # trimesh raises many types on garbage
        raise ValueError(f"{file} could not be read as STL: {exc!r}.") from exc
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise ValueError(f"{file} holds no triangles.")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{file} has non-finite vertex coordinates.")
    _check_millimetres(
        file,
        "the largest side of the surface's bounding box",
        np.array([np.max(mesh.extents)]),
        *_EXTENT_RANGE,
        "an aorta's extents",
        "the vertex coordinates (e.g. trimesh's mesh.apply_scale(1000.0))",
    )
    if not mesh.is_watertight:
        raise ValueError(
            f"{file} is not a closed surface (the mesh is not watertight)."
        )
    counts = (len(mesh.vertices), len(mesh.faces))
    expected = (_AORTA_COUNTS["vertices"], n_faces)
    if counts != expected:
        raise ValueError(
            f"{file} has {counts[0]} vertices and {counts[1]} triangles; the vmtk "
            f"test aorta has {expected[0]} and {expected[1]} (another or a damaged "
            "file)."
        )
    return mesh


def _read_centerline(file):
    n_points = _AORTA_COUNTS["points"]
    _file_size(file, _MAX_CENTERLINE_BYTES, f"a centerline of {n_points} points")
    try:
        polydata = _read_vtp(file, n_points=n_points)
    except (
        zlib.error,
        struct.error,
        binascii.Error,
        UnicodeDecodeError,
        KeyError,
        TypeError,
        IndexError,
        ValueError,
    ) as exc:
        if isinstance(exc, ValueError) and str(file) in str(exc):
            raise
        raise ValueError(f"{file} is a damaged .vtp file: {exc!r}.") from exc
    name = "MaximumInscribedSphereRadius"
    if name not in polydata.point_data:
        raise ValueError(
            f"{file} lacks the point array {name!r} "
            f"(has: {sorted(polydata.point_data)})."
        )
    radius = np.asarray(polydata.point_data[name], dtype=np.float64)
    if len(polydata.points) != n_points or radius.shape != (n_points,):
        raise ValueError(
            f"{file} has {len(polydata.points)} points and {radius.size} radii; the "
            f"vmtk test centerline has {n_points} of each."
        )
    if not (np.all(np.isfinite(polydata.points)) and np.all(np.isfinite(radius))):
        raise ValueError(f"{file} has non-finite points or radii.")
    convert = "the points and the MaximumInscribedSphereRadius array"
    _check_millimetres(
        file, f"the point array {name!r}", radius, *_RADIUS_RANGE, "radii", convert
    )
    _check_millimetres(
        file,
        "the largest side of the points' bounding box",
        np.array([np.max(np.ptp(polydata.points, axis=0))]),
        *_EXTENT_RANGE,
        "an aorta's extents",
        convert,
    )
    lines = polydata.lines
    if len(lines) != _N_BRANCHES or any(line.size < 2 for line in lines):
        raise ValueError(
            f"{file} has {len(lines)} centerline branches (lines) of "
            f"{[line.size for line in lines]} points; the vmtk test centerline has "
            f"{_N_BRANCHES} of at least 2 points."
        )
    return polydata, radius


def _read_diameters(file):
    columns = ("s0_mm", "diam0_mm", "s1_mm", "diam1_mm")
    table = _read_csv_columns(file, columns, _AORTA_COUNTS["samples"])
    convert = "the s*_mm and diam*_mm columns"
    for b in range(_N_BRANCHES):
        s, diam = table[f"s{b}_mm"], table[f"diam{b}_mm"]
        steps = np.diff(s)
        if s[0] < 0 or np.any(steps <= 0):
            k = int(np.flatnonzero(steps <= 0)[0]) + 1 if s[0] >= 0 else 0
            raise ValueError(
                f"{file}: column 's{b}_mm' (arclength) must be non-negative and "
                f"increase strictly; data row {k + 1} holds {s[k]:g}"
                + (f" after {s[k - 1]:g}" if k else "")
                + " (a constant, decreasing or damaged arclength)."
            )
        _check_millimetres(
            file,
            f"the arclength range of column 's{b}_mm'",
            np.array([s[-1] - s[0]]),
            *_EXTENT_RANGE,
            "an aorta's branch lengths",
            convert,
        )
        _check_millimetres(
            file,
            f"column 'diam{b}_mm'",
            diam,
            *_DIAMETER_MM_RANGE,
            "diameters",
            convert,
        )
    return table


def _check_diameters_match(file, centerline_file, polydata, radius, table):
    """The CSV must be the centerline's radii x 2 sampled along its branches."""
    tol = _CONSISTENCY
    for b, branch in enumerate(polydata.lines):
        points = polydata.points[branch]
        length = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
        s, diam = table[f"s{b}_mm"], table[f"diam{b}_mm"]
        if abs(s[0]) > tol * length or abs(s[-1] - length) > tol * length:
            raise ValueError(
                f"{file}: column 's{b}_mm' runs from {s[0]:.4g} to {s[-1]:.4g} mm, "
                f"but branch {b} of {centerline_file} is {length:.4g} mm long: the "
                "files do not belong together (or are in different units)."
            )
        low, high = 2 * radius[branch].min(), 2 * radius[branch].max()
        if diam.min() < (1 - tol) * low or diam.max() > (1 + tol) * high:
            raise ValueError(
                f"{file}: column 'diam{b}_mm' lies in [{diam.min():.4g}, "
                f"{diam.max():.4g}] mm, but twice the radii of branch {b} of "
                f"{centerline_file} lie in [{low:.4g}, {high:.4g}] mm: the files do "
                "not belong together (or are in different units)."
            )


def load_vmtk_aorta(path):
    """Load the vmtk test aorta: surface, centerline and inscribed-sphere diameters.

    Every length is in millimetres: the surface's coordinates, the centerline's
    points and radii, the arclengths and the diameters. A file in metres is
    refused with a message that says so.

    Parameters
    ----------
    path : str or os.PathLike
        Folder holding ``aorta-surface.stl``, ``aorta-centerline.vtp`` and
        ``aorta_centerline_MISdiameter_221.csv`` (``shared/data/aaa/vmtk_aorta``).

    Returns
    -------
    data : :class:`~sklearn.utils.Bunch`
        - ``mesh``: :class:`trimesh.Trimesh`, the closed surface in mm (6,468
          vertices, 12,932 triangles);
        - ``centerline``: Bunch with ``points`` (409, 3) (mm), ``radius`` (409,)
          (vmtk's ``MaximumInscribedSphereRadius``, mm), ``branches`` (list of 2
          index arrays, each from the inlet to one outlet) and ``point_data``
          (every array of the file);
        - ``s`` and ``diameter``: ndarrays of shape (2, 221), vmtk's arclength (mm)
          and maximum inscribed sphere diameter (mm) per branch;
        - ``DESCR``.

    Raises
    ------
    TypeError
        When ``path`` is not a str or os.PathLike.
    FileNotFoundError
        When the folder or one of its three files is missing.
    ValueError
        When ``path`` is an empty string or a file, or a data file is a
        directory; and naming the file, when it is empty, larger than the
        published file can be, truncated (a binary STL shorter or longer than
        its header announces, a CSV with ragged rows or another number of rows
        than 221), header-only, random bytes, a .vtp that ``read_vtp``
        refuses (among others a header that declares sizes the file's counts do
        not need, or a zlib block that inflates beyond its declared size, both
        refused before decompressing) or that lacks
        ``MaximumInscribedSphereRadius``, declares another number of points than
        409 or of branches than 2, a surface that is not closed or has other
        counts than the vmtk aorta, a CSV lacking a column (named), an arclength
        that is negative, constant or not strictly increasing, a CSV that does
        not match the centerline (arclengths against the branch lengths,
        diameters against twice the radii, 1 % tolerance), or implausible
        values: non-finite, radii outside [0.5, 100] mm, diameters outside
        [1, 200] mm, a surface, centerline or branch whose extent lies outside
        [10, 2000] mm (values that fit once multiplied by 1000 are named as a
        file in metres, with how to convert it).

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_vmtk_aorta
    >>> aorta = load_vmtk_aorta("../shared/data/aaa/vmtk_aorta")  # doctest: +SKIP
    >>> aorta.diameter.shape  # doctest: +SKIP
    (2, 221)
    """
    folder = data_folder(path, [_AORTA_SURFACE, _AORTA_CENTERLINE, _AORTA_DIAMETERS])
    # the small files first: the surface goes through trimesh
    polydata, radius = _read_centerline(folder / _AORTA_CENTERLINE)
    table = _read_diameters(folder / _AORTA_DIAMETERS)
    _check_diameters_match(
        folder / _AORTA_DIAMETERS, folder / _AORTA_CENTERLINE, polydata, radius, table
    )
    mesh = _read_stl(folder / _AORTA_SURFACE)
    s = np.stack([table[f"s{b}_mm"] for b in range(_N_BRANCHES)])
    diameter = np.stack([table[f"diam{b}_mm"] for b in range(_N_BRANCHES)])
    centerline = Bunch(
        points=polydata.points,
        radius=radius,
        branches=polydata.lines,
        point_data=polydata.point_data,
    )
    return Bunch(
        mesh=mesh,
        centerline=centerline,
        s=s,
        diameter=diameter,
        DESCR=(
            "CT-derived abdominal aorta with its iliac bifurcation (vmtk-test-data): "
            "surface in mm, vmtk centerline (2 branches) with maximum inscribed "
            "sphere radii, and MIS diameters at 221 arclength samples per branch."
        ),
    )
