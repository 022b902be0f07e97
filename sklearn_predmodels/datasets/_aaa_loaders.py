"""Loaders for the real abdominal-aortic-aneurysm data (seed chapter 5).

* :func:`load_aneurysm_screening`: the Chichester (UK) AAA ultrasound screening
  trial (R package ``msm``, data set ``aneur``), the full 838-patient table and the
  113-patient subset with at least three scans of 30 mm or more.
* :func:`load_vmtk_aorta`: a CT-derived abdominal aorta from ``vmtk-test-data``:
  the surface (STL, through trimesh), vmtk's centerline with its maximum
  inscribed sphere radii (``.vtp``, parsed here without vtk) and those diameters
  resampled at 221 arclength samples per branch.

The data are never shipped with the package: every loader takes the folder.
"""

import base64
import binascii
import csv
import os
import struct
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np
from sklearn.utils import Bunch

__all__ = ["load_aneurysm_screening", "load_vmtk_aorta"]

_SCREENING_FULL = "aneur.csv"
_SCREENING_SUBSET = "aneur_aaa_subset_ge30mm_ge3scans.csv"
_AORTA_SURFACE = "aorta-surface.stl"
_AORTA_CENTERLINE = "aorta-centerline.vtp"
_AORTA_DIAMETERS = "aorta_centerline_MISdiameter_221.csv"


def _folder(path, required):
    if not isinstance(path, (str, os.PathLike)):
        raise TypeError(
            f"path must be a str or os.PathLike; got {type(path).__name__}."
        )
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"not a folder: {folder}")
    missing = [name for name in required if not (folder / name).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder} lacks {', '.join(missing)}")
    return folder


def _read_csv_columns(file, required=(), n_rows=None):
    """Columns of a numeric CSV with a header row, as float arrays.

    Every failure is a ValueError that names the file: empty, unreadable (binary)
    or header-only files, missing columns, ragged (truncated) or non-numeric rows,
    non-finite values, and a row count other than ``n_rows`` when given.
    """
    try:
        with open(file, newline="", encoding="utf-8") as handle:
            reader = csv.reader(handle)
            header = next(reader, None)
            rows = [row for row in reader if row]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ValueError(f"{file} is not a readable CSV text file: {exc}.") from exc
    if header is None:
        raise ValueError(f"{file} is empty.")
    header = [name.strip() for name in header]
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
            f"{file}: data row {ragged[0] + 1} has {len(rows[ragged[0]])} field(s) "
            f"for {len(header)} columns (a truncated or damaged file)."
        )
    try:
        values = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    except ValueError as exc:
        raise ValueError(f"{file} has a non-numeric value: {exc}.") from exc
    if not np.all(np.isfinite(values)):
        raise ValueError(f"{file} contains NaN or infinite values.")
    if n_rows is not None and len(rows) != n_rows:
        raise ValueError(
            f"{file} has {len(rows)} data rows; the published file has {n_rows} "
            "(a truncated file, or another version of the data)."
        )
    return {name: values[:, j] for j, name in enumerate(header)}


def _check_range(file, name, values, low, high, what):
    bad = (values < low) | (values > high)
    if np.any(bad):
        raise ValueError(
            f"{file}: column {name!r} has {int(bad.sum())} value(s) outside the "
            f"plausible range of {what} [{low:g}, {high:g}] (first: "
            f"{values[bad][0]:g}); the file is damaged."
        )


# plausible ranges: a maximum aortic diameter in mm, a screened man's age in years
_DIAMETER_RANGE = (0.0, 200.0)
_AGE_RANGE = (40.0, 110.0)
_SCREENING_COLUMNS = ("ptnum", "age", "diam", "state")
_SCREENING_ROWS = {_SCREENING_FULL: 4337, _SCREENING_SUBSET: 788}


def _read_screening(file, extra=()):
    table = _read_csv_columns(
        file, _SCREENING_COLUMNS + tuple(extra), _SCREENING_ROWS[file.name]
    )
    _check_range(file, "diam", table["diam"], *_DIAMETER_RANGE, "diameters (mm)")
    _check_range(file, "age", table["age"], *_AGE_RANGE, "ages (years)")
    _check_range(file, "state", table["state"], 1, 4, "msm states")
    for name in extra:
        _check_range(file, name, table[name], 0.0, np.inf, "non-negative values")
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
        - ``patient``, ``t``, ``age`` (years), ``diameter`` (mm), ``state``
          (1-4), ``d0`` (first diameter of 30 mm or more): per-scan arrays;
        - ``feature_names`` ``["patient", "t"]``, ``target_names`` ``["diameter_mm"]``;
        - ``full``: a Bunch of the whole trial (838 men, 4,337 rows recorded,
          4,327 after dropping the 10 missing diameters) with ``patient``,
          ``age``, ``diameter``, ``state``, ``artificial`` (bool, the first row of
          every patient, see Notes), ``data`` (``[patient, age]``), ``target``
          (the diameters) and ``n_missing_diameter`` (10: the rows dropped);
        - ``DESCR``.

    Raises
    ------
    FileNotFoundError
        When the folder or one of its two files is missing.
    ValueError
        Naming the file, when a file is empty, not text, header-only, lacks a
        column (named), has a ragged (truncated) or non-numeric row, another row
        count than the published file (4,337 and 788), or implausible values:
        diameters outside [0, 200] mm, ages outside [40, 110] years, states
        outside 1-4.

    Notes
    -----
    Rows are sorted by patient then time. In the whole trial, ``diam == 0`` codes
    a missing measurement (10 rows): those rows are dropped from ``full`` and
    counted in ``full.n_missing_diameter``. Every patient has an artificial first
    row at age 60 (29 mm, flagged by ``full.artificial``); 29 mm codes "under 30
    mm", and a few values (2, 13 mm) are implausible but kept as recorded.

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
    folder = _folder(path, [_SCREENING_FULL, _SCREENING_SUBSET])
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
    patient = sub["ptnum"].astype(np.int64)
    full_patient = full["ptnum"].astype(np.int64)
    return Bunch(
        data=np.column_stack([patient, sub["t"]]).astype(np.float64),
        target=sub["diam"].copy(),
        patient=patient,
        t=sub["t"],
        age=sub["age"],
        diameter=sub["diam"],
        state=sub["state"].astype(np.int64),
        d0=sub["d0"],
        feature_names=["patient", "t"],
        target_names=["diameter_mm"],
        full=Bunch(
            patient=full_patient,
            age=full["age"],
            diameter=full["diam"],
            state=full["state"].astype(np.int64),
            artificial=artificial[recorded],
            data=np.column_stack([full_patient, full["age"]]).astype(np.float64),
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
    "Int8": "i1",
    "UInt8": "u1",
    "Int16": "i2",
    "UInt16": "u2",
    "Int32": "i4",
    "UInt32": "u4",
    "Int64": "i8",
    "UInt64": "u8",
    "Float32": "f4",
    "Float64": "f8",
}


def _b64_header(text, hsize, n_values):
    """Decode ``n_values`` header integers from the start of a base64 text.

    Returns the integers and the number of characters they use when the header
    is encoded on its own (VTK pads it, so it ends the first base64 block).
    """
    code = "<" + ("Q" if hsize == 8 else "I") * n_values
    n_chars = 4 * ((n_values * hsize + 2) // 3)
    return struct.unpack(
        code, base64.b64decode(text[:n_chars])[: n_values * hsize]
    ), n_chars


def _binary_array(text, dtype, header_type, compressed):
    """Decode base64 VTK binary data (inline ``binary``, or ``appended`` base64).

    Header and data may be encoded together or separately (VTK writes a
    separately padded header when compressing); both are read, as meshio does.
    The text may run on past this array (appended data): only what the header
    announces is decoded.
    """
    text = "".join(text.split())
    hsize = 8 if header_type == "UInt64" else 4
    if not compressed:
        (n_bytes,), n_chars = _b64_header(text, hsize, 1)
        if text[n_chars - 1] == "=":  # header encoded on its own
            data_chars = 4 * ((n_bytes + 2) // 3)
            blob = base64.b64decode(text[n_chars : n_chars + data_chars])[:n_bytes]
        else:
            total = 4 * ((hsize + n_bytes + 2) // 3)
            blob = base64.b64decode(text[:total])[hsize : hsize + n_bytes]
        return np.frombuffer(blob, dtype=dtype).copy()
    (n_blocks, _, _), _ = _b64_header(text, hsize, 3)
    header, n_chars = _b64_header(text, hsize, 3 + n_blocks)
    sizes = header[3:]
    data_chars = 4 * ((sum(sizes) + 2) // 3)
    blob = base64.b64decode(text[n_chars : n_chars + data_chars])
    out, offset = [], 0
    for size in sizes:
        out.append(zlib.decompress(blob[offset : offset + size]))
        offset += size
    return np.frombuffer(b"".join(out), dtype=dtype).copy()


def _appended_array(appended, offset, dtype, header_type, compressed, encoding):
    """Decode a ``format="appended"`` DataArray from the AppendedData section."""
    if encoding == "base64":
        return _binary_array(appended[offset:], dtype, header_type, compressed)
    hsize = 8 if header_type == "UInt64" else 4
    code = "<" + ("Q" if hsize == 8 else "I")
    raw = appended[offset:]
    if not compressed:
        (n_bytes,) = struct.unpack(code, raw[:hsize])
        return np.frombuffer(raw[hsize : hsize + n_bytes], dtype=dtype).copy()
    (n_blocks,) = struct.unpack(code, raw[:hsize])
    header = struct.unpack(
        code[0] + code[1] * (3 + n_blocks), raw[: (3 + n_blocks) * hsize]
    )
    start, out = (3 + n_blocks) * hsize, []
    for size in header[3:]:
        out.append(zlib.decompress(raw[start : start + size]))
        start += size
    return np.frombuffer(b"".join(out), dtype=dtype).copy()


def read_vtp(file):
    """Read a VTK XML PolyData file into numpy arrays (no vtk needed).

    Supports ``ascii``, inline ``binary`` (base64, optionally zlib-compressed) and
    ``appended`` (raw or base64) data arrays, UInt32 or UInt64 headers.

    Returns
    -------
    polydata : Bunch
        ``points`` (n_points, 3), ``point_data`` (dict of arrays), ``cell_data``,
        and for each of ``verts``, ``lines``, ``strips``, ``polys`` a list of index
        arrays (one per cell).
    """
    content = Path(file).read_bytes()
    appended, encoding = b"", "raw"
    marker = content.find(b"<AppendedData")
    if marker >= 0:
        # the appended block is not XML: cut it out before parsing
        tag_end = content.index(b">", marker)
        encoding = "base64" if b'"base64"' in content[marker:tag_end] else "raw"
        start = content.index(b"_", tag_end) + 1
        end = content.rfind(b"</AppendedData>")
        appended = content[start:end]
        if encoding == "base64":
            appended = appended.decode("ascii").strip()
        else:
            appended = appended.rstrip(b" \n\r\t")
        content = content[:marker] + content[end + len(b"</AppendedData>") :]
    try:
        root = ET.fromstring(content)
    except ET.ParseError as exc:
        raise ValueError(f"{file} is not a VTK XML file: {exc}.") from exc
    if root.get("type") != "PolyData":
        raise ValueError(f"{file} is not VTK PolyData (type={root.get('type')!r}).")
    if root.get("byte_order", "LittleEndian") != "LittleEndian":
        raise ValueError("big-endian .vtp files are not supported")
    header_type = root.get("header_type", "UInt32")
    compressed = root.get("compressor") is not None

    def array(node):
        dtype = np.dtype(_VTK_TYPES[node.get("type")])
        fmt = node.get("format", "ascii")
        if fmt == "ascii":
            values = np.array((node.text or "").split(), dtype=dtype)
        elif fmt == "binary":
            values = _binary_array(node.text or "", dtype, header_type, compressed)
        elif fmt == "appended":
            values = _appended_array(
                appended,
                int(node.get("offset")),
                dtype,
                header_type,
                compressed,
                encoding,
            )
        else:
            raise ValueError(f"unknown DataArray format {fmt!r}")
        n_comp = int(node.get("NumberOfComponents", 1))
        return values.reshape(-1, n_comp) if n_comp > 1 else values

    piece = root.find("PolyData/Piece")
    if piece is None:
        raise ValueError(f"{file} has no PolyData Piece")
    n_points = int(piece.get("NumberOfPoints"))
    points_node = piece.find("Points/DataArray")
    points = array(points_node).reshape(n_points, 3).astype(np.float64)

    def data_dict(tag):
        node = piece.find(tag)
        return {} if node is None else {a.get("Name"): array(a) for a in node}

    def cells(tag):
        node = piece.find(tag)
        if node is None:
            return []
        arrays = {a.get("Name"): array(a) for a in node.findall("DataArray")}
        conn = arrays.get("connectivity", np.zeros(0, dtype=np.int64))
        offsets = arrays.get("offsets", np.zeros(0, dtype=np.int64))
        starts = np.concatenate([[0], offsets[:-1]]).astype(np.int64)
        return [conn[a:b].astype(np.int64) for a, b in zip(starts, offsets)]

    return Bunch(
        points=points,
        point_data=data_dict("PointData"),
        cell_data=data_dict("CellData"),
        verts=cells("Verts"),
        lines=cells("Lines"),
        strips=cells("Strips"),
        polys=cells("Polys"),
    )


_AORTA_COUNTS = {"vertices": 6468, "faces": 12932, "points": 409, "samples": 221}


def _read_stl(file):
    """The surface mesh, after checks that name the file on any damage."""
    import trimesh

    size = file.stat().st_size
    if size == 0:
        raise ValueError(f"{file} is empty.")
    with open(file, "rb") as handle:
        start = handle.read(4096)
    head = start[:84]
    ascii_stl = start.lstrip().startswith(b"solid") and b"facet" in start
    if not ascii_stl:
        if size < 84:
            raise ValueError(f"{file} is not an STL file: {size} bytes, no header.")
        (n_faces,) = struct.unpack("<I", head[80:84])
        if size != 84 + 50 * n_faces:
            raise ValueError(
                f"{file} is not a complete binary STL: its header announces "
                f"{n_faces} triangles ({84 + 50 * n_faces} bytes), the file has "
                f"{size} bytes (truncated or not STL)."
            )
    try:
        mesh = trimesh.load_mesh(file, file_type="stl", process=True)
    except Exception as exc:  # trimesh raises many types on garbage
        raise ValueError(f"{file} could not be read as STL: {exc!r}.") from exc
    if not hasattr(mesh, "faces") or len(mesh.faces) == 0:
        raise ValueError(f"{file} holds no triangles.")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{file} has non-finite vertex coordinates.")
    if not mesh.is_watertight:
        raise ValueError(
            f"{file} is not a closed surface (the mesh is not watertight)."
        )
    counts = (len(mesh.vertices), len(mesh.faces))
    expected = (_AORTA_COUNTS["vertices"], _AORTA_COUNTS["faces"])
    if counts != expected:
        raise ValueError(
            f"{file} has {counts[0]} vertices and {counts[1]} triangles; the vmtk "
            f"test aorta has {expected[0]} and {expected[1]} (another or a damaged "
            "file)."
        )
    return mesh


def _read_centerline(file):
    try:
        polydata = read_vtp(file)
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
    n_points = _AORTA_COUNTS["points"]
    if len(polydata.points) != n_points or radius.shape != (n_points,):
        raise ValueError(
            f"{file} has {len(polydata.points)} points and {radius.size} radii; the "
            f"vmtk test centerline has {n_points} of each."
        )
    if not (np.all(np.isfinite(polydata.points)) and np.all(np.isfinite(radius))):
        raise ValueError(f"{file} has non-finite points or radii.")
    _check_range(file, name, radius, 1e-6, _DIAMETER_RANGE[1] / 2, "radii (mm)")
    if len(polydata.lines) == 0 or any(
        line.size == 0 or line.min() < 0 or line.max() >= n_points
        for line in polydata.lines
    ):
        raise ValueError(f"{file} has no valid centerline branches (lines).")
    return polydata, radius


def _read_diameters(file):
    columns = ("s0_mm", "diam0_mm", "s1_mm", "diam1_mm")
    table = _read_csv_columns(file, columns, _AORTA_COUNTS["samples"])
    for b in range(2):
        _check_range(
            file,
            f"diam{b}_mm",
            table[f"diam{b}_mm"],
            1e-6,
            _DIAMETER_RANGE[1],
            "diameters (mm)",
        )
        if np.any(np.diff(table[f"s{b}_mm"]) < 0):
            raise ValueError(f"{file}: column 's{b}_mm' (arclength) decreases.")
    return table


def load_vmtk_aorta(path):
    """Load the vmtk test aorta: surface, centerline and inscribed-sphere diameters.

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
        - ``centerline``: Bunch with ``points`` (409, 3), ``radius`` (409,) (vmtk's
          ``MaximumInscribedSphereRadius``, mm), ``branches`` (list of 2 index
          arrays, each from the inlet to one outlet) and ``point_data`` (every
          array of the file);
        - ``s`` and ``diameter``: ndarrays of shape (2, 221), vmtk's arclength (mm)
          and maximum inscribed sphere diameter (mm) per branch;
        - ``DESCR``.

    Raises
    ------
    FileNotFoundError
        When the folder or one of its three files is missing.
    ValueError
        Naming the file, when it is empty, truncated (a binary STL shorter or
        longer than its header announces, a CSV with ragged rows or fewer than
        221 rows), header-only, random bytes, a .vtp that does not parse or
        decompress, lacks ``MaximumInscribedSphereRadius`` or has another number
        of points than 409, a surface that is not closed or has other counts
        than the vmtk aorta, a CSV lacking a column (named), or implausible
        values (non-finite, radii or diameters outside (0, 200] mm).

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_vmtk_aorta
    >>> aorta = load_vmtk_aorta("../shared/data/aaa/vmtk_aorta")  # doctest: +SKIP
    >>> aorta.diameter.shape  # doctest: +SKIP
    (2, 221)
    """
    folder = _folder(path, [_AORTA_SURFACE, _AORTA_CENTERLINE, _AORTA_DIAMETERS])
    mesh = _read_stl(folder / _AORTA_SURFACE)
    polydata, radius = _read_centerline(folder / _AORTA_CENTERLINE)
    table = _read_diameters(folder / _AORTA_DIAMETERS)
    s = np.stack([table[f"s{b}_mm"] for b in range(2)])
    diameter = np.stack([table[f"diam{b}_mm"] for b in range(2)])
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
