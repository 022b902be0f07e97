"""Fault matrix of the real-data loaders: damaged and hostile files, bad arguments.

Every file is built in ``tmp_path``. Each case expects either a
``ValueError``/``TypeError`` whose message names the file, the argument, the
column or the variable (``match=``), or a correct result checked by numbers.
Hostile headers (sizes far beyond the content, zlib bombs) are read under
:mod:`tracemalloc` and a small memory budget: a missing guard fails on the
peak allocation instead of passing after allocating gigabytes.
"""

import base64
import hashlib
import io
import struct
import tracemalloc
import zlib

import numpy as np
import pytest
from _paths import shared_data
from scipy.io import savemat

from sklearn_predmodels.datasets import (
    load_aneurysm_screening,
    load_tuc_labyrinth,
    load_victoria_park,
    load_vmtk_aorta,
)
from sklearn_predmodels.datasets._aaa_loaders import read_vtp
from sklearn_predmodels.utils import MemoryBudgetError, memory_budget

MiB = 2**20


def _refused_in_bounded_memory(call, match, exc=ValueError, peak_limit=64 * MiB):
    """``call`` raises ``exc`` matching ``match`` with a small peak allocation."""
    tracemalloc.start()
    try:
        with memory_budget(256 * MiB), pytest.raises(exc, match=match) as info:
            call()
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < peak_limit, f"peak allocation {peak / MiB:.0f} MiB"
    return info.value


# --------------------------------------------------------------------------- #
# VTK XML PolyData writers                                                     #
# --------------------------------------------------------------------------- #

_VTK_NAMES = {"f4": "Float32", "f8": "Float64", "i4": "Int32", "i8": "Int64"}


def _binary_body(values, compressed, hsize=4):
    """Base64 body of a binary DataArray, header encoded separately as VTK does."""
    code = "<" + ("I" if hsize == 4 else "Q")
    raw = np.ascontiguousarray(values).tobytes()
    if not compressed:
        return (
            base64.b64encode(struct.pack(code, len(raw))).decode()
            + base64.b64encode(raw).decode()
        )
    block = zlib.compress(raw)
    header = struct.pack(code[0] + 4 * code[1], 1, 32768, len(raw), len(block))
    return base64.b64encode(header).decode() + base64.b64encode(block).decode()


def _array(name, values, fmt="binary", compressed=True, hsize=4, body=None):
    values = np.asarray(values)
    n_comp = values.shape[1] if values.ndim == 2 else 1
    if body is None and fmt == "ascii":
        body = " ".join(repr(v) for v in values.ravel().tolist())
    elif body is None:
        body = _binary_body(values, compressed, hsize)
    return (
        f'<DataArray type="{_VTK_NAMES[values.dtype.str[1:]]}" Name="{name}" '
        f'NumberOfComponents="{n_comp}" format="{fmt}">{body}</DataArray>'
    )


def _centerline():
    """Two branches of a 409-point centerline (mm) with decreasing radii."""
    z0 = np.linspace(0.0, 100.0, 211)
    z1 = np.linspace(0.0, 90.0, 198)
    points = np.r_[np.c_[0 * z0, 0 * z0, z0], np.c_[z1 / 3, 0 * z1, z1]]
    radius = np.r_[np.linspace(10.0, 4.0, 211), np.linspace(10.0, 3.0, 198)]
    lines = [np.arange(211), np.arange(211, 409)]
    return points.astype(np.float32), radius, lines


def _vtp(
    points,
    radius,
    lines,
    fmt="binary",
    compressed=True,
    hsize=4,
    bodies=None,
    piece_attrs="",
):
    """The text of a .vtp file; ``bodies`` replaces the body of named arrays."""
    bodies = bodies or {}
    conn = np.concatenate(lines).astype(np.int64)
    offsets = np.cumsum([len(line) for line in lines]).astype(np.int64)

    def array(name, values):
        return _array(name, values, fmt, compressed, hsize, bodies.get(name))

    compressor = ' compressor="vtkZLibDataCompressor"' if compressed else ""
    header = "UInt32" if hsize == 4 else "UInt64"
    return (
        '<?xml version="1.0"?><VTKFile type="PolyData" version="0.1" '
        f'byte_order="LittleEndian" header_type="{header}"{compressor}><PolyData>'
        f'<Piece NumberOfPoints="{len(points)}" NumberOfLines="{len(lines)}"'
        f"{piece_attrs}><PointData>"
        + array("MaximumInscribedSphereRadius", radius)
        + "</PointData><Points>"
        + array("Points", points)
        + "</Points><Lines>"
        + array("connectivity", conn)
        + array("offsets", offsets)
        + "</Lines></Piece></PolyData></VTKFile>"
    )


def _diameter_csv(points, radius, lines, scale=1.0):
    columns = []
    for line in lines:
        p = points[line].astype(np.float64)
        s_points = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
        s = np.linspace(0.0, s_points[-1], 221)
        columns += [s * scale, 2 * np.interp(s, s_points, radius[line]) * scale]
    rows = "\n".join(
        ",".join(repr(v) for v in row) for row in np.c_[tuple(columns)].tolist()
    )
    return "s0_mm,diam0_mm,s1_mm,diam1_mm\n" + rows + "\n"


def _aorta_folder(tmp_path, vtp=None, csv=None, stl=b"solid placeholder\n"):
    """A vmtk folder with a consistent synthetic centerline and CSV."""
    points, radius, lines = _centerline()
    (tmp_path / "aorta-centerline.vtp").write_text(
        _vtp(points, radius, lines) if vtp is None else vtp
    )
    (tmp_path / "aorta_centerline_MISdiameter_221.csv").write_text(
        _diameter_csv(points, radius, lines) if csv is None else csv
    )
    (tmp_path / "aorta-surface.stl").write_bytes(stl)
    return tmp_path


def _zlib_bomb(n_mib):
    """A zlib stream of ``n_mib`` MiB of zeros, built without that memory.

    Its checksum is left wrong: a reader notices only after inflating it all.
    """
    compressor = zlib.compressobj(9)
    zeros = bytes(MiB)
    first = compressor.compress(zeros) + compressor.flush(zlib.Z_FULL_FLUSH)
    repeat = compressor.compress(zeros) + compressor.flush(zlib.Z_FULL_FLUSH)
    return first + repeat * (n_mib - 2) + compressor.flush()


# --------------------------------------------------------------------------- #
# VTK XML PolyData: hostile headers                                            #
# --------------------------------------------------------------------------- #


def test_synthetic_aorta_folder_is_read_up_to_the_surface(tmp_path):
    """The synthetic centerline and CSV pass every check; the placeholder STL fails."""
    folder = _aorta_folder(tmp_path)
    points, radius, lines = _centerline()
    poly = read_vtp(folder / "aorta-centerline.vtp")
    np.testing.assert_array_equal(poly.points, points)
    np.testing.assert_array_equal(
        poly.point_data["MaximumInscribedSphereRadius"], radius
    )
    assert [list(a) for a in poly.lines] == [list(a) for a in lines]
    with pytest.raises(ValueError, match="aorta-surface.stl"):
        load_vmtk_aorta(folder)


def test_vtp_huge_block_count_is_refused_before_allocating(tmp_path):
    """A compressed header declaring n_blocks = 0xFFFFFFFF in a 14 kB file."""
    points, radius, lines = _centerline()
    header = struct.pack("<3I", 0xFFFFFFFF, 32768, 0)
    body = base64.b64encode(header + bytes(9000)).decode()
    text = _vtp(points, radius, lines, bodies={"Points": body})
    assert 10_000 < len(text) < 20_000
    folder = _aorta_folder(tmp_path, vtp=text)
    match = r"Points.*declares 4294967295 block\(s\).*need 4908 bytes"
    _refused_in_bounded_memory(lambda: read_vtp(folder / "aorta-centerline.vtp"), match)
    _refused_in_bounded_memory(
        lambda: load_vmtk_aorta(folder), "aorta-centerline.vtp.*" + match
    )


@pytest.mark.parametrize("layout", ["inline", "appended_raw"])
def test_vtp_zlib_bomb_is_refused_before_decompressing(tmp_path, layout):
    """3 blocks, each declaring 1.5 GiB uncompressed, in a file of a few MB."""
    points, radius, lines = _centerline()
    bomb = _zlib_bomb(1536)
    header = struct.pack("<6I", 3, 1536 * MiB, 0, *(3 * [len(bomb)]))
    if layout == "inline":
        body = base64.b64encode(header).decode() + base64.b64encode(3 * bomb).decode()
        content = _vtp(points, radius, lines, bodies={"Points": body}).encode()
    else:
        text = _vtp(points, radius, lines)
        start = text.index('<DataArray type="Float32" Name="Points"')
        end = text.index("</DataArray>", start) + len("</DataArray>")
        appended = (
            '<DataArray type="Float32" Name="Points" NumberOfComponents="3" '
            'format="appended" offset="0"/>'
        )
        content = (
            text[:start] + appended + text[end:].replace("</VTKFile>", "")
        ).encode()
        content += (
            b'<AppendedData encoding="raw">_'
            + header
            + 3 * bomb
            + b"</AppendedData></VTKFile>"
        )
    assert 3 * MiB < len(content) < 8 * MiB
    folder = _aorta_folder(tmp_path)
    (folder / "aorta-centerline.vtp").write_bytes(content)
    match = r"Points.*declares 3 block\(s\) of 1610612736 bytes.*refused before"
    _refused_in_bounded_memory(lambda: read_vtp(folder / "aorta-centerline.vtp"), match)
    _refused_in_bounded_memory(lambda: load_vmtk_aorta(folder), match)


def test_vtp_block_inflating_beyond_its_header_is_refused(tmp_path):
    """A header that declares the right size over a 1 GiB zlib stream."""
    points, radius, lines = _centerline()
    bomb = _zlib_bomb(1024)
    header = struct.pack("<4I", 1, 32768, points.nbytes, len(bomb))
    body = base64.b64encode(header).decode() + base64.b64encode(bomb).decode()
    file = tmp_path / "bomb.vtp"
    file.write_text(_vtp(points, radius, lines, bodies={"Points": body}))
    _refused_in_bounded_memory(
        lambda: read_vtp(file), r"bomb.vtp: Points.*inflates to more than the 4908"
    )


def _header_body(*ints, data=b"", code="I"):
    return base64.b64encode(struct.pack("<" + code * len(ints), *ints) + data).decode()


_POINTS = _centerline()[0]
_BLOCK = zlib.compress(_POINTS.tobytes())
_N = _POINTS.nbytes


def _edit(old, new):
    return lambda text: text.replace(old, new, 1)


def _body(name, body):
    def edit(text):
        points, radius, lines = _centerline()
        return _vtp(points, radius, lines, bodies={name: body})

    return edit


def _uncompressed(body):
    def edit(text):
        points, radius, lines = _centerline()
        return _vtp(points, radius, lines, compressed=False, bodies={"Points": body})

    return edit


def _float_offsets(text):
    points, radius, lines = _centerline()
    text = _vtp(points, radius, lines)
    bad = _array("offsets", np.array([211.0, 409.0]))
    start = text.index('<DataArray type="Int64" Name="offsets"')
    end = text.index("</DataArray>", start) + len("</DataArray>")
    return text[:start] + bad + text[end:]


_BAD_POINTS = [-1, 0.5, 1e20, float("nan")]

HOSTILE_VTP = [
    ("empty", lambda text: "", "is empty"),
    ("stl content", lambda text: "solid x\nfacet normal 0 0 1\n", "not a VTK XML"),
    ("truncated", lambda text: text[: len(text) // 2], "not a VTK XML"),
    ("not polydata", _edit('type="PolyData"', 'type="ImageData"'), "not VTK PolyData"),
    ("big endian", _edit("LittleEndian", "BigEndian"), "big-endian"),
    ("header type", _edit('header_type="UInt32"', 'header_type="UInt16"'), "UInt16"),
    ("compressor", _edit("vtkZLibDataCompressor", "vtkLZ4DataCompressor"), "LZ4"),
    (
        "entities",
        lambda text: text.replace(
            '<?xml version="1.0"?>',
            '<?xml version="1.0"?><!DOCTYPE t [<!ENTITY a "aaaaaaaaaa">]>',
        ),
        "entities",
    ),
    (
        "two pieces",
        lambda text: text.replace("</Piece>", '</Piece><Piece NumberOfPoints="0"/>'),
        "2 PolyData Pieces",
    ),
    *[
        (
            f"NumberOfPoints {bad}",
            _edit('NumberOfPoints="409"', f'NumberOfPoints="{bad}"'),
            "NumberOfPoints",
        )
        for bad in _BAD_POINTS
    ],
    (
        "points 2 components",
        _edit('NumberOfComponents="3"', 'NumberOfComponents="2"'),
        "NumberOfComponents=2",
    ),
    (
        "unsupported type",
        _edit('type="Float32"', 'type="String"'),
        "unsupported type 'String'",
    ),
    (
        "unknown format",
        _edit('format="binary"', 'format="hex"'),
        "unknown DataArray format",
    ),
    (
        "uncompressed size too large",
        _uncompressed(_header_body(2**31, data=_POINTS.tobytes())),
        "declares 2147483648 bytes.*need 4908",
    ),
    (
        "uncompressed data truncated",
        _uncompressed(_header_body(_N, data=_POINTS.tobytes()[:100])),
        "need 4908 bytes, only",
    ),
    ("block size zero", _body("Points", _header_body(1, 0, _N, len(_BLOCK))), "block"),
    (
        "last block beyond block size",
        _body("Points", _header_body(1, 100, _N, len(_BLOCK))),
        r"declares 1 block\(s\) of 100 bytes",
    ),
    (
        "sizes beyond the data",
        _body(
            "Points",
            _header_body(1, 32768, _N, 10**6) + base64.b64encode(_BLOCK).decode(),
        ),
        "only",
    ),
    (
        "block truncated",
        _body(
            "Points",
            _header_body(1, 32768, _N, len(_BLOCK) // 2)
            + base64.b64encode(_BLOCK[: len(_BLOCK) // 2]).decode(),
        ),
        "block 0 is truncated",
    ),
    (
        "block smaller than declared",
        _body(
            "Points",
            _header_body(1, 32768, _N, len(_BLOCK))
            + base64.b64encode(
                zlib.compress(_POINTS.tobytes()[:-12]).ljust(len(_BLOCK), b"\0")
            ).decode(),
        ),
        "block 0",
    ),
    (
        "not zlib",
        _body(
            "Points",
            _header_body(1, 32768, _N, 64) + base64.b64encode(bytes(64)).decode(),
        ),
        "not valid zlib data",
    ),
    ("invalid base64", _body("Points", "AQAAAACAAAAsEwAA!!!!"), "invalid base64|only"),
    (
        "ascii count",
        lambda text: _vtp(*_centerline(), fmt="ascii").replace("10.0 ", "", 1),
        "ascii values",
    ),
    (
        "decreasing offsets",
        _body("offsets", _binary_body(np.array([300, 211], np.int64), True)),
        "non-decreasing",
    ),
    (
        "point index out of range",
        _body(
            "connectivity",
            _binary_body(np.r_[np.arange(408), 409].astype(np.int64), True),
        ),
        "point indices outside",
    ),
    ("float offsets", _float_offsets, "must hold integers"),
    (
        "lines declared but missing",
        _edit('NumberOfLines="2"', 'NumberOfLines="3"'),
        "offsets",
    ),
    (
        "appended not closed",
        lambda text: text + '<AppendedData encoding="raw">_abc',
        "not closed|AppendedData",
    ),
]


@pytest.mark.parametrize(
    "edit, match", [pytest.param(e, m, id=c) for c, e, m in HOSTILE_VTP]
)
def test_read_vtp_refuses_hostile_and_damaged_files(tmp_path, edit, match):
    points, radius, lines = _centerline()
    file = tmp_path / "line.vtp"
    file.write_text(edit(_vtp(points, radius, lines)))
    error = _refused_in_bounded_memory(lambda: read_vtp(file), match)
    assert "line.vtp" in str(error)


def test_read_vtp_huge_declared_counts_hit_the_memory_budget(tmp_path):
    points, radius, lines = _centerline()
    file = tmp_path / "huge.vtp"
    file.write_text(
        _vtp(points, radius, lines).replace(
            'NumberOfPoints="409"', f'NumberOfPoints="{10**15}"'
        )
    )
    _refused_in_bounded_memory(lambda: read_vtp(file), "huge.vtp", MemoryBudgetError)


@pytest.mark.parametrize(
    "fmt, compressed, hsize",
    [
        ("ascii", False, 4),
        ("binary", False, 4),
        ("binary", True, 4),
        ("binary", False, 8),
        ("binary", True, 8),
    ],
)
def test_read_vtp_reads_every_consistent_layout(tmp_path, fmt, compressed, hsize):
    points, radius, lines = _centerline()
    file = tmp_path / "ok.vtp"
    file.write_text(_vtp(points, radius, lines, fmt, compressed, hsize))
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.points, points)
    np.testing.assert_array_equal(
        poly.point_data["MaximumInscribedSphereRadius"], radius
    )
    assert [list(a) for a in poly.lines] == [list(a) for a in lines]
    assert poly.verts == poly.polys == poly.strips == []
    poly.points[0, 0] = -1.0  # writable arrays


def test_read_vtp_appended_raw_compressed_and_empty_arrays(tmp_path):
    points, radius, lines = _centerline()
    blobs, offsets, pos = [], [], 0
    for values in (radius, points):
        raw = values.tobytes()
        block = zlib.compress(raw)
        blob = struct.pack("<4I", 1, 32768, len(raw), len(block)) + block
        offsets.append(pos)
        blobs.append(blob)
        pos += len(blob)
    empty = struct.pack("<3I", 0, 32768, 0)
    offsets.append(pos)
    blobs.append(empty)
    head = (
        '<?xml version="1.0"?><VTKFile type="PolyData" version="0.1" '
        'byte_order="LittleEndian" header_type="UInt32" '
        'compressor="vtkZLibDataCompressor"><PolyData>'
        '<Piece NumberOfPoints="409" NumberOfVerts="0"><PointData>'
        '<DataArray type="Float64" Name="r" format="appended" '
        f'offset="{offsets[0]}"/></PointData><Points>'
        '<DataArray type="Float32" Name="Points" NumberOfComponents="3" '
        f'format="appended" offset="{offsets[1]}"/></Points><Verts>'
        '<DataArray type="Int64" Name="connectivity" format="appended" '
        f'offset="{offsets[2]}"/><DataArray type="Int64" Name="offsets" '
        f'format="appended" offset="{offsets[2]}"/></Verts>'
        '</Piece></PolyData><AppendedData encoding="raw">\n_'
    )
    file = tmp_path / "appended.vtp"
    file.write_bytes(head.encode() + b"".join(blobs) + b"\n</AppendedData></VTKFile>")
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.point_data["r"], radius)
    np.testing.assert_array_equal(poly.points, points)
    assert poly.verts == []


# --------------------------------------------------------------------------- #
# vmtk aorta                                                                   #
# --------------------------------------------------------------------------- #


def _scaled_centerline(point_scale=1.0, radius_scale=1.0):
    points, radius, lines = _centerline()
    return (points * np.float32(point_scale)), radius * radius_scale, lines


def test_vmtk_centerline_in_metres_is_refused(tmp_path):
    metres = _scaled_centerline(1e-3, 1e-3)
    folder = _aorta_folder(
        tmp_path, vtp=_vtp(*metres), csv=_diameter_csv(*metres, scale=1.0)
    )
    with pytest.raises(
        ValueError,
        match=r"aorta-centerline.vtp: the point array 'MaximumInscribedSphereRadius'"
        r".*seems to be in metres; multiply .* by 1000",
    ):
        load_vmtk_aorta(folder)
    # radii in millimetres, points in metres
    folder = _aorta_folder(tmp_path, vtp=_vtp(*_scaled_centerline(1e-3, 1.0)))
    with pytest.raises(ValueError, match="points' bounding box.*metres"):
        load_vmtk_aorta(folder)


def test_vmtk_diameters_in_metres_are_refused(tmp_path):
    points, radius, lines = _centerline()
    folder = _aorta_folder(tmp_path, csv=_diameter_csv(points, radius, lines, 1e-3))
    with pytest.raises(
        ValueError,
        match=r"MISdiameter_221.csv: the arclength range of column 's0_mm'.*metres",
    ):
        load_vmtk_aorta(folder)
    # arclengths in mm, diameters in metres
    csv = _diameter_csv(points, radius, lines).splitlines()
    rows = [[float(v) for v in line.split(",")] for line in csv[1:]]
    rows = [[s0, d0 / 1000, s1, d1 / 1000] for s0, d0, s1, d1 in rows]
    text = csv[0] + "\n" + "\n".join(",".join(map(repr, r)) for r in rows) + "\n"
    folder = _aorta_folder(tmp_path, csv=text)
    with pytest.raises(ValueError, match=r"column 'diam0_mm'.*seems to be in metres"):
        load_vmtk_aorta(folder)


def _csv_with(edit):
    points, radius, lines = _centerline()
    csv = _diameter_csv(points, radius, lines).splitlines()
    header, rows = csv[0], [[float(v) for v in line.split(",")] for line in csv[1:]]
    rows = edit(np.array(rows))
    return (
        header + "\n" + "\n".join(",".join(map(repr, r)) for r in rows.tolist()) + "\n"
    )


def _set(column, value, rows=slice(None)):
    def edit(table):
        table[rows, column] = value
        return table

    return edit


@pytest.mark.parametrize(
    "edit, match",
    [
        pytest.param(
            _set(0, 5.0),
            r"'s0_mm' \(arclength\) must.*increase strictly",
            id="constant",
        ),
        pytest.param(lambda t: t[::-1], r"'s0_mm' \(arclength\) must", id="decreasing"),
        pytest.param(_set(2, 7.0, 100), r"'s1_mm' \(arclength\) must", id="one repeat"),
        pytest.param(
            _set(0, -1.0, 0),
            r"'s0_mm' \(arclength\) must be non-negative",
            id="negative",
        ),
        pytest.param(_set(1, np.nan, 4), r"'diam0_mm', line 6: 'nan' is NaN", id="nan"),
        pytest.param(
            _set(3, np.inf, 4),
            r"'diam1_mm', line 6: 'inf' is NaN or infinite",
            id="inf",
        ),
        pytest.param(
            _set(1, 1e308, 4), r"'diam0_mm' has 1 value\(s\) outside", id="huge"
        ),
        pytest.param(
            _set(1, 5e-324, 4), r"'diam0_mm' has 1 value\(s\) outside", id="denormal"
        ),
        pytest.param(
            lambda t: np.c_[t[:, :1], t[:, 1:2] * 1.5, t[:, 2:]],
            r"'diam0_mm'.*twice the radii of branch 0.*do not belong together",
            id="other diameters",
        ),
        pytest.param(
            lambda t: np.c_[t[:, :1] * 1.2, t[:, 1:]],
            r"'s0_mm' runs from 0 to 120 mm, but branch 0 .* is 100 mm long",
            id="other arclength",
        ),
        pytest.param(
            lambda t: t[:-1], "220 data rows; the published file has 221", id="short"
        ),
        pytest.param(lambda t: np.r_[t, t[-1:]], "more than 221 data rows", id="long"),
    ],
)
def test_vmtk_diameter_csv_faults(tmp_path, edit, match):
    folder = _aorta_folder(tmp_path, csv=_csv_with(edit))
    with pytest.raises(ValueError, match=match) as info:
        load_vmtk_aorta(folder)
    assert "aorta_centerline_MISdiameter_221.csv" in str(info.value)


def test_vmtk_oversized_csv_is_refused_before_parsing(tmp_path):
    csv = _csv_with(lambda t: t)
    folder = _aorta_folder(tmp_path, csv=csv + "#" * (300 * 1024) + "\n")
    with pytest.raises(
        ValueError, match=r"MISdiameter_221.csv has \d+ bytes, more than"
    ):
        load_vmtk_aorta(folder)


def test_vmtk_centerline_counts_are_checked_before_decoding(tmp_path):
    points, radius, lines = _centerline()
    text = _vtp(points[:408], radius[:408], [lines[0], lines[1][:-1]])
    folder = _aorta_folder(tmp_path, vtp=text)
    with pytest.raises(ValueError, match="declares NumberOfPoints=408; 409 expected"):
        load_vmtk_aorta(folder)
    three = [lines[0][:100], lines[0][100:], lines[1]]
    folder = _aorta_folder(tmp_path, vtp=_vtp(points, radius, three))
    with pytest.raises(ValueError, match="has 3 centerline branches"):
        load_vmtk_aorta(folder)


_STL_FACES = 12932


def _binary_stl(n_declared, n_records, vertices=None):
    records = np.zeros(n_records, [("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    if vertices is not None:
        records["v"] = vertices
    return bytes(80) + struct.pack("<I", n_declared) + records.tobytes()


@pytest.mark.parametrize(
    "content, match",
    [
        pytest.param(
            _binary_stl(2**32 - 1, 280), "header announces 4294967295", id="huge count"
        ),
        pytest.param(_binary_stl(100, 100), "declares 100 triangles", id="other count"),
        pytest.param(
            _binary_stl(_STL_FACES, _STL_FACES, np.nan), "non-finite vertex", id="nan"
        ),
        pytest.param(
            _binary_stl(_STL_FACES, _STL_FACES)[:-10], "not a complete", id="truncated"
        ),
        pytest.param(b"", "is empty", id="empty"),
        pytest.param(b"s0_mm,diam0_mm\n1,2\n", "not an STL file", id="csv content"),
        pytest.param(
            b"solid x\n" + b"facet normal 0 0 0\n" * (_STL_FACES * 60),
            r"has \d+ bytes, more than an STL of the aorta",
            id="oversized ascii",
        ),
    ],
)
def test_vmtk_surface_headers(tmp_path, content, match):
    pytest.importorskip("trimesh")
    folder = _aorta_folder(tmp_path, stl=content)
    with pytest.raises(ValueError, match="aorta-surface.stl.*" + match):
        load_vmtk_aorta(folder)


def _vtp_from_polydata(poly, scale):
    return _vtp(
        (poly.points * scale).astype(np.float32),
        poly.point_data["MaximumInscribedSphereRadius"] * scale,
        poly.lines,
    )


def _stl_scaled(data, scale):
    records = np.frombuffer(
        data, [("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")], offset=84
    ).copy()
    records["v"] *= np.float32(scale)
    return data[:84] + records.tobytes()


def test_vmtk_real_aorta_in_metres_is_refused(tmp_path):
    """The real surface, centerline and diameters divided by 1000."""
    pytest.importorskip("trimesh")
    source = shared_data("aaa", "vmtk_aorta")
    poly = read_vtp(source / "aorta-centerline.vtp")
    csv = (source / "aorta_centerline_MISdiameter_221.csv").read_text().splitlines()
    rows = np.array([[float(v) for v in line.split(",")] for line in csv[1:]])
    stl = (source / "aorta-surface.stl").read_bytes()

    def write(vtp_scale, csv_scale, stl_scale):
        (tmp_path / "aorta-centerline.vtp").write_text(
            _vtp_from_polydata(poly, vtp_scale)
        )
        (tmp_path / "aorta_centerline_MISdiameter_221.csv").write_text(
            csv[0]
            + "\n"
            + "\n".join(",".join(map(repr, r)) for r in (rows * csv_scale).tolist())
            + "\n"
        )
        (tmp_path / "aorta-surface.stl").write_bytes(_stl_scaled(stl, stl_scale))

    write(1.0, 1.0, 1.0)  # the rewritten files load
    aorta = load_vmtk_aorta(tmp_path)
    np.testing.assert_allclose(aorta.diameter[:, -1], rows[-1, [1, 3]])
    for scales, name in [
        ((1e-3, 1e-3, 1e-3), "aorta-centerline.vtp"),
        ((1.0, 1e-3, 1.0), "aorta_centerline_MISdiameter_221.csv"),
        ((1.0, 1.0, 1e-3), "aorta-surface.stl"),
    ]:
        write(*scales)
        with pytest.raises(ValueError, match=f"{name}.*seems to be in metres"):
            load_vmtk_aorta(tmp_path)


# --------------------------------------------------------------------------- #
# Chichester screening                                                         #
# --------------------------------------------------------------------------- #


def _screening_tables():
    """Synthetic full (4,337 rows, 838 men) and subset (788 rows, 113 men) tables."""
    full = ["ptnum,age,diam,state"]
    k = 0
    for p in range(1, 839):
        n = 6 if p <= 147 else 5
        for j in range(n):
            age = 60.0 if j == 0 else 64.0 + j + p / 1000
            diam = 29 if j == 0 else (0 if k % 400 == 1 and k < 4000 else 28 + j)
            full.append(f"{p},{age!r},{diam},{1 + (j > 2)}")
            k += 1
    sub = ["ptnum,age,diam,state,t,d0"]
    for p in range(1, 114):
        n = 7 if p <= 110 else 6
        for j in range(n):
            sub.append(f"{p},{65.0 + j!r},{30 + j},{2 + (j > 3)},{float(j)!r},30")
    return full, sub


def _screening_folder(tmp_path, full_edit=None, sub_edit=None):
    full, sub = _screening_tables()
    full = full_edit(full) if full_edit else full
    sub = sub_edit(sub) if sub_edit else sub
    (tmp_path / "aneur.csv").write_text("\n".join(full) + "\n")
    (tmp_path / "aneur_aaa_subset_ge30mm_ge3scans.csv").write_text(
        "\n".join(sub) + "\n"
    )
    return tmp_path


def test_synthetic_screening_folder_loads(tmp_path):
    data = load_aneurysm_screening(_screening_folder(tmp_path))
    assert data.data.shape == (788, 2)
    assert data.patient.dtype == np.int64 and data.state.dtype == np.int64
    assert len(np.unique(data.patient)) == 113
    assert len(np.unique(data.full.patient)) == 838
    assert data.full.n_missing_diameter == 10
    assert len(data.full.patient) == 4327
    assert data.full.artificial.sum() == 838
    np.testing.assert_array_equal(data.data[:, 0], data.patient)


def _row(k, text):
    """Replace data row ``k`` (1-based) of a table."""
    return lambda lines: lines[:k] + [text] + lines[k + 1 :]


@pytest.mark.parametrize(
    "full_edit, sub_edit, match",
    [
        pytest.param(
            _row(2, "1.5,65.0,29,1"),
            None,
            r"aneur.csv: column 'ptnum', line 3: '1.5' is not an integer",
            id="ptnum 1.5",
        ),
        pytest.param(
            _row(2, "1,65.0,29,2.5"),
            None,
            r"column 'state', line 3: '2.5' is not an integer",
            id="state 2.5",
        ),
        pytest.param(
            None,
            _row(1, "1.5,65.0,30,2,0.0,30"),
            r"subset_ge30mm_ge3scans.csv: column 'ptnum', line 2",
            id="subset ptnum",
        ),
        pytest.param(
            _row(2, "1,65.0,29,nan"),
            None,
            r"column 'state', line 3: 'nan' is not an integer",
            id="state nan",
        ),
        pytest.param(
            _row(2, "1e300,65.0,29,1"),
            None,
            r"column 'ptnum', line 3: '1e300'",
            id="ptnum huge",
        ),
        pytest.param(
            _row(2, f"{2**64},65.0,29,1"),
            None,
            r"'ptnum', line 3: '\d+' does not fit in a 64-bit",
            id="ptnum beyond int64",
        ),
        pytest.param(
            _row(2, "1,nan,29,1"),
            None,
            r"column 'age', line 3: 'nan' is NaN",
            id="age nan",
        ),
        pytest.param(
            _row(2, "1,inf,29,1"),
            None,
            r"column 'age', line 3: 'inf' is NaN or infinite",
            id="age inf",
        ),
        pytest.param(
            _row(2, "1,1e308,29,1"),
            None,
            r"'age'.*plausible range of ages",
            id="age huge",
        ),
        pytest.param(
            _row(2, "1,5e-324,29,1"),
            None,
            r"'age'.*plausible range of ages",
            id="age denormal",
        ),
        pytest.param(
            _row(2, "1,65.0,1e308,1"),
            None,
            r"'diam'.*plausible range of diameters",
            id="diam huge",
        ),
        pytest.param(
            _row(2, "1,65.0,5e-324,1"),
            None,
            r"'diam' has 1 value\(s\) between 0 and 1 mm",
            id="diam denormal",
        ),
        pytest.param(
            _row(2, "1,65.0,29,7"), None, r"'state'.*msm states", id="state 7"
        ),
        pytest.param(
            None,
            _row(1, "1,65.0,30,2,-1.0,30"),
            r"'t'.*years since the first scan",
            id="t negative",
        ),
        pytest.param(
            None, _row(1, "1,65.0,30,2,1e308,30"), r"'t'.*years since", id="t huge"
        ),
        pytest.param(
            None,
            _row(1, "1,65.0,30,2,0.0,5e-324"),
            r"'d0'.*first diameters",
            id="d0 denormal",
        ),
        pytest.param(
            _row(3, "1,65.001,29,1"),
            None,
            r"patient 1 has two rows at age 65.001 \(data rows 2 and 3\)",
            id="duplicate scan",
        ),
        pytest.param(
            lambda lines: lines + ["900,70.0,30,1"],
            None,
            "more than 4337 data rows",
            id="extra row",
        ),
        pytest.param(
            lambda lines: lines[:-1],
            None,
            "4336 data rows; the published file has 4337",
            id="missing row",
        ),
        pytest.param(
            lambda lines: [lines[0] + ",age"] + [r + ",1" for r in lines[1:]],
            None,
            "the column.*age twice",
            id="repeated column",
        ),
        pytest.param(
            lambda lines: lines[:1] + [r[:-2] for r in lines[1:]],
            None,
            "data row 1 .* has 3 field",
            id="ragged",
        ),
        pytest.param(
            lambda lines: lines + ["#" * 5_000_000],
            None,
            r"aneur.csv has \d+ bytes, more than a CSV of 4337 rows",
            id="oversized",
        ),
    ],
)
def test_screening_faults(tmp_path, full_edit, sub_edit, match):
    folder = _screening_folder(tmp_path, full_edit, sub_edit)
    with pytest.raises(ValueError, match=match):
        load_aneurysm_screening(folder)


def test_screening_in_metres_is_refused(tmp_path):
    def metres(lines):
        out = [lines[0]]
        for line in lines[1:]:
            p, age, diam, state = line.split(",")
            out.append(f"{p},{age},{int(diam) / 1000!r},{state}")
        return out

    with pytest.raises(
        ValueError, match="aneur.csv: column 'diam'.*seems to be in metres"
    ):
        load_aneurysm_screening(_screening_folder(tmp_path, full_edit=metres))


def _relabel(mapping):
    def edit(lines):
        out = [lines[0]]
        for line in lines[1:]:
            p, rest = line.split(",", 1)
            out.append(f"{mapping.get(int(p), int(p))},{rest}")
        return out

    return edit


def test_screening_patient_ids_are_exact_labels(tmp_path):
    # 2**53 - 1 and 2**53 stay distinct and exact, in patient and in data[:, 0]
    big = {1: 2**53 - 1, 2: 2**53}
    data = load_aneurysm_screening(
        _screening_folder(tmp_path, _relabel(big), _relabel(big))
    )
    assert {2**53 - 1, 2**53} <= set(data.patient.tolist())
    assert {2**53 - 1, 2**53} <= set(data.full.patient.tolist())
    assert len(np.unique(data.patient)) == 113
    assert len(np.unique(data.full.patient)) == 838
    np.testing.assert_array_equal(data.data[:, 0].astype(np.int64), data.patient)
    np.testing.assert_array_equal(
        data.full.data[:, 0].astype(np.int64), data.full.patient
    )
    # 2**60 and 2**60 + 1 are distinct ids that no float64 column can hold apart
    huge = {1: 2**60, 2: 2**60 + 1}
    with pytest.raises(
        ValueError,
        match=r"column 'ptnum', data row \d+: the patient id 11529215046068469\d\d",
    ):
        load_aneurysm_screening(_screening_folder(tmp_path, _relabel(huge), None))
    # a decimal id is read exactly (2**53 + 1, never rounded to 2**53) and refused
    with pytest.raises(
        ValueError,
        match=r"aneur.csv: column 'ptnum', data row 1: the patient id "
        r"9007199254740993 exceeds 2\*\*53",
    ):
        load_aneurysm_screening(
            _screening_folder(tmp_path, _row(1, "9007199254740993.0,60.0,29,1"))
        )


# --------------------------------------------------------------------------- #
# Victoria Park                                                                #
# --------------------------------------------------------------------------- #


def _victoria(folder, n=50, **variables):
    time = 1000.0 + 25.0 * np.arange(n)
    dr = {"time": time, "speed": np.full(n, 2.0), "steering": np.full(n, 0.1)}
    gps = {"timeGps": time[:5], "Lo_m": np.arange(5.0), "La_m": -np.arange(5.0)}
    for name, value in variables.items():
        (dr if name in dr else gps)[name] = value
    savemat(folder / "aa3_dr.mat", dr)
    savemat(folder / "aa3_gpsx.mat", gps)
    return folder


def test_victoria_park_synthetic_numbers(tmp_path):
    data = load_victoria_park(_victoria(tmp_path))
    expected = 2.0 / (1.0 - np.tan(0.1) * 0.76 / 2.83)
    np.testing.assert_allclose(data.controls[:, 0], expected)
    np.testing.assert_allclose(data.controls[1:, 2], 0.025)
    np.testing.assert_array_equal(data.gps_row, np.arange(5))
    np.testing.assert_array_equal(
        data.X[:5, :2], np.c_[np.arange(5.0), -np.arange(5.0)]
    )
    for flag in (False, np.False_):
        plain = load_victoria_park(tmp_path, speed_correction=flag)
        np.testing.assert_array_equal(plain.controls[:, 0], plain.speed)
    assert load_victoria_park(tmp_path, speed_correction=np.True_).controls[0, 0] == (
        pytest.approx(expected)
    )


@pytest.mark.parametrize(
    "value", [np.nan, np.inf, -np.inf, 1e308, 5e-324, 1, 0, 1.0, "yes", None, [True]]
)
def test_victoria_park_speed_correction_must_be_a_bool(tmp_path, value):
    with pytest.raises(TypeError, match="speed_correction must be a bool"):
        load_victoria_park(_victoria(tmp_path), speed_correction=value)


@pytest.mark.parametrize(
    "name", ["time", "speed", "steering", "timeGps", "Lo_m", "La_m"]
)
def test_victoria_park_complex_variables_are_refused(tmp_path, name):
    n = 50 if name in ("time", "speed", "steering") else 5
    base = {
        "time": 1000.0 + 25.0 * np.arange(n),
        "timeGps": 1000.0 + 25.0 * np.arange(n),
    }
    value = base.get(name, np.ones(n)) + 1e-3j
    with pytest.raises(ValueError, match=f"variable {name} is complex"):
        load_victoria_park(_victoria(tmp_path, **{name: value}))


@pytest.mark.parametrize(
    "variables, match",
    [
        pytest.param(
            {"timeGps": 1e7 + 25.0 * np.arange(5)},
            r"aa3_gpsx.mat: no GPS fix falls inside the drive: timeGps spans \[1e\+07, 1\.00001e\+07\] ms.*spans \[1000, 2225\] ms",
            id="gps after",
        ),
        pytest.param(
            {"timeGps": 1.0 + 0.025 * np.arange(5)},
            "no GPS fix falls inside",
            id="gps in seconds",
        ),
        pytest.param(
            {"timeGps": 1000.0 + 25.0 * np.arange(5)[::-1]},
            "GPS time stamps timeGps must increase",
            id="gps decreasing",
        ),
        pytest.param(
            {"time": 1e300 + 25.0 * np.arange(50)},
            r"a time stamp \(ms\) of 1e\+300",
            id="time huge",
        ),
        pytest.param(
            {"steering": "a" * 50}, "variable steering is not numeric", id="char"
        ),
        pytest.param(
            {"speed": np.ones((50, 3))},
            r"variable speed is a \(50, 3\) matrix",
            id="matrix",
        ),
        pytest.param(
            {"Lo_m": np.array([1.0, np.nan, 2, 3, 4])}, "Lo_m holds NaN", id="gps nan"
        ),
        pytest.param(
            {"La_m": np.full(5, 1e308)}, r"La_m \(m\) of 1e\+308", id="gps huge"
        ),
        pytest.param(
            {"steering": np.full(50, 5e-324)}, None, id="denormal steering is read"
        ),
    ],
)
def test_victoria_park_variable_faults(tmp_path, variables, match):
    folder = _victoria(tmp_path, **variables)
    if match is None:
        data = load_victoria_park(folder)
        np.testing.assert_allclose(data.controls[:, 0], 2.0)
        return
    with pytest.raises(ValueError, match=match):
        load_victoria_park(folder)


def _mat_bytes(variables, compressed):
    buffer = io.BytesIO()
    savemat(buffer, variables, do_compression=compressed)
    return buffer.getvalue()


def _cut_stream(raw, n):
    """A compressed MAT-file whose zlib stream lacks its last ``n`` bytes."""
    (size,) = struct.unpack("<I", raw[132:136])
    return raw[:132] + struct.pack("<I", size - n) + raw[136:-n]


def _lying_speed(kind):
    """A compressed MAT-file whose variable ``speed`` has a hostile header."""
    raw = _mat_bytes({"speed": np.ones(10)}, compressed=True)
    inner = zlib.decompress(raw[136:])
    data_tag = struct.pack("<II", 9, 80)  # miDOUBLE, 10 values
    dims_tag = struct.pack("<IIii", 5, 8, 1, 10)
    if kind == "data size":
        inner = inner.replace(data_tag, struct.pack("<II", 9, 2**31))
    elif kind == "dimensions":
        inner = inner.replace(dims_tag, struct.pack("<IIii", 5, 8, 100_000, 100_000))
    elif kind == "dimensions small":
        inner = inner.replace(dims_tag, struct.pack("<IIii", 5, 8, 1000, 1000))
    stream = zlib.compress(inner)
    if kind == "bomb":
        compressor = zlib.compressobj(9)
        stream = compressor.compress(inner) + compressor.compress(bytes(256 * MiB))
        stream += compressor.flush()
    return raw[:128] + struct.pack("<II", 15, len(stream)) + stream


@pytest.mark.parametrize(
    "content, match, exc",
    [
        pytest.param(
            _lying_speed("data size"),
            r"variable 'speed' declares 1 x 10 values, but its data element declares 2147483648 bytes",
            ValueError,
            id="data size",
        ),
        pytest.param(
            _lying_speed("dimensions"),
            r"variable 'speed' of .*aa3_dr.mat \(100000 x 100000\)",
            MemoryBudgetError,
            id="dimensions",
        ),
        pytest.param(
            _lying_speed("dimensions small"),
            r"declares 1000 x 1000 values",
            ValueError,
            id="dimensions small",
        ),
        pytest.param(
            _lying_speed("bomb"),
            "inflates to more than the 136 bytes",
            ValueError,
            id="bomb",
        ),
        pytest.param(
            _mat_bytes({"speed": np.ones(10)}, False)[:-40],
            "element 0 at byte 128 declares 136 bytes, only 96 remain",
            ValueError,
            id="truncated",
        ),
        pytest.param(
            _mat_bytes({"speed": np.ones(10)}, True)[:-10],
            "element 0 at byte 128 declares 47 bytes, only 37 remain",
            ValueError,
            id="truncated compressed",
        ),
        pytest.param(
            _cut_stream(_mat_bytes({"speed": np.ones(10)}, True), 10),
            "variable 0 is truncated",
            ValueError,
            id="cut zlib stream",
        ),
        pytest.param(
            b"MATLAB 7.3 MAT-file".ljust(124) + b"\x00\x02IM",
            "v7.3",
            ValueError,
            id="v7.3",
        ),
        pytest.param(
            b"\x00\x00\x00\x00" + struct.pack("<4i", 10**6, 10**6, 0, 6) + b"speed\x00",
            "needs 8000000000000 bytes",
            ValueError,
            id="v4 huge",
        ),
        pytest.param(
            b"solid x\nfacet normal 0 0 1\n" * 10,
            "no MAT-file header",
            ValueError,
            id="stl content",
        ),
    ],
)
def test_victoria_park_hostile_mat_headers(tmp_path, content, match, exc):
    folder = _victoria(tmp_path)
    (folder / "aa3_dr.mat").write_bytes(content)
    error = _refused_in_bounded_memory(lambda: load_victoria_park(folder), match, exc)
    assert "aa3_dr.mat" in str(error)


def test_victoria_park_reads_compressed_and_v4_files(tmp_path):
    folder = _victoria(tmp_path)
    expected = load_victoria_park(folder)
    variables = {
        "time": 1000.0 + 25.0 * np.arange(50),
        "speed": np.full(50, 2.0),
        "steering": np.full(50, 0.1),
    }
    for kwargs in ({"do_compression": True}, {"format": "4"}):
        savemat(folder / "aa3_dr.mat", variables, **kwargs)
        np.testing.assert_array_equal(load_victoria_park(folder).X, expected.X)


# --------------------------------------------------------------------------- #
# TUC Labyrinth                                                                #
# --------------------------------------------------------------------------- #

_ANCHORS = {
    105: (-0.02, -0.01),
    107: (-0.02, 2.365),
    108: (2.385, 2.36),
    109: (2.385, -0.005),
}


def _tuc(folder, distance="0.3", variance="0.01", ids=(105, 107, 108, 109), times=None):
    times = times or [0.1, 0.2, 0.3, 0.4]
    lines, truth = [], []
    for k, (t, anchor) in enumerate(zip(times, ids)):
        x, y = _ANCHORS.get(anchor, (1.0, 1.0))
        lines.append(f"range2 {t} {1.5 + k / 10} {variance} {x} {y} {anchor} 0")
        d = distance if isinstance(distance, str) else distance[k]
        lines.append(f"odom2diff {t} 0.2 {0.1 * k} 0.0 {d}")
        truth.append(f"point2 {t} {1.0 + k / 10} 2.0 0 0 0 0")
    (folder / "Indoor_UWB_Input.txt").write_text("\n".join(lines) + "\n")
    (folder / "Indoor_UWB_GT.txt").write_text("\n".join(truth) + "\n")
    return folder


def test_tuc_synthetic_numbers(tmp_path):
    data = load_tuc_labyrinth(_tuc(tmp_path))
    v_l = 0.1 * np.arange(4)
    np.testing.assert_allclose(data.controls[:, 0], (0.2 + v_l) / 2)
    np.testing.assert_allclose(data.controls[:, 1], (0.2 - v_l) / 0.3)
    np.testing.assert_allclose(data.controls[1:, 2], 0.1)
    np.testing.assert_array_equal(data.beacon_ids, [105, 107, 108, 109])
    np.testing.assert_allclose(np.diag(data.ranges), [1.5, 1.6, 1.7, 1.8])


@pytest.mark.parametrize(
    "distance, match",
    [
        ("1e-320", r"wheel distance of 9.99989e-321 m, outside the plausible"),
        ("5e-324", "wheel distance of 4.94066e-324 m"),
        ("0", "wheel distance of 0 m"),
        ("-0.3", "wheel distance of -0.3 m"),
        ("1e308", "wheel distance of 1e\\+308 m"),
        ("nan", "odom2diff record 1 holds NaN or infinity"),
        ("inf", "odom2diff record 1 holds NaN or infinity"),
        (
            ["0.3", "0.3", "0.31", "0.3"],
            "wheel distance is 0.3 m in record 1 but 0.31 m in record 3",
        ),
    ],
)
def test_tuc_wheel_distance_faults(tmp_path, distance, match):
    with pytest.raises(ValueError, match="Indoor_UWB_Input.txt.*" + match):
        load_tuc_labyrinth(_tuc(tmp_path, distance=distance))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        pytest.param(
            {"variance": "1e-320"},
            "range2 record 1 has a variance of 9.99989e-321",
            id="variance denormal",
        ),
        pytest.param({"variance": "0"}, "variance of 0 m", id="variance zero"),
        pytest.param({"variance": "1e300"}, "variance of 1e\\+300", id="variance huge"),
        pytest.param(
            {"ids": (105, 107.5, 108, 109)},
            "the anchor id '107.5' of a range2 record is not an integer",
            id="id 107.5",
        ),
        pytest.param({"ids": (105, "abc", 108, 109)}, "anchor id 'abc'", id="id text"),
        pytest.param(
            {"times": [0.1, 0.1, 0.3, 0.4]},
            "point2 time stamps must increase",
            id="repeated time",
        ),
        pytest.param(
            {"times": [0.1, 0.2, 0.3, 1e300]},
            r"a point2 time stamp \(s\) of 1e\+300",
            id="time huge",
        ),
    ],
)
def test_tuc_record_faults(tmp_path, kwargs, match):
    with pytest.raises(ValueError, match=match):
        load_tuc_labyrinth(_tuc(tmp_path, **kwargs))


def test_tuc_anchor_moved_between_records(tmp_path):
    folder = _tuc(tmp_path)
    text = (folder / "Indoor_UWB_Input.txt").read_text()
    text += "range2 0.5 1.0 0.01 9.0 9.0 105 0\nodom2diff 0.5 0.2 0.2 0.0 0.3\n"
    (folder / "Indoor_UWB_Input.txt").write_text(text)
    with open(folder / "Indoor_UWB_GT.txt", "a") as handle:
        handle.write("point2 0.5 1.5 2.0 0 0 0 0\n")
    with pytest.raises(
        ValueError,
        match=r"anchor 105 is at \(9, 9\) in range2 record 5 but at \(-0.02, -0.01\) in record 1",
    ):
        load_tuc_labyrinth(folder)


def test_tuc_two_records_at_one_time_stamp(tmp_path):
    folder = _tuc(tmp_path)
    text = (folder / "Indoor_UWB_Input.txt").read_text()
    (folder / "Indoor_UWB_Input.txt").write_text(
        text.replace("range2 0.2 ", "range2 0.1 ")
    )
    with pytest.raises(
        ValueError, match="two range2 records have the time stamp 0.1 s"
    ):
        load_tuc_labyrinth(folder)


def test_tuc_large_anchor_ids_stay_distinct(tmp_path):
    ids = (2**60, 2**60 + 1, 2**62, 7)
    folder = _tuc(tmp_path, ids=ids)
    data = load_tuc_labyrinth(folder)
    assert data.beacon_ids.dtype == np.int64
    np.testing.assert_array_equal(data.beacon_ids, sorted(ids))
    assert data.feature_names[:4] == [f"r_{i}" for i in sorted(ids)]
    assert np.all(np.isfinite(data.ranges).sum(axis=0) == 1)


# --------------------------------------------------------------------------- #
# Paths, file kinds, unmodified inputs                                         #
# --------------------------------------------------------------------------- #


def _valid_folder(tmp_path, loader):
    if loader is load_aneurysm_screening:
        return _screening_folder(tmp_path)
    if loader is load_vmtk_aorta:
        return _aorta_folder(tmp_path)
    if loader is load_victoria_park:
        return _victoria(tmp_path)
    return _tuc(tmp_path)


_FILES = {
    load_aneurysm_screening: ["aneur.csv", "aneur_aaa_subset_ge30mm_ge3scans.csv"],
    load_vmtk_aorta: [
        "aorta-centerline.vtp",
        "aorta_centerline_MISdiameter_221.csv",
        "aorta-surface.stl",
    ],
    load_victoria_park: ["aa3_dr.mat", "aa3_gpsx.mat"],
    load_tuc_labyrinth: ["Indoor_UWB_Input.txt", "Indoor_UWB_GT.txt"],
}
_CASES = [(loader, name) for loader, names in _FILES.items() for name in names]
_IDS = [name for _, name in _CASES]


@pytest.mark.parametrize(
    "loader, argument",
    [(loader, "path") for loader in _FILES] + [(read_vtp, "file")],
)
@pytest.mark.parametrize(
    "value", [np.nan, np.inf, 1e308, 5e-324, 3, None, b"folder", ["folder"]]
)
def test_path_argument_types(loader, argument, value):
    with pytest.raises(TypeError, match=f"{argument} must be a str or os.PathLike"):
        loader(value)


@pytest.mark.parametrize("loader", [*_FILES, read_vtp])
def test_empty_and_missing_paths(tmp_path, loader):
    with pytest.raises(ValueError, match="empty|non-empty"):
        loader("")
    with pytest.raises(FileNotFoundError, match="nowhere"):
        loader(tmp_path / "nowhere")


@pytest.mark.parametrize("loader", list(_FILES))
def test_a_file_in_place_of_the_folder(tmp_path, loader):
    (tmp_path / "file.txt").write_text("x")
    with pytest.raises(ValueError, match="path must be a folder.*file.txt is a file"):
        loader(tmp_path / "file.txt")


@pytest.mark.parametrize("loader, name", _CASES, ids=_IDS)
def test_a_directory_in_place_of_a_file(tmp_path, loader, name):
    folder = _valid_folder(tmp_path, loader)
    (folder / name).unlink()
    (folder / name).mkdir()
    with pytest.raises(ValueError, match=f"{name} is a directory, not a file"):
        loader(folder)


@pytest.mark.parametrize("loader, name", _CASES, ids=_IDS)
def test_a_missing_file_is_named(tmp_path, loader, name):
    folder = _valid_folder(tmp_path, loader)
    (folder / name).unlink()
    with pytest.raises(FileNotFoundError, match=f"lacks.*{name}"):
        loader(folder)


@pytest.mark.parametrize("damage", ["empty", "truncated", "wrong content"])
@pytest.mark.parametrize("loader, name", _CASES, ids=_IDS)
def test_empty_truncated_and_foreign_files_are_named(tmp_path, loader, name, damage):
    if name.endswith(".stl"):
        pytest.importorskip("trimesh")
    folder = _valid_folder(tmp_path, loader)
    file = folder / name
    data = file.read_bytes()
    if damage == "empty":
        file.write_bytes(b"")
    elif damage == "truncated":
        file.write_bytes(data[: len(data) // 3])
    else:  # a file of another format under this name
        foreign = {
            "csv": b'<?xml version="1.0"?><VTKFile type="PolyData"/>',
            "vtp": b"ptnum,age,diam,state\n1,60.0,29,1\n",
            "stl": b"ptnum,age,diam,state\n1,60.0,29,1\n",
            "mat": b"ptnum,age,diam,state\n1,60.0,29,1\n" * 10,
            "txt": _mat_bytes({"speed": np.ones(3)}, False),
        }
        file.write_bytes(foreign[name.rsplit(".")[-1]])
    with pytest.raises(ValueError, match=name):
        loader(folder)


def _digests(folder):
    return {
        p.name: hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.iterdir())
        if p.is_file()
    }


@pytest.mark.parametrize(
    "loader", [load_aneurysm_screening, load_victoria_park, load_tuc_labyrinth]
)
def test_inputs_are_never_modified(tmp_path, loader):
    folder = _valid_folder(tmp_path, loader)
    before = _digests(folder)
    first = loader(folder)
    assert _digests(folder) == before
    # the returned arrays are copies: editing them changes no later load
    key = "X" if loader is not load_aneurysm_screening else "data"
    expected = first[key].copy()
    first[key][...] = 12345.678
    np.testing.assert_array_equal(loader(folder)[key], expected)
    assert _digests(folder) == before
