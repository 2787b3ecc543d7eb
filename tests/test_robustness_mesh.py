"""Issue 23, meshes under hostile use: bad files, polygons, generator arguments, messages.

Each test failed before its fix (see the issue): malformed files ended the
interpreter, quads were dropped, a scene's merge_tolerance on a generated
shape was ignored, feature flags took quadratic time at a fan's hub, and
several messages named the wrong problem.
"""

from __future__ import annotations

import math
import time
import warnings

import meshio
import numpy as np
import pytest
from grainsim.mesh import Mesh, cylinder, funnel, plate_with_hole
from test_mesh_io import SCENE

from grainsim.cli import main as cli_main
from grainsim.io import SceneError, parse_scene
from grainsim.physics.triangles import CURVATURE, feature_flags

# ---- item 2: malformed files are a ValueError, not SystemExit -------------------------
MALFORMED = {
    "ply": "not a ply\n",
    "vtk": "garbage\n",
    "vtu": "<VTKFile>bad",
    "off": "garbage\n",
    "msh": "garbage\n",
}


@pytest.mark.parametrize("suffix", sorted(MALFORMED))
def test_a_malformed_file_is_a_value_error_naming_it_and_prints_nothing(tmp_path, capsys,
                                                                        suffix):
    path = tmp_path / f"x.{suffix}"
    path.write_text(MALFORMED[suffix])
    with pytest.raises(ValueError, match=r"x\." + suffix + ".*could not be read"):
        Mesh.from_file(path)
    out, err = capsys.readouterr()
    assert out == "" and err == ""


def test_a_malformed_file_gives_meshio_s_reason(tmp_path):
    path = tmp_path / "x.vtk"
    path.write_text("garbage\n")
    with pytest.raises(ValueError, match="Illegal VTK header"):
        Mesh.from_file(path)


def test_an_off_file_ending_after_its_header_is_refused_not_a_hang(tmp_path):
    path = tmp_path / "x.off"
    path.write_text("OFF\n# nothing else\n")  # meshio 5.3 reads this for ever
    with pytest.raises(ValueError, match="ends after its OFF header"):
        Mesh.from_file(path)


def test_a_scene_with_a_malformed_mesh_file_names_file_line_and_key(tmp_path, capsys):
    (tmp_path / "bad.ply").write_text("not a ply\n")
    text = SCENE.replace("MESH", 'file = "bad.ply"')
    with pytest.raises(SceneError, match="bad.ply.*could not be read") as info:
        parse_scene(text, tmp_path / "s.toml")
    assert info.value.key == "meshes[0]"
    path = tmp_path / "s.toml"
    path.write_text(text)
    rc = cli_main(["run", str(path), "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert rc == 2
    assert "grainsim: error:" in err and "bad.ply" in err and "meshes[0]" in err


# ---- item 4: polygons are split by a fan, never dropped ---------------------------------
def test_an_obj_quad_is_split_into_two_triangles(tmp_path):
    path = tmp_path / "q.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 2 0 0\n"
                    "f 1 2 3\nf 2 5 3 4\n")
    mesh = Mesh.from_file(path)
    assert len(mesh) == 3  # one triangle + the quad in two
    # The fan from the quad's first vertex (2): (2, 5, 3), (2, 3, 4).
    assert mesh.triangles[1:].tolist() == [[1, 4, 2], [1, 2, 3]]
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    assert math.isclose(area.sum(), 0.5 + 1.0)


def test_polygons_of_any_format_are_split_and_non_convex_ones_refused(tmp_path):
    hexagon = np.array([[math.cos(a), math.sin(a), 0.0] for a in np.arange(6) * math.pi / 3])
    points = np.vstack([hexagon, [[3.0, 0, 0], [4, 0, 0], [4, 1, 0], [3, 1, 0]]])
    mesh = meshio.Mesh(points, [("polygon", np.arange(6)[None, :]),
                                ("quad", np.array([[6, 7, 8, 9]]))])
    for suffix in ("ply", "vtu", "obj"):
        path = tmp_path / f"p.{suffix}"
        meshio.write(path, mesh)
        got = Mesh.from_file(path)
        assert len(got) == 4 + 2, suffix
        a, b, c = (got.vertices[got.triangles[:, k]] for k in range(3))
        area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1).sum()
        assert math.isclose(area, 1.5 * math.sqrt(3) + 1.0), suffix
    dart = meshio.Mesh(np.array([[0.0, 0, 0], [2, 0, 0], [0.5, 0.5, 0], [0, 2, 0]]),
                       [("quad", np.array([[0, 1, 2, 3]]))])  # reflex corner at vertex 2
    meshio.write(tmp_path / "dart.ply", dart)
    with pytest.raises(ValueError, match="dart.ply.*quad cell 0.*not convex"):
        Mesh.from_file(tmp_path / "dart.ply")


def test_cells_that_are_not_surfaces_are_skipped_and_higher_order_ones_refused(tmp_path):
    pts = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.5, 0, 0], [0.5, 0.5, 0],
                    [0, 0.5, 0]])
    # A Gmsh-like file: points, curves and a volume besides the surface.
    mixed = meshio.Mesh(pts, [("vertex", np.array([[0]])), ("line", np.array([[0, 1]])),
                              ("triangle", np.array([[0, 1, 2]])),
                              ("tetra", np.array([[0, 1, 2, 3]]))])
    meshio.write(tmp_path / "mixed.vtu", mixed)
    assert len(Mesh.from_file(tmp_path / "mixed.vtu")) == 1
    volume = meshio.Mesh(pts, [("tetra", np.array([[0, 1, 2, 3]]))])
    meshio.write(tmp_path / "volume.vtu", volume)
    with pytest.raises(ValueError, match="no triangles or polygons.*tetra"):
        Mesh.from_file(tmp_path / "volume.vtu")
    curved = meshio.Mesh(pts, [("triangle6", np.array([[0, 1, 2, 4, 5, 6]]))])
    meshio.write(tmp_path / "curved.vtu", curved)
    with pytest.raises(ValueError, match="curved.vtu.*triangle6"):
        Mesh.from_file(tmp_path / "curved.vtu")


# ---- item 5: merge_tolerance of a generated shape in a scene ---------------------------
def test_a_scene_s_merge_tolerance_applies_to_a_generated_shape(tmp_path):
    shape = ('shape = "cylinder"\nparams = { radius = 0.02, length = 0.01, segments = 24, '
             'axis = [0.0, 1.0, 0.0] }\n')
    scene = parse_scene(SCENE.replace("MESH", shape + "merge_tolerance = 1.0e-6"),
                        tmp_path / "s.toml")
    sim = scene.build_simulation()
    assert sim.meshes[0].merge_tolerance == 1e-6
    # Larger than a facet (5.2 mm): vertices merge into degenerate triangles, refused.
    with pytest.raises(SceneError, match="degenerate") as info:
        parse_scene(SCENE.replace("MESH", shape + "merge_tolerance = 0.01"),
                    tmp_path / "s.toml")
    assert info.value.key == "meshes[0]"


# ---- item 11: feature flags in linear time, identical to the pairwise rule --------------

def reference_feature_flags(vertices: np.ndarray, triangles: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray]:
    """grainsim's feature_flags before issue 23 (pairwise, quadratic at a hub), verbatim.

    Edge ``k`` of a triangle runs from its node ``k`` to node ``k + 1`` (mod 3),
    corner ``k`` is node ``k``, as in LIGGGHTS.

    Parameters
    ----------
    vertices : (V, 3) float64
    triangles : (T, 3) int64
        Vertex indices (duplicates already merged).

    Returns
    -------
    edge_active, corner_active : (T, 3) bool
    """
    t = triangles.shape[0]
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    normal /= np.linalg.norm(normal, axis=1)[:, None]
    edge_active = np.ones((t, 3), np.bool_)
    corner_active = np.ones((t, 3), np.bool_)
    # Shared edges, pair by pair in LIGGGHTS' order (i against every earlier j).
    edges: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for i in range(t):
        for k in range(3):
            key = tuple(sorted((int(triangles[i, k]), int(triangles[i, (k + 1) % 3]))))
            for j, jk in edges.get(key, ()):
                coplanar = abs(float(normal[i] @ normal[j])) >= CURVATURE
                if coplanar:
                    edge_active[i, k] = False
                    edge_active[j, jk] = False
                else:  # active on the larger index only
                    edge_active[j, jk] = False
                    edge_active[i, k] = True
            edges.setdefault(key, []).append((i, k))
    # Corners: all triangles sharing the vertex.
    around: dict[int, list[tuple[int, int]]] = {}
    for i in range(t):
        for k in range(3):
            around.setdefault(int(triangles[i, k]), []).append((i, k))
    for node, members in around.items():
        vecs, ends, any_active = [], [], False
        for i, k in members:
            nxt, prv = int(triangles[i, (k + 1) % 3]), int(triangles[i, (k + 2) % 3])
            for other in (nxt, prv):
                d = vertices[other] - vertices[node]
                vecs.append(d / np.linalg.norm(d))
                ends.append(other)
            any_active |= bool(edge_active[i, k] or edge_active[i, (k + 2) % 3])
        colinear = False
        for p in range(len(vecs)):
            for q in range(p + 1, len(vecs)):
                if ends[p] != ends[q] and abs(float(vecs[p] @ vecs[q])) > CURVATURE:
                    colinear = True
        top = max(i for i, _ in members)
        for i, k in members:
            corner_active[i, k] = (not colinear) and any_active and i == top
    return edge_active, corner_active


def random_surface(rng, n=12):
    """A bumpy height field with random diagonals: creases of every angle, some coplanar."""
    xs = np.arange(n + 1, dtype=float)
    z = rng.choice([0.0, 0.0, 0.0, 0.5, 1e-3, 2e-3], size=(n + 1, n + 1))
    v = np.array([[x, y, z[j, i]] for j, y in enumerate(xs) for i, x in enumerate(xs)])
    t = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            b, c, d = a + 1, a + n + 2, a + n + 1
            t += [[a, b, c], [a, c, d]] if rng.random() < 0.5 else [[a, b, d], [b, c, d]]
    order = rng.permutation(len(t))
    return v, np.array(t)[order]


def near_threshold_fan():
    """A hub with neighbours at angles straddling the colinear threshold, and a
    non-manifold edge (three triangles sharing it)."""
    theta = math.acos(CURVATURE)  # |cos| = CURVATURE
    angles = [0.0, 0.7, 1.9, math.pi + 0.7 + theta * (1 + 1e-3), 3.0,
              math.pi + 1.9 + theta * (1 - 1e-3), 5.0]
    v = [[0.0, 0.0, 0.0]] + [[math.cos(a), math.sin(a), 0.1 * k] for k, a in enumerate(angles)]
    t = [[0, k, k + 1] for k in range(1, len(angles))] + [[0, len(angles), 1]]
    v.append([0.3, 0.3, 1.0])
    t.append([0, 1, len(v) - 1])  # a third triangle on edge (0, 1)
    return np.array(v), np.array(t)


def shapes():
    rng = np.random.default_rng(23)
    for segments in (3, 7, 30, 64):  # 64 > the all-pairs limit at the hubs
        m = cylinder(0.05, 0.02, segments=segments, rings=2)
        yield f"cylinder{segments}", m.vertices, m.triangles
    m = cylinder(1.0, 2.0, segments=200, axis=(1, 2, 3), center=(1, 2, 3))
    yield "tilted cylinder", m.vertices, m.triangles
    m = funnel(0.1, 0.02, 0.1, segments=40, wall_height=0.05)
    yield "funnel", m.vertices, m.triangles
    m = plate_with_hole((1.0, 0.5), (0.2, 0.1))
    yield "plate", m.vertices, m.triangles
    for k in range(3):
        v, t = random_surface(rng)
        yield f"random surface {k}", v, t
    yield "near threshold", *near_threshold_fan()
    v = rng.normal(size=(60, 3))
    t = np.array([rng.choice(60, 3, replace=False) for _ in range(200)])
    yield "random soup", v, t  # non-manifold edges, random order


@pytest.mark.parametrize("name, vertices, triangles", list(shapes()),
                         ids=[s[0] for s in shapes()])
def test_feature_flags_equal_the_pairwise_rule(name, vertices, triangles):
    edge, corner = feature_flags(vertices, triangles)
    ref_edge, ref_corner = reference_feature_flags(vertices, triangles)
    np.testing.assert_array_equal(edge, ref_edge)
    np.testing.assert_array_equal(corner, ref_corner)


def test_feature_flags_at_a_fan_hub_take_linear_time():
    # 2,000 segments took 46 s with the pairwise rule (quadratic in the hub's valence).
    drum = cylinder(0.05, 0.06, segments=2000)
    start = time.perf_counter()
    feature_flags(drum.vertices, drum.triangles)
    assert time.perf_counter() - start < 5.0


# ---- misleading messages -----------------------------------------------------------------
@pytest.mark.parametrize("scale", [1e300, 1e100])
def test_huge_coordinates_are_named_not_merge_tolerance(scale):
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]) * scale
    with pytest.raises(ValueError, match="coordinates too large") as info:
        Mesh(v, [[0, 1, 2]])
    assert "merge_tolerance" not in str(info.value) and "degenerate" not in str(info.value)
    assert f"{scale:.3g}" in str(info.value)


def test_coordinates_far_from_the_origin_merge_without_overflow():
    # 1e20 / (1e-9 x diagonal) does not fit an int64 cell number.
    v = np.array([[1e20, 0, 0], [1e20 + 1e6, 0, 0], [1e20, 1e6, 0], [1e20 + 1e6, 0, 0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = Mesh(v, [[0, 1, 2], [3, 2, 0]])
    assert len(m.vertices) == 3


@pytest.mark.parametrize("make, name", [
    (lambda: funnel(0.1, 0.02, 0.1, center=(0, 0, 0)), "center"),
    (lambda: funnel(0.1, 0.02, 0.1, center=(0, math.nan)), "center"),
    (lambda: funnel(0.1, 0.02, 0.1, orifice_z=math.inf), "orifice_z"),
    (lambda: funnel(0.1, 0.02, 0.1, wall_height=math.nan), "wall_height"),
    (lambda: funnel("wide", 0.02, 0.1), "top_radius"),
    (lambda: plate_with_hole((1.0,), (0.1, 0.1)), "size"),
    (lambda: plate_with_hole(1.0, (0.1, 0.1)), "size"),
    (lambda: plate_with_hole((1.0, 1.0), (0.1, -0.1)), "hole"),
    (lambda: plate_with_hole((1.0, 1.0), (0.1, 0.1), hole_center=(0, 0, 0)), "hole_center"),
    (lambda: plate_with_hole((1.0, 1.0), (0.1, 0.1), hole_center=(0, math.inf)),
     "hole_center"),
    (lambda: plate_with_hole((1.0, 1.0), (0.1, 0.1), center=(0, 0)), "center"),
    (lambda: cylinder(0.1, None), "length"),
    (lambda: cylinder(0.1, 0.1, center=(0, 0)), "center"),
    (lambda: cylinder(0.1, 0.1, axis=(0, 0, math.nan)), "axis"),
    (lambda: cylinder(0.1, 0.1, closed="no"), "closed"),
])
def test_generator_arguments_are_named(make, name):
    with pytest.raises(ValueError, match=rf"^{name} must"):
        make()


def test_mesh_and_motion_numbers_are_named():
    v, t = [[0.0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]
    with pytest.raises(ValueError, match="merge_tolerance must be a number"):
        Mesh(v, t, merge_tolerance="fine")
    with pytest.raises(ValueError, match="angular_velocity must be a number"):
        Mesh(v, t).rotating((0, 0, 0), (0, 0, 1), "fast")
    with pytest.raises(ValueError, match="scale must be a number"):
        Mesh.from_file("x.stl", scale="mm")


def test_an_ascii_stl_reads_without_a_warning(tmp_path):
    cylinder(0.05, 0.02, segments=12).to_file(tmp_path / "a.stl", binary=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(Mesh.from_file(tmp_path / "a.stl")) == 48


def test_a_truncated_binary_stl_is_called_truncated(tmp_path):
    path = cylinder(0.05, 0.02, segments=12).to_file(tmp_path / "b.stl")
    data = path.read_bytes()
    cut = tmp_path / "cut.stl"
    cut.write_bytes(data[:1000])
    with pytest.raises(ValueError, match=r"cut.stl.*truncated.*48 triangles.*2484 bytes.*"
                                         r"1000 bytes"):
        Mesh.from_file(cut)


def test_an_ascii_stl_with_a_utf8_name_is_not_taken_for_a_binary_one(tmp_path):
    path = cylinder(0.05, 0.02, segments=12).to_file(tmp_path / "a.stl", binary=False)
    text = path.read_text().split("\n", 1)[1]
    path.write_text("solid Bauteil_\u00e4\n" + text, encoding="utf-8")
    assert len(Mesh.from_file(path)) == 48


def test_a_directory_is_called_a_directory(tmp_path):
    (tmp_path / "x.stl").mkdir()
    with pytest.raises(ValueError, match="x.stl.*is a directory"):
        Mesh.from_file(tmp_path / "x.stl")


@pytest.mark.parametrize("suffix, fmt", [("obj", "obj"), ("ply", "ply"), ("vtu", "vtu"),
                                         ("vtk", "vtk"), ("off", "off"), ("stl", "stl")])
def test_to_file_writes_the_format_its_suffix_names(tmp_path, suffix, fmt):
    drum = cylinder(0.05, 0.02, segments=12, name="drum")
    path = drum.to_file(tmp_path / f"out.{suffix}")
    back = meshio.read(path, file_format=fmt)
    assert [c.type for c in back.cells] == ["triangle"]
    again = Mesh.from_file(path)
    assert len(again) == len(drum)
    if fmt == "stl":  # corners per triangle, float32: merged back to the shared vertices
        np.testing.assert_allclose(np.sort(again.vertices, axis=0),
                                   np.sort(drum.vertices, axis=0), atol=1e-7)
    else:
        np.testing.assert_array_equal(back.cells[0].data, drum.triangles)
        np.testing.assert_allclose(again.vertices, drum.vertices, atol=1e-7)


def test_to_file_refuses_a_suffix_it_cannot_write(tmp_path):
    drum = cylinder(0.05, 0.02, segments=12)
    for name in ("out.xyz", "out"):
        with pytest.raises(ValueError, match="names no format.*.stl"):
            drum.to_file(tmp_path / name)
        assert not (tmp_path / name).exists()
