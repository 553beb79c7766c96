"""Bone surfaces and image stacks: bundled STAPLE/OpenSim bones, round trips through every format, bad inputs."""

from __future__ import annotations

import base64
import json
import struct
import zlib

import numpy as np
import pytest
from conftest import ATOL_EXACT_M, DATA

from mobilebody.errors import (
    InputFileError,
    MobileBodyError,
    OutputPathError,
    UnitError,
)
from mobilebody.io.surfaces import (
    ImageStack,
    Surface,
    read_bone_folder,
    read_image_stack,
    read_surface,
    sample_surface,
    write_slice_folder,
)

ATOL_FLOAT32_MM_M = 2e-8        # float32 rounding of coordinates below ~100 mm, stored in mm, m
ATOL_README_M = 0.06e-3         # the data README gives bounding boxes to 0.1 mm


def icosahedron(radius: float) -> tuple[np.ndarray, np.ndarray]:
    """12 vertices (N, 3) and 20 outward triangles (F, 3) of a regular icosahedron, in the caller's unit."""
    g = (1 + 5 ** 0.5) / 2
    v = np.array([[-1, g, 0], [1, g, 0], [-1, -g, 0], [1, -g, 0], [0, -1, g], [0, 1, g], [0, -1, -g], [0, 1, -g],
                  [g, 0, -1], [g, 0, 1], [-g, 0, -1], [-g, 0, 1]], dtype=float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]], dtype=np.int64)
    return radius * v / np.linalg.norm(v[0]), f


# ------------------------------------------------------------------------------ hand-written writers (tests only)

def _num(x: float) -> str:
    return repr(float(x))


def write_stl_ascii(path, v, f):
    lines = ["solid ico"]
    for tri in f:
        lines += ["  facet normal 0 0 0", "    outer loop"]
        lines += [f"      vertex {_num(a)} {_num(b)} {_num(c)}" for a, b, c in v[tri]]
        lines += ["    endloop", "  endfacet"]
    path.write_text("\n".join([*lines, "endsolid ico"]) + "\n")


def write_stl_binary(path, v, f):
    record = np.dtype([("normal", "<f4", (3,)), ("corners", "<f4", (3, 3)), ("attribute", "<u2")])
    data = np.zeros(len(f), record)
    data["corners"] = v[f]
    path.write_bytes(b"solid but binary".ljust(80, b" ") + struct.pack("<I", len(f)) + data.tobytes())


def write_obj(path, v, f):
    lines = ["# icosahedron", "o ico"] + [f"v {_num(a)} {_num(b)} {_num(c)}" for a, b, c in v]
    lines += ["vt 0 0", "vn 0 0 1"]
    forms = ["{}", "{}/1", "{}//1", "{}/1/1"]          # every face-vertex form OBJ allows
    lines += ["f " + " ".join(forms[(k + j) % 4].format(i + 1) for j, i in enumerate(tri)) for k, tri in enumerate(f)]
    path.write_text("\n".join(lines) + "\n")


def write_ply_ascii(path, v, f):
    head = ["ply", "format ascii 1.0", "comment test", f"element vertex {len(v)}", "property float x",
            "property float y", "property float z", "property uchar red", f"element face {len(f)}",
            "property list uchar int vertex_indices", "end_header"]
    body = [f"{_num(a)} {_num(b)} {_num(c)} 7" for a, b, c in v] + [f"3 {a} {b} {c}" for a, b, c in f]
    path.write_text("\n".join(head + body) + "\n")


def write_ply_binary(path, v, f, order="<"):
    fmt = "binary_little_endian" if order == "<" else "binary_big_endian"
    head = ["ply", f"format {fmt} 1.0", f"element vertex {len(v)}", "property double x", "property double y",
            "property double z", f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    faces = np.zeros(len(f), np.dtype([("n", "u1"), ("i", order + "i4", (3,))]))
    faces["n"], faces["i"] = 3, f
    path.write_bytes(("\n".join(head) + "\n").encode() + v.astype(order + "f8").tobytes() + faces.tobytes())


def _vtp(points_array: str, conn_array: str, offsets_array: str, n_points: int, n_polys: int, root_attrs="") -> str:
    return (f'<?xml version="1.0"?>\n<VTKFile type="PolyData" version="0.1" byte_order="LittleEndian"{root_attrs}>\n'
            f'<PolyData>\n<Piece NumberOfPoints="{n_points}" NumberOfPolys="{n_polys}">\n'
            f'<Points>\n{points_array}\n</Points>\n<Polys>\n{conn_array}\n{offsets_array}\n</Polys>\n'
            '</Piece>\n</PolyData>\n</VTKFile>\n')


def write_vtp_ascii(path, v, polygons):
    conn = np.concatenate(polygons)
    offsets = np.cumsum([len(p) for p in polygons])
    text = _vtp('<DataArray type="Float32" NumberOfComponents="3" format="ascii">\n'
                + "\n".join(" ".join(_num(x) for x in row) for row in v) + "\n</DataArray>",
                '<DataArray type="Int32" Name="connectivity" format="ascii">'
                + " ".join(map(str, conn)) + "</DataArray>",
                '<DataArray type="Int32" Name="offsets" format="ascii">'
                + " ".join(map(str, offsets)) + "</DataArray>", len(v), len(polygons))
    path.write_text(text)


def write_vtp_binary(path, v, f, compressed=False):
    def array(values, type_name, extra=""):
        raw = values.tobytes()
        if compressed:           # header [blocks, block size, last block size, compressed sizes] on its own
            blob = zlib.compress(raw)
            head = np.array([1, len(raw), len(raw), len(blob)], "<u4").tobytes()
            payload = base64.b64encode(head) + base64.b64encode(blob)
        else:                    # byte count and data in one base64 stream, as VTK writes it
            payload = base64.b64encode(struct.pack("<I", len(raw)) + raw)
        return f'<DataArray type="{type_name}" {extra} format="binary">{payload.decode()}</DataArray>'
    attrs = ' header_type="UInt32"' + (' compressor="vtkZLibDataCompressor"' if compressed else "")
    text = _vtp(array(v.astype("<f8"), "Float64", 'NumberOfComponents="3"'),
                array(f.astype("<i8").ravel(), "Int64", 'Name="connectivity"'),
                array(np.arange(3, 3 * len(f) + 1, 3, dtype="<i8"), "Int64", 'Name="offsets"'),
                len(v), len(f), attrs)
    path.write_text(text)


def write_xyz(path, v):
    path.write_text("# x y z intensity\n" + "".join(f"{_num(a)}\t{_num(b)}  {_num(c)} 1.0\n" for a, b, c in v))


def write_csv(path, v):
    path.write_text("x,y,z,label\n" + "".join(f"{_num(a)}, {_num(b)},{_num(c)},bone\n" for a, b, c in v))


def triangles_as_points(surface: Surface) -> set:
    """Triangles as rotation-normalised tuples of vertex coordinates, independent of vertex numbering."""
    out = set()
    for tri in surface.points[surface.faces]:
        rows = [tuple(np.round(p, 9)) for p in tri]
        k = rows.index(min(rows))
        out.add(tuple(rows[k:] + rows[:k]))
    return out


# --------------------------------------------------------------------------------------------- bundled bones

def test_staple_femur_reads_in_metres_with_the_readme_bounding_box():
    s = read_surface(DATA / "staple-icl-mri" / "npz" / "femur_r.npz")
    assert s.unit == "mm"
    assert s.points.shape == (14702, 3) and s.points.dtype == np.float64
    assert s.faces.shape == (29400, 3) and s.faces.dtype == np.int64
    np.testing.assert_allclose(s.points.min(axis=0), [0.0210, -0.0635, -0.4355], atol=ATOL_README_M)
    np.testing.assert_allclose(s.points.max(axis=0), [0.1454, 0.0205, 0.0450], atol=ATOL_README_M)


def test_staple_folder_reads_every_bone_keyed_by_stem():
    bones = read_bone_folder(DATA / "staple-icl-mri" / "npz")
    assert list(bones) == ["calcn_r", "femur_r", "pelvis", "talus_r", "tibia_r"]
    assert {b.unit for b in bones.values()} == {"mm"}
    assert bones["pelvis"].points.shape == (23435, 3)
    np.testing.assert_allclose(bones["talus_r"].points[:, 2].min(), -0.8591, atol=ATOL_README_M)


def test_opensim_femur_vtp_reads_in_metres_with_the_femoral_head_at_the_origin():
    s = read_surface(DATA / "opensim-models" / "Geometry" / "femur_r.vtp")
    assert s.unit == "m"
    assert s.points.shape == (456, 3) and s.faces.shape == (908, 3)
    assert 0.40 < np.ptp(s.points[:, 1]) < 0.50                     # femur length along the body Y axis
    distance = np.linalg.norm(s.points, axis=1)
    head = distance[distance < 0.030]
    assert head.size > 100
    assert head.mean() == pytest.approx(0.0232, abs=0.002)


# ------------------------------------------------------------------------------------------------ round trips

MESH_WRITERS = {
    "stl-ascii": ("ico.stl", write_stl_ascii),
    "stl-binary": ("ico.stl", write_stl_binary),
    "obj": ("ico.obj", write_obj),
    "ply-ascii": ("ico.ply", write_ply_ascii),
    "ply-binary": ("ico.ply", write_ply_binary),
    "ply-binary-be": ("ico.ply", lambda p, v, f: write_ply_binary(p, v, f, ">")),
    "vtp-ascii": ("ico.vtp", lambda p, v, f: write_vtp_ascii(p, v, list(f))),
    "vtp-binary": ("ico.vtp", write_vtp_binary),
    "vtp-zlib": ("ico.vtp", lambda p, v, f: write_vtp_binary(p, v, f, compressed=True)),
    "npz": ("ico.npz", lambda p, v, f: np.savez(p, points=v, faces=f.astype(np.int32))),
}


@pytest.mark.parametrize("kind", list(MESH_WRITERS))
def test_mesh_round_trip(tmp_path, kind):
    name, writer = MESH_WRITERS[kind]
    v, f = icosahedron(25.0)                                          # mm: a femoral head
    path = tmp_path / name
    writer(path, v, f)
    s = read_surface(path)
    assert s.unit == "mm" and s.source == str(path)
    assert s.points.dtype == np.float64 and s.faces.dtype == np.int64
    expected = Surface(points=v * 1e-3, faces=f, source="", unit="mm")
    if kind.startswith("stl"):                                        # STL merges corners: vertex order differs
        atol = ATOL_FLOAT32_MM_M if kind == "stl-binary" else ATOL_EXACT_M
        assert s.points.shape == v.shape
        np.testing.assert_allclose(np.sort(s.points, axis=0), np.sort(v * 1e-3, axis=0), atol=atol)
        nearest = np.argmin(np.linalg.norm(s.points[:, None] - v[None] * 1e-3, axis=2), axis=1)
        snapped = Surface(points=v[nearest] * 1e-3, faces=s.faces, source="", unit="mm")
        assert triangles_as_points(snapped) == triangles_as_points(expected)
    else:
        np.testing.assert_allclose(s.points, v * 1e-3, atol=ATOL_FLOAT32_MM_M if kind == "vtp-ascii" else 1e-15)
        np.testing.assert_array_equal(s.faces, f)


@pytest.mark.parametrize("name, writer", [("cloud.xyz", write_xyz), ("cloud.csv", write_csv),
                                          ("cloud.txt", write_xyz), ("cloud.pts", write_xyz)])
def test_point_cloud_round_trip(tmp_path, name, writer):
    v, _ = icosahedron(0.025)                                          # metres
    path = tmp_path / name
    writer(path, v)
    s = read_surface(path)
    assert s.faces is None and s.unit == "m"
    np.testing.assert_array_equal(s.points, v)


def test_pts_with_point_count_line(tmp_path):
    v, _ = icosahedron(40.0)
    path = tmp_path / "head.pts"
    path.write_text(f"{len(v)}\n" + "".join(f"{a} {b} {c} 12 200 200 200\n" for a, b, c in v))
    np.testing.assert_allclose(read_surface(path).points, v * 1e-3, atol=ATOL_EXACT_M)


def test_polygons_are_split_into_fans_and_negative_obj_indices_count_back(tmp_path):
    cube = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]]) * 50.0
    quads = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]]
    obj = tmp_path / "cube.obj"
    lines = [f"v {a} {b} {c}" for a, b, c in cube[:4]] + ["f -4/1/1 -1/1/1 -2/1/1 -3/1/1"]
    lines += [f"v {a} {b} {c}" for a, b, c in cube[4:]]
    lines += ["f " + " ".join(str(i + 1) for i in q) for q in quads[1:]]
    obj.write_text("\n".join(lines) + "\n")
    vtp = tmp_path / "cube.vtp"
    write_vtp_ascii(vtp, cube, [np.array(q) for q in quads])
    for path in (obj, vtp):
        s = read_surface(path)
        assert s.faces.shape == (12, 3)
        np.testing.assert_array_equal(s.faces[:2], [[0, 3, 2], [0, 2, 1]])
        # each quad gives two triangles covering its four corners, wound the same way (outward normals)
        normals = np.cross(*(s.points[s.faces[:, 1:]] - s.points[s.faces[:, :1]]).transpose(1, 0, 2))
        centres = s.points[s.faces].mean(axis=1) - s.points.mean(axis=0)
        assert (np.einsum("ij,ij->i", normals, centres) > 0).all()


def test_ply_with_mixed_polygon_sizes_and_vtp_strips(tmp_path):
    square = np.array([[0, 0, 0], [40, 0, 0], [40, 40, 0], [0, 40, 0], [20, 60, 0]], dtype=float)
    polygons = [[0, 1, 2, 3], [3, 2, 4]]                    # a quad and a triangle: no single record size
    expected = [[0, 1, 2], [0, 2, 3], [3, 2, 4]]
    head = ["ply", "format {} 1.0", "element vertex 5", "property double x", "property double y",
            "property double z", "element face 2", "property list uchar int vertex_indices", "property uchar flag",
            "end_header"]
    text = tmp_path / "text.ply"
    text.write_text("\n".join(head).format("ascii") + "\n" + "".join(f"{a} {b} {c}\n" for a, b, c in square)
                    + "4 0 1 2 3 9\n3 3 2 4 9\n")
    binary = tmp_path / "binary.ply"
    body = square.astype("<f8").tobytes() + b"".join(struct.pack(f"<B{len(q)}iB", len(q), *q, 9) for q in polygons)
    binary.write_bytes(("\n".join(head).format("binary_little_endian") + "\n").encode() + body)
    for path in (text, binary):
        s = read_surface(path)
        np.testing.assert_array_equal(s.faces, expected)
        np.testing.assert_allclose(s.points, square * 1e-3)
    strips = tmp_path / "strip.vtp"
    strips.write_text('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="5" NumberOfStrips="1"><Points>'
                      '<DataArray type="Float64" NumberOfComponents="3" format="ascii">'
                      + " ".join(map(str, square.ravel())) + '</DataArray></Points><Strips>'
                      '<DataArray type="Int32" Name="connectivity" format="ascii">0 1 3 2 4</DataArray>'
                      '<DataArray type="Int32" Name="offsets" format="ascii">5</DataArray>'
                      '</Strips></Piece></PolyData></VTKFile>')
    # every second strip triangle is wound the other way, so all three face +z like the strip
    np.testing.assert_array_equal(read_surface(strips).faces, [[0, 1, 3], [3, 1, 2], [3, 2, 4]])


# --------------------------------------------------------------------------------------------------- units

def test_unit_auto_detection_and_explicit_unit(tmp_path):
    path = tmp_path / "bone.xyz"
    write_xyz(path, np.array([[0, 0, 0], [0, 0, 400.0]]))          # a femur in mm
    assert read_surface(path).unit == "mm"
    np.testing.assert_allclose(read_surface(path).points[1], [0, 0, 0.4])
    write_xyz(path, np.array([[0, 0, 0], [0, 0, 0.4]]))            # the same femur in m
    assert read_surface(path).unit == "m"
    np.testing.assert_allclose(read_surface(path).points[1], [0, 0, 0.4])
    write_xyz(path, np.array([[0, 0, 0], [0, 0, 2.0]]))            # 2 mm or 2 m? neither is a bone
    with pytest.raises(UnitError, match="ambiguous unit") as info:
        read_surface(path)
    assert str(info.value).startswith(str(path))
    assert isinstance(info.value, InputFileError)
    np.testing.assert_allclose(read_surface(path, unit="mm").points[1], [0, 0, 0.002])
    assert read_surface(path, unit="m").unit == "m"
    with pytest.raises(UnitError, match="unknown unit 'inch'"):
        read_surface(path, unit="inch")


# ------------------------------------------------------------------------------------------------ bad inputs

def _bad(tmp_path, name: str, content) -> InputFileError:
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(InputFileError) as info:
        read_surface(path)
    message = str(info.value)
    assert message.startswith(str(path) + ": ") and "\n" not in message
    return info.value


def test_missing_file_and_unknown_suffix(tmp_path):
    assert "file not found" in str(_bad(tmp_path, "femur_r.stl", None))
    assert "unknown surface file type '.foo'" in str(_bad(tmp_path, "femur_r.foo", "1 2 3\n"))


GARBAGE = np.random.default_rng(7).integers(0, 256, 3000, dtype=np.uint8).tobytes()


@pytest.mark.parametrize("suffix", [".npz", ".vtp", ".stl", ".obj", ".ply", ".xyz", ".csv"])
@pytest.mark.parametrize("content", [GARBAGE, "hello world\nthis is not a bone\n", ""], ids=["binary", "text", "empty"])
def test_garbage_content(tmp_path, suffix, content):
    _bad(tmp_path, "garbage" + suffix, content)


def test_out_of_range_face_index(tmp_path):
    v, f = icosahedron(25.0)
    np.savez(tmp_path / "one_based.npz", points=v, faces=f + 1)            # 1-based by mistake
    with pytest.raises(InputFileError, match="face index out of range") as info:
        read_surface(tmp_path / "one_based.npz")
    assert str(info.value).startswith(str(tmp_path / "one_based.npz"))
    assert "out of range" in str(_bad(tmp_path, "bad.obj", "v 0 0 0\nv 50 0 0\nv 0 50 0\nf 1 2 9\n"))
    assert "out of range" in str(_bad(tmp_path, "neg.obj", "v 0 0 0\nv 50 0 0\nv 0 50 0\nf -1 -2 -4\n"))
    write_ply_ascii(tmp_path / "bad.ply", v, np.vstack([f, [[0, 1, 12]]]))
    assert "out of range" in str(_bad(tmp_path, "bad.ply", None))
    write_vtp_ascii(tmp_path / "bad.vtp", v, [*f, np.array([0, 1, 99])])
    assert "out of range" in str(_bad(tmp_path, "bad.vtp", None))


def test_non_finite_coordinates(tmp_path):
    v, f = icosahedron(25.0)
    v[4, 1] = np.nan
    np.savez(tmp_path / "nan.npz", points=v, faces=f)
    assert "non-finite" in str(_bad(tmp_path, "nan.npz", None))
    assert "non-finite" in str(_bad(tmp_path, "nan.xyz", "0 0 0\n50 0 0\nnan 1 2\n"))
    assert "non-finite" in str(_bad(tmp_path, "inf.obj", "v 0 0 0\nv inf 0 0\nv 0 50 0\nf 1 2 3\n"))
    write_stl_binary(tmp_path / "nan.stl", v, f)
    assert "non-finite" in str(_bad(tmp_path, "nan.stl", None))


def test_other_malformed_files(tmp_path):
    v, f = icosahedron(25.0)
    assert "empty point set" in str(_bad(tmp_path, "empty.ply", "ply\nformat ascii 1.0\nelement vertex 0\n"
                                                                 "property float x\nproperty float y\n"
                                                                 "property float z\nend_header\n"))
    np.savez(tmp_path / "image.npz", image=np.zeros((2, 2, 2)))
    assert "read_image_stack" in str(_bad(tmp_path, "image.npz", None))
    write_stl_binary(tmp_path / "cut.stl", v, f)
    truncated = (tmp_path / "cut.stl").read_bytes()[:-10]
    assert "not an STL file" in str(_bad(tmp_path, "cut.stl", truncated))
    write_ply_binary(tmp_path / "cut.ply", v, f)
    _bad(tmp_path, "cut.ply", (tmp_path / "cut.ply").read_bytes()[:-7])
    assert "not a VTK PolyData" in str(_bad(tmp_path, "grid.vtp", '<VTKFile type="UnstructuredGrid"/>'))
    appended = ('<VTKFile type="PolyData"><PolyData><Piece NumberOfPoints="1"><Points>'
                '<DataArray type="Float32" NumberOfComponents="3" format="appended" offset="0"/>'
                '</Points></Piece></PolyData></VTKFile>')
    assert "only 'ascii' and inline base64" in str(_bad(tmp_path, "appended.vtp", appended))


def test_bone_folder_errors(tmp_path):
    with pytest.raises(InputFileError, match="no surface files"):
        read_bone_folder(tmp_path)
    v, f = icosahedron(25.0)
    write_obj(tmp_path / "femur_r.obj", v, f)
    write_stl_ascii(tmp_path / "femur_r.stl", v, f)
    with pytest.raises(InputFileError, match="two files for bone 'femur_r'"):
        read_bone_folder(tmp_path)
    (tmp_path / "femur_r.stl").unlink()
    write_xyz(tmp_path / "patella_r.xyz", v * 1e-3)                      # another bone, in metres
    (tmp_path / "notes.md").write_text("not a bone\n")
    bones = read_bone_folder(tmp_path)
    assert list(bones) == ["femur_r", "patella_r"]
    np.testing.assert_allclose(bones["femur_r"].points, bones["patella_r"].points, atol=ATOL_EXACT_M)


# ---------------------------------------------------------------------------------------------- image stacks

def _volume(shape=(5, 4, 3)) -> np.ndarray:
    return (np.arange(np.prod(shape)) * 997 % 65536).astype(np.uint16).reshape(shape)


def test_voxel_centres():
    stack = ImageStack(image=np.zeros((4, 3, 2)), spacing=(0.001, 0.002, 0.004), origin=(0.1, 0.2, 0.3))
    np.testing.assert_allclose(stack.voxel_centres([[0, 0, 0], [3, 2, 1]]), [[0.1, 0.2, 0.3], [0.101, 0.204, 0.312]])


def test_npz_and_npy_stacks(tmp_path):
    image = _volume()
    np.savez_compressed(tmp_path / "mri.npz", image=image, spacing=np.array([0.002, 0.002, 0.004]),
                        origin=np.array([-0.1, 0.05, 0.2]), T_lab_mri=np.eye(4))
    stack = read_image_stack(tmp_path / "mri.npz")
    np.testing.assert_array_equal(stack.image, image)
    assert stack.image.dtype == np.uint16
    np.testing.assert_array_equal(stack.spacing, [0.002, 0.002, 0.004])
    np.testing.assert_array_equal(stack.origin, [-0.1, 0.05, 0.2])
    np.save(tmp_path / "mri.npy", image.astype(np.float32))
    with pytest.raises(InputFileError, match="no voxel spacing"):
        read_image_stack(tmp_path / "mri.npy")
    stack = read_image_stack(tmp_path / "mri.npy", spacing=(0.001, 0.001, 0.003))
    assert stack.image.dtype == np.float32 and stack.origin.tolist() == [0, 0, 0]
    with pytest.raises(UnitError, match="wrong unit"):
        read_image_stack(tmp_path / "mri.npy", spacing=(1.0, 1.0, 3.0))       # millimetres given as metres
    (tmp_path / "junk.npy").write_bytes(GARBAGE)
    with pytest.raises(InputFileError, match=r"junk\.npy"):
        read_image_stack(tmp_path / "junk.npy")


def test_phantom_file_reads_back(tmp_path):
    from mobilebody.synthetic.mri import MriPhantom, write_phantom

    phantom = MriPhantom(image=_volume(), spacing=np.array([0.002, 0.002, 0.004]),
                         origin=np.array([0.01, -0.02, 0.03]), T_lab_mri=np.eye(4))
    stack = read_image_stack(write_phantom(phantom, tmp_path))
    np.testing.assert_array_equal(stack.image, phantom.image)
    np.testing.assert_array_equal(stack.voxel_centres([2, 1, 0]), phantom.voxel_centres([2, 1, 0]))


def test_slice_folder_round_trip(tmp_path):
    stack = ImageStack(image=_volume((12, 6, 9)), spacing=(0.0008, 0.0009, 0.003), origin=(-0.05, 0.01, 0.125))
    folder = write_slice_folder(stack, tmp_path / "slices")
    assert sorted(p.name for p in folder.iterdir())[:2] == ["slice_0000.png", "slice_0001.png"]
    assert json.loads((folder / "stack.json").read_text())["spacing_mm"] == pytest.approx([0.8, 0.9, 3.0])
    back = read_image_stack(folder)
    assert back.image.dtype == np.uint16 and back.source == str(folder)
    np.testing.assert_array_equal(back.image, stack.image)
    np.testing.assert_allclose(back.spacing, stack.spacing, rtol=1e-12)
    np.testing.assert_allclose(back.origin, stack.origin, rtol=1e-12)
    write_slice_folder(stack, folder)                                      # rewriting the same folder is fine
    with pytest.raises(OutputPathError, match="other slice images"):      # slices 3..11 would be left over
        write_slice_folder(ImageStack(stack.image[:3], stack.spacing, stack.origin), folder)
    with pytest.raises(MobileBodyError, match=r"integer values in 0\.\.65535"):
        write_slice_folder(ImageStack(stack.image * 0.5, stack.spacing, stack.origin), tmp_path / "halves")
    floats = ImageStack(stack.image.astype(np.float64), stack.spacing, stack.origin)
    np.testing.assert_array_equal(read_image_stack(write_slice_folder(floats, tmp_path / "f")).image, stack.image)


def _write_slices(folder, names, values, shape=(4, 5)):
    import cv2

    folder.mkdir(exist_ok=True)
    for name, value in zip(names, values, strict=True):
        assert cv2.imwrite(str(folder / name), np.full(shape, value, np.uint16))


def test_slices_in_natural_order_with_spacing_from_the_argument(tmp_path):
    names = ["slice10.png", "slice2.png", "slice1.png", "slice3.png", "slice4.png", "slice5.png", "slice6.png",
             "slice7.png", "slice8.png", "slice9.png"]
    _write_slices(tmp_path, names, [int(n[5:-4]) for n in names])
    stack = read_image_stack(tmp_path, spacing=(0.001, 0.001, 0.002))
    assert stack.image[:, 0, 0].tolist() == list(range(1, 11))
    assert stack.image.shape == (10, 4, 5)


def test_colour_slices_are_converted_to_grey(tmp_path):
    import cv2

    grey = np.arange(20, dtype=np.uint8).reshape(4, 5)
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"s{k}.png"), np.dstack([grey + k] * 3))
    stack = read_image_stack(tmp_path, spacing=(0.001, 0.001, 0.001))
    np.testing.assert_array_equal(stack.image, [grey, grey + 1])


def test_slice_folder_errors(tmp_path):
    _write_slices(tmp_path / "a", ["s1.png", "s2.png"], [1, 2])
    with pytest.raises(InputFileError, match="no voxel spacing") as info:
        read_image_stack(tmp_path / "a")
    assert str(info.value).startswith(str(tmp_path / "a"))

    _write_slices(tmp_path / "b", ["s1.png", "s2.png"], [1, 2])
    _write_slices(tmp_path / "b", ["s3.png"], [3], shape=(5, 4))
    with pytest.raises(InputFileError, match="all slices must match") as info:
        read_image_stack(tmp_path / "b", spacing=(0.001, 0.001, 0.001))
    assert str(info.value).startswith(str(tmp_path / "b" / "s3.png"))

    _write_slices(tmp_path / "c", ["img_001.png", "img_002.png", "img_004.png"], [1, 2, 4])
    (tmp_path / "c" / "stack.json").write_text('{"spacing_mm": [1, 1, 2]}')
    with pytest.raises(InputFileError, match="slice missing") as info:
        read_image_stack(tmp_path / "c")
    assert str(info.value).startswith(str(tmp_path / "c" / "img_003.png"))

    _write_slices(tmp_path / "d", ["s1.png", "s2.png"], [1, 2])
    (tmp_path / "d" / "s3.png").write_bytes(GARBAGE)
    (tmp_path / "d" / "stack.json").write_text('{"spacing_mm": [1, 1, 2], "origin_mm": [0, 0, 10]}')
    with pytest.raises(InputFileError, match="cannot read the slice image") as info:
        read_image_stack(tmp_path / "d")
    assert str(info.value).startswith(str(tmp_path / "d" / "s3.png"))

    (tmp_path / "d" / "s3.png").unlink()
    assert read_image_stack(tmp_path / "d").origin.tolist() == [0, 0, 0.01]
    (tmp_path / "d" / "stack.json").write_text('{"spacing": [1, 1, 2]}')
    with pytest.raises(InputFileError, match="'spacing' has no unit"):
        read_image_stack(tmp_path / "d")
    (tmp_path / "d" / "stack.json").write_text('{"spacing_mm": [0.001, 0.001, 0.002]}')     # metres by mistake
    with pytest.raises(UnitError, match="wrong unit"):
        read_image_stack(tmp_path / "d")
    (tmp_path / "d" / "stack.json").write_text("{spacing_mm: 1")
    with pytest.raises(InputFileError, match="not valid JSON") as info:
        read_image_stack(tmp_path / "d")
    assert str(info.value).startswith(str(tmp_path / "d" / "stack.json"))

    (tmp_path / "empty").mkdir()
    with pytest.raises(InputFileError, match="no slice images"):
        read_image_stack(tmp_path / "empty")
    with pytest.raises(InputFileError, match="not found"):
        read_image_stack(tmp_path / "nowhere")


def test_sample_surface_spreads_points_by_area():
    """A small and a large triangle (0.5 and 8 m²): the samples lie on the triangles, split between them in
    proportion to area, and are spread evenly over the large one."""
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 4.0], [4.0, 0.0, 4.0],
                       [0.0, 4.0, 4.0]])
    faces = np.array([[0, 1, 2], [3, 4, 5]])
    samples = sample_surface(points, faces, spacing=0.01)
    small = samples[:, 2] < 2.0
    assert len(samples) == pytest.approx(0.5 * (1 + 16) / 1e-4, rel=1e-3)
    assert small.mean() == pytest.approx(1 / 17, abs=0.005)
    assert np.all(samples[small, :2].sum(axis=1) <= 1.0 + 1e-12) and np.all(samples[~small, 2] == 4.0)
    big = samples[~small, :2]
    quarter = (big[:, 0] < 2.0) & (big[:, 1] < 2.0)              # the corner square holds half of the area
    assert quarter.mean() == pytest.approx(0.5, abs=0.01)
    np.testing.assert_array_equal(samples, sample_surface(points, faces, spacing=0.01))     # seeded


def test_split_shells_and_the_calcaneus_next_to_the_talus():
    """A tetrahedron and a triangular bipyramid in one mesh (and an unreferenced vertex) come apart into two
    shells, largest first, whose re-indexed triangles are the original ones; the calcaneus is the shell nearest
    the talus."""
    from mobilebody.io.surfaces import split_shells
    from mobilebody.mri.sources import split_calcaneus

    tetra = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    tetra_faces = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    bipyramid = np.array([[1.0, 0.0, 0.0], [-0.5, 0.9, 0.0], [-0.5, -0.9, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    bipyramid = bipyramid + [10.0, 0.0, 0.0]
    bipyramid_faces = np.array([[0, 1, 3], [1, 2, 3], [2, 0, 3], [1, 0, 4], [2, 1, 4], [0, 2, 4]])
    points = np.vstack([tetra, [[5.0, 5.0, 5.0]], bipyramid])                           # + an unreferenced vertex
    faces = np.vstack([tetra_faces, bipyramid_faces + 5])
    shells = split_shells(points, faces[::-1])
    assert [len(v) for v, _ in shells] == [5, 4] and [len(f) for _, f in shells] == [6, 4]
    np.testing.assert_allclose(shells[0][0][shells[0][1]], bipyramid[bipyramid_faces[::-1]])
    np.testing.assert_allclose(shells[1][0][shells[1][1]], tetra[tetra_faces[::-1]])
    (calcaneus, _), others = split_calcaneus(points, faces, talus=np.array([[1.0, 0.5, 0.5]]))
    np.testing.assert_allclose(calcaneus, tetra)
    assert len(others) == 1 and len(others[0][0]) == 5
    assert split_calcaneus(tetra, tetra_faces, talus=tetra) is None
