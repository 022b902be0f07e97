"""Loaders of the real AAA data: the Chichester screening trial and the vmtk aorta."""

import base64
import struct
import zlib

import numpy as np
import pytest
from _paths import shared_data

from sklearn_predmodels.datasets import load_aneurysm_screening, load_vmtk_aorta
from sklearn_predmodels.datasets._aaa_loaders import read_vtp


def test_load_aneurysm_screening():
    data = load_aneurysm_screening(shared_data("aaa", "msm_aneur"))
    assert data.data.shape == (788, 2)
    assert data.target.shape == (788,)
    assert len(np.unique(data.patient)) == 113
    # 4,337 rows recorded, the 10 with diam == 0 (missing) dropped and counted
    assert len(data.full.patient) == 4327
    assert data.full.n_missing_diameter == 10
    assert data.full.diameter.min() > 0
    assert data.full.data.shape == (4327, 2)
    np.testing.assert_array_equal(data.full.target, data.full.diameter)
    assert len(np.unique(data.full.patient)) == 838
    assert data.full.artificial.sum() == 838
    np.testing.assert_array_equal(data.data[:, 0], data.patient)
    np.testing.assert_array_equal(data.data[:, 1], data.t)
    for p in np.unique(data.patient):
        rows = data.patient == p
        assert rows.sum() >= 3
        assert data.t[rows][0] == 0.0 and np.all(np.diff(data.t[rows]) > 0)
        assert data.diameter[rows][0] == data.d0[rows][0]
        assert np.sum(data.diameter[rows] >= 30) >= 3
    assert data.target.min() >= 30
    # every patient of the full table starts with the artificial row at age 60
    firsts = np.r_[True, np.diff(data.full.patient) != 0]
    assert np.all(data.full.age[firsts] == 60.0)


def test_load_aneurysm_screening_bad_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="lacks"):
        load_aneurysm_screening(tmp_path)
    with pytest.raises(FileNotFoundError, match="not a folder"):
        load_aneurysm_screening(tmp_path / "nowhere")
    with pytest.raises(TypeError, match="path"):
        load_aneurysm_screening(3)


def test_load_vmtk_aorta():
    aorta = load_vmtk_aorta(shared_data("aaa", "vmtk_aorta"))
    assert aorta.mesh.vertices.shape == (6468, 3)
    assert aorta.mesh.faces.shape == (12932, 3)
    assert aorta.mesh.is_watertight
    cl = aorta.centerline
    assert cl.points.shape == (409, 3)
    assert [len(b) for b in cl.branches] == [211, 198]
    # the RangeMin / RangeMax that vtk wrote in the file's XML
    assert cl.radius.min() == pytest.approx(2.7758680852, abs=1e-9)
    assert cl.radius.max() == pytest.approx(7.5780218521, abs=1e-9)
    assert cl.point_data["EdgePCoordArray"].max() == pytest.approx(0.996)
    # both branches start at the inlet
    np.testing.assert_array_equal(
        cl.points[cl.branches[0][0]], cl.points[cl.branches[1][0]]
    )
    assert aorta.s.shape == aorta.diameter.shape == (2, 221)
    # the CSV is the vtp radius x 2 resampled along each branch: the parsed binary
    # arrays reproduce it
    for b, branch in enumerate(cl.branches):
        P = cl.points[branch]
        s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
        assert s[-1] == pytest.approx(aorta.s[b, -1], abs=1e-3)
        resampled = 2 * np.interp(aorta.s[b], s, cl.radius[branch])
        np.testing.assert_allclose(resampled, aorta.diameter[b], atol=1e-3)


def _data_array(values, vtk_type, fmt, compressed=False, n_comp=1):
    values = np.asarray(values)
    raw = values.tobytes()
    if fmt == "ascii":
        body = " ".join(str(v) for v in values.ravel())
    elif compressed:
        block = zlib.compress(raw)
        header = struct.pack("<4I", 1, len(raw), len(raw), len(block))
        body = base64.b64encode(header).decode() + base64.b64encode(block).decode()
    else:
        body = base64.b64encode(struct.pack("<I", len(raw)) + raw).decode()
    return (
        f'<DataArray type="{vtk_type}" Name="a" NumberOfComponents="{n_comp}" '
        f'format="{fmt}">{body}</DataArray>'
    )


@pytest.mark.parametrize(
    "fmt, compressed", [("ascii", False), ("binary", False), ("binary", True)]
)
def test_read_vtp_formats(tmp_path, fmt, compressed):
    points = np.arange(12, dtype=np.float32).reshape(4, 3)
    radius = np.array([1.0, 2.0, 3.5, 4.0])
    conn = np.array([0, 1, 2, 3], dtype=np.int64)
    offsets = np.array([2, 4], dtype=np.int64)
    compressor = ' compressor="vtkZLibDataCompressor"' if compressed else ""
    text = (
        f'<?xml version="1.0"?><VTKFile type="PolyData" version="0.1" '
        f'byte_order="LittleEndian" header_type="UInt32"{compressor}><PolyData>'
        '<Piece NumberOfPoints="4" NumberOfLines="2"><PointData>'
        + _data_array(radius, "Float64", fmt, compressed).replace(
            'Name="a"', 'Name="r"'
        )
        + "</PointData><Points>"
        + _data_array(points, "Float32", fmt, compressed, n_comp=3)
        + "</Points><Lines>"
        + _data_array(conn, "Int64", fmt, compressed).replace('"a"', '"connectivity"')
        + _data_array(offsets, "Int64", fmt, compressed).replace('"a"', '"offsets"')
        + "</Lines></Piece></PolyData></VTKFile>"
    )
    file = tmp_path / "line.vtp"
    file.write_text(text)
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.points, points)
    np.testing.assert_array_equal(poly.point_data["r"], radius)
    assert [list(line) for line in poly.lines] == [[0, 1], [2, 3]]


def test_read_vtp_appended_raw(tmp_path):
    radius = np.array([1.0, 2.0, 3.0])
    points = np.arange(9, dtype=np.float64).reshape(3, 3)
    blocks, offsets, pos = [], [], 0
    for arr in (radius, points):
        raw = struct.pack("<I", arr.nbytes) + arr.tobytes()
        offsets.append(pos)
        blocks.append(raw)
        pos += len(raw)
    head = (
        '<?xml version="1.0"?><VTKFile type="PolyData" version="0.1" '
        'byte_order="LittleEndian" header_type="UInt32"><PolyData>'
        '<Piece NumberOfPoints="3" NumberOfLines="0"><PointData>'
        f'<DataArray type="Float64" Name="r" format="appended" offset="{offsets[0]}"/>'
        "</PointData><Points>"
        '<DataArray type="Float64" Name="Points" NumberOfComponents="3" '
        f'format="appended" offset="{offsets[1]}"/>'
        '</Points></Piece></PolyData><AppendedData encoding="raw">_'
    )
    file = tmp_path / "appended.vtp"
    file.write_bytes(head.encode() + b"".join(blocks) + b"</AppendedData></VTKFile>")
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.point_data["r"], radius)
    np.testing.assert_array_equal(poly.points, points)


def _b64_block(arr, compressed, separate):
    raw = arr.tobytes()
    if compressed:
        block = zlib.compress(raw)
        header = struct.pack("<4I", 1, len(raw), len(raw), len(block))
        return base64.b64encode(header).decode() + base64.b64encode(block).decode()
    if separate:
        return (
            base64.b64encode(struct.pack("<I", len(raw))).decode()
            + base64.b64encode(raw).decode()
        )
    return base64.b64encode(struct.pack("<I", len(raw)) + raw).decode()


@pytest.mark.parametrize(
    "compressed, separate", [(False, False), (False, True), (True, True)]
)
def test_read_vtp_appended_base64(tmp_path, compressed, separate):
    radius = np.array([1.0, 2.0, 3.0, 7.25])
    points = np.arange(12, dtype=np.float32).reshape(4, 3)
    first = _b64_block(radius, compressed, separate)
    second = _b64_block(points, compressed, separate)
    compressor = ' compressor="vtkZLibDataCompressor"' if compressed else ""
    text = (
        '<?xml version="1.0"?><VTKFile type="PolyData" version="0.1" '
        f'byte_order="LittleEndian" header_type="UInt32"{compressor}><PolyData>'
        '<Piece NumberOfPoints="4" NumberOfLines="0"><PointData>'
        '<DataArray type="Float64" Name="r" format="appended" offset="0"/>'
        "</PointData><Points>"
        '<DataArray type="Float32" Name="Points" NumberOfComponents="3" '
        f'format="appended" offset="{len(first)}"/>'
        '</Points></Piece></PolyData><AppendedData encoding="base64">\n   _'
        + first
        + second
        + "\n  </AppendedData></VTKFile>"
    )
    file = tmp_path / "appended64.vtp"
    file.write_text(text)
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.point_data["r"], radius)
    np.testing.assert_array_equal(poly.points, points)
    # the inline binary reader handles a separately encoded header too
    inline = text.replace(
        'format="appended" offset="0"/>', 'format="binary">' + first + "</DataArray>"
    )
    inline = inline.replace(
        f'format="appended" offset="{len(first)}"/>',
        'format="binary">' + second + "</DataArray>",
    )
    inline = inline[: inline.index("<AppendedData")] + "</VTKFile>"
    file.write_text(inline)
    poly = read_vtp(file)
    np.testing.assert_array_equal(poly.point_data["r"], radius)
    np.testing.assert_array_equal(poly.points, points)


def test_read_vtp_non_xml_file_is_a_value_error(tmp_path):
    path = tmp_path / "broken.vtp"
    path.write_text("solid not-a-vtk-file")
    with pytest.raises(ValueError, match="not a VTK XML file"):
        read_vtp(path)


# --------------------------------------------------------------------------- #
# Damaged files: every one is a ValueError that names the file                 #
# --------------------------------------------------------------------------- #

_SCREENING_FILES = ("aneur.csv", "aneur_aaa_subset_ge30mm_ge3scans.csv")
_AORTA_FILES = (
    "aorta-surface.stl",
    "aorta-centerline.vtp",
    "aorta_centerline_MISdiameter_221.csv",
)


def _damage(data, how):
    """Bytes of a damaged copy of a file."""
    rng = np.random.default_rng(0)
    if how == "empty":
        return b""
    if how == "truncated50":
        return data[: len(data) // 2]
    if how == "truncated90":
        return data[: int(0.9 * len(data))]
    if how == "header_only":
        end = data.find(b"\n")
        return data[:84] if data[:5] != b"<?xml" and end > 200 else data[: end + 1]
    if how == "random_bytes":
        return rng.integers(0, 256, size=len(data), dtype=np.uint8).tobytes()
    raise AssertionError(how)


def _copy_folder(source, tmp_path, names):
    for name in names:
        (tmp_path / name).write_bytes((source / name).read_bytes())
    return tmp_path


_DAMAGES = ["empty", "truncated50", "truncated90", "header_only", "random_bytes"]


@pytest.mark.parametrize("how", _DAMAGES)
@pytest.mark.parametrize("name", _SCREENING_FILES)
def test_screening_damaged_file_is_named(tmp_path, name, how):
    folder = _copy_folder(shared_data("aaa", "msm_aneur"), tmp_path, _SCREENING_FILES)
    (folder / name).write_bytes(_damage((folder / name).read_bytes(), how))
    with pytest.raises(ValueError, match=name):
        load_aneurysm_screening(folder)


@pytest.mark.parametrize("how", _DAMAGES)
@pytest.mark.parametrize("name", _AORTA_FILES)
def test_vmtk_damaged_file_is_named(tmp_path, name, how):
    pytest.importorskip("trimesh")
    folder = _copy_folder(shared_data("aaa", "vmtk_aorta"), tmp_path, _AORTA_FILES)
    (folder / name).write_bytes(_damage((folder / name).read_bytes(), how))
    with pytest.raises(ValueError, match=name):
        load_vmtk_aorta(folder)


def _edit_csv(file, edit):
    lines = file.read_text().splitlines()
    file.write_text("\n".join(edit(lines)) + "\n")


@pytest.mark.parametrize(
    "name, edit, message",
    [
        # a renamed column is named as missing
        (
            "aneur.csv",
            lambda lines: [lines[0].replace("diam", "diameter")] + lines[1:],
            "lacks the column.*diam",
        ),
        (
            _SCREENING_FILES[1],
            lambda lines: [lines[0].replace(",t,", ",time,")] + lines[1:],
            "lacks the column.*t",
        ),
        # implausible diameters and ages
        (
            "aneur.csv",
            lambda lines: lines[:1] + ["1,65.0,250,1"] + lines[2:],
            "'diam'.*plausible range of diameters",
        ),
        (
            "aneur.csv",
            lambda lines: lines[:1] + ["1,65.0,-3,1"] + lines[2:],
            "'diam'.*plausible range",
        ),
        (
            _SCREENING_FILES[1],
            lambda lines: lines[:1] + ["685,150.0,31,2,0.0,31"] + lines[2:],
            "'age'.*plausible range of ages",
        ),
        # a row missing (another version or a truncated file)
        ("aneur.csv", lambda lines: lines[:-1], "4337"),
        ("aneur.csv", lambda lines: lines[:5] + ["1,66.0,nan,1"] + lines[6:], "NaN"),
        (
            "aneur.csv",
            lambda lines: lines[:5] + ["1,66.0,abc,1"] + lines[6:],
            "numeric",
        ),
    ],
)
def test_screening_wrong_columns_and_implausible_values(tmp_path, name, edit, message):
    folder = _copy_folder(shared_data("aaa", "msm_aneur"), tmp_path, _SCREENING_FILES)
    _edit_csv(folder / name, edit)
    with pytest.raises(ValueError, match=message) as info:
        load_aneurysm_screening(folder)
    assert name in str(info.value)


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda lines: [lines[0].replace("diam1_mm", "d1")] + lines[1:], "diam1_mm"),
        (lambda lines: lines[:-1], "221"),
        (lambda lines: lines[:3] + ["0.5,500.0,0.5,11.0"] + lines[4:], "diam0_mm"),
    ],
)
def test_vmtk_diameter_csv_checked(tmp_path, edit, message):
    pytest.importorskip("trimesh")
    folder = _copy_folder(shared_data("aaa", "vmtk_aorta"), tmp_path, _AORTA_FILES)
    _edit_csv(folder / _AORTA_FILES[2], edit)
    with pytest.raises(ValueError, match=message):
        load_vmtk_aorta(folder)


def test_vmtk_centerline_without_radius_is_named(tmp_path):
    pytest.importorskip("trimesh")
    folder = _copy_folder(shared_data("aaa", "vmtk_aorta"), tmp_path, _AORTA_FILES)
    file = folder / _AORTA_FILES[1]
    file.write_bytes(
        file.read_bytes().replace(
            b"MaximumInscribedSphereRadius", b"SomethingElseRadius"
        )
    )
    with pytest.raises(ValueError, match="lacks the point array"):
        load_vmtk_aorta(folder)


def test_vmtk_corrupt_compressed_vtp_is_named(tmp_path):
    """A damaged zlib block inside the .vtp: a ValueError naming the file."""
    import re

    pytest.importorskip("trimesh")
    folder = _copy_folder(shared_data("aaa", "vmtk_aorta"), tmp_path, _AORTA_FILES)
    file = folder / _AORTA_FILES[1]
    text = file.read_text()
    body = re.search(r'format="binary"[^>]*>\s*([A-Za-z0-9+/=]+)', text).group(1)
    k = len(body) // 2
    damaged = body[:k] + ("A" if body[k] != "A" else "B") * 8 + body[k + 8 :]
    file.write_text(text.replace(body, damaged))
    with pytest.raises(ValueError, match=r"aorta-centerline\.vtp.*damaged"):
        load_vmtk_aorta(folder)
