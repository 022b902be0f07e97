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


def _read_csv_columns(file):
    """Columns of a numeric CSV with a header row, as float arrays."""
    with open(file, newline="") as handle:
        reader = csv.reader(handle)
        header = [name.strip() for name in next(reader)]
        rows = [row for row in reader if row]
    values = np.array(rows, dtype=np.float64).reshape(len(rows), len(header))
    return {name: values[:, j] for j, name in enumerate(header)}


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
        - ``full``: a Bunch of the whole trial (838 men, 4,337 rows) with
          ``patient``, ``age``, ``diameter`` and ``state``;
        - ``DESCR``.

    Notes
    -----
    Rows are sorted by patient then time. In ``full``, every patient has an
    artificial first row at age 60, 29 mm codes "under 30 mm", and a few values
    (0, 2, 13 mm) are implausible; they are kept as recorded.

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
    """
    folder = _folder(path, [_SCREENING_FULL, _SCREENING_SUBSET])
    sub = _read_csv_columns(folder / _SCREENING_SUBSET)
    order = np.lexsort((sub["t"], sub["ptnum"]))
    sub = {name: values[order] for name, values in sub.items()}
    full = _read_csv_columns(folder / _SCREENING_FULL)
    order = np.lexsort((full["age"], full["ptnum"]))
    full = {name: values[order] for name, values in full.items()}
    patient = sub["ptnum"].astype(np.int64)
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
            patient=full["ptnum"].astype(np.int64),
            age=full["age"],
            diameter=full["diam"],
            state=full["state"].astype(np.int64),
        ),
        DESCR=(
            "Chichester AAA screening trial (msm::aneur): 113 men with at least 3 "
            "scans of 30 mm or more, 788 ultrasound maximum diameters (mm); t in "
            "years since the first such scan."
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

    Examples
    --------
    >>> from sklearn_predmodels.datasets import load_vmtk_aorta
    >>> aorta = load_vmtk_aorta("../shared/data/aaa/vmtk_aorta")  # doctest: +SKIP
    >>> aorta.diameter.shape  # doctest: +SKIP
    (2, 221)
    """
    import trimesh

    folder = _folder(path, [_AORTA_SURFACE, _AORTA_CENTERLINE, _AORTA_DIAMETERS])
    mesh = trimesh.load_mesh(folder / _AORTA_SURFACE, process=True)
    polydata = read_vtp(folder / _AORTA_CENTERLINE)
    table = _read_csv_columns(folder / _AORTA_DIAMETERS)
    n_branches = sum(1 for name in table if name.startswith("s"))
    s = np.stack([table[f"s{b}_mm"] for b in range(n_branches)])
    diameter = np.stack([table[f"diam{b}_mm"] for b in range(n_branches)])
    centerline = Bunch(
        points=polydata.points,
        radius=np.asarray(
            polydata.point_data["MaximumInscribedSphereRadius"], dtype=np.float64
        ),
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
