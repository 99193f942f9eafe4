"""Mesh walls at load: reading STL, the faults refused by name, baffles, features."""
import math

import numpy as np
import pytest

from factories import TABLET_8MM, pancoat, scene_toml
from pancoat.core import mesh
from pancoat.core.scene import SceneError, load_scene

DRUM = {"diameter": 0.12, "width": 0.04, "speed_rpm": 20.0, "fill_fraction": 0.3}


def square(size=0.02, z=-0.05, n=4):
    """An open n x n grid of squares (2 n^2 coplanar triangles) at height z, normal +z."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    v = np.array([(x, y, z) for y in xs for x in xs])
    f = []
    for j in range(n):
        for i in range(n):
            a = j * (n + 1) + i
            f += [(a, a + 1, a + n + 2), (a, a + n + 2, a + n + 1)]
    return mesh.Triangles(v, np.array(f))


def box(lo, hi):
    """A closed box with outward normals (12 triangles)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    v = np.array([[lo[0] if i & 1 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                   lo[2] if i & 4 == 0 else hi[2]] for i in range(8)])
    f = np.array([(0, 2, 3), (0, 3, 1), (4, 5, 7), (4, 7, 6), (0, 1, 5), (0, 5, 4),
                  (2, 6, 7), (2, 7, 3), (0, 4, 6), (0, 6, 2), (1, 3, 7), (1, 7, 5)])
    return mesh.Triangles(v, f)


def write_ascii(path, corners):
    lines = ["solid test"]
    for t in corners:
        n = np.cross(t[1] - t[0], t[2] - t[0])
        lines.append(f"facet normal {n[0]:e} {n[1]:e} {n[2]:e}\n outer loop")
        lines += [f"  vertex {float(p[0])!r} {float(p[1])!r} {float(p[2])!r}" for p in t]
        lines.append(" endloop\nendfacet")
    lines.append("endsolid test")
    path.write_text("\n".join(lines) + "\n")


def scene_with(tmp_path, stl_name, **mesh_keys):
    text = scene_toml(particles=TABLET_8MM, drum=DRUM)
    text += "[[mesh]]\n" + f'file = "{stl_name}"\n' + "".join(
        f"{k} = {v}\n" for k, v in mesh_keys.items())
    p = tmp_path / "scene.toml"
    p.write_text(text)
    return p


def refused(tmp_path, stl_name, **keys):
    with pytest.raises(SceneError) as e:
        load_scene(scene_with(tmp_path, stl_name, **keys))
    assert e.value.key == "mesh[0].file"
    assert stl_name in e.value.message
    return e.value.message


def test_binary_and_ascii_stl_read_to_the_same_triangles(tmp_path):
    b = box((-0.01, -0.01, -0.04), (0.01, 0.01, -0.03))
    mesh.write_stl(str(tmp_path / "bin.stl"), b)
    write_ascii(tmp_path / "asc.stl", b.corners)
    tb, ta = mesh.read_stl(str(tmp_path / "bin.stl")), mesh.read_stl(str(tmp_path / "asc.stl"))
    assert len(tb.faces) == len(ta.faces) == 12 and len(tb.vertices) == len(ta.vertices) == 8
    np.testing.assert_allclose(tb.corners, ta.corners, atol=1e-9)   # binary STL stores float32
    s = load_scene(scene_with(tmp_path, "asc.stl"))
    assert s.meshes[0].triangles == ta and s.meshes[0].moves_with == "drum"


def test_scale_orientation_offset_applied_in_that_order(tmp_path):
    write_ascii(tmp_path / "mm.stl", box((-10, -10, -40), (10, 10, -30)).corners)   # millimetres
    s = load_scene(scene_with(tmp_path, "mm.stl", scale=0.001, offset="[0.0, 0.005, 0.0]",
                              orientation="{axis = [0, 1, 0], angle_deg = 90}"))
    v = s.meshes[0].triangles.vertices
    # turned 90 deg about y: z -> x (x' = z cos + ..., R = Rodrigues), then moved 5 mm in y
    assert np.isclose(v[:, 1].max(), 0.015) and np.isclose(v[:, 1].min(), -0.005)
    assert np.isclose(np.abs(v[:, 0]).max(), 0.040) and np.isclose(np.abs(v[:, 2]).max(), 0.010)


def test_each_fault_is_refused_naming_the_file(tmp_path):
    (tmp_path / "empty.stl").write_bytes(b"")
    assert "no triangles" in refused(tmp_path, "empty.stl") or "not a readable" in refused(tmp_path, "empty.stl")
    (tmp_path / "junk.stl").write_text("this is not an STL file\n")
    m = refused(tmp_path, "junk.stl")
    assert "not a readable STL" in m or "no triangles" in m
    assert "no such file" in refused(tmp_path, "missing.stl")
    b = box((-0.01, -0.01, -0.04), (0.01, 0.01, -0.03)).corners
    degenerate = np.concatenate([b, [[b[0, 0], b[0, 0], b[0, 1]]]])
    write_ascii(tmp_path / "degenerate.stl", degenerate)
    assert "degenerate" in refused(tmp_path, "degenerate.stl")
    collinear = np.concatenate([b, [[[0, 0, -0.05], [0.001, 0, -0.05], [0.002, 0, -0.05]]]])
    write_ascii(tmp_path / "collinear.stl", collinear)
    assert "area is zero" in refused(tmp_path, "collinear.stl")
    write_ascii(tmp_path / "duplicate.stl", np.concatenate([b, b[3:4]]))
    assert "duplicates" in refused(tmp_path, "duplicate.stl")
    flipped = b.copy()
    flipped[5] = flipped[5][::-1]
    write_ascii(tmp_path / "flipped.stl", flipped)
    m = refused(tmp_path, "flipped.stl")
    assert "inconsistent normals" in m and "5" in m
    write_ascii(tmp_path / "big.stl", b * 1000.0)          # millimetres read as metres
    m = refused(tmp_path, "big.stl")
    assert "outside the drum" in m and "scale" in m


def test_open_surfaces_are_valid(tmp_path):
    write_ascii(tmp_path / "plate.stl", square().corners)
    s = load_scene(scene_with(tmp_path, "plate.stl", moves_with='"lab"', friction=0.2))
    assert len(s.meshes[0].triangles.faces) == 32 and s.meshes[0].friction == 0.2


def bad_files(tmp_path):
    """One file per fault the loader refuses, and the words its message must hold."""
    b = box((-0.01, -0.01, -0.04), (0.01, 0.01, -0.03)).corners
    (tmp_path / "empty.stl").write_bytes(b"")
    (tmp_path / "junk.stl").write_text("this is not an STL file\n")
    write_ascii(tmp_path / "degenerate.stl", np.concatenate([b, [[b[0, 0], b[0, 0], b[0, 1]]]]))
    write_ascii(tmp_path / "duplicate.stl", np.concatenate([b, b[3:4]]))
    flipped = b.copy()
    flipped[5] = flipped[5][::-1]
    write_ascii(tmp_path / "flipped.stl", flipped)
    write_ascii(tmp_path / "big.stl", b * 1000.0)
    return {"empty.stl": ("no triangles", "not a readable"), "junk.stl": ("not a readable", "no triangles"),
            "missing.stl": ("no such file",), "degenerate.stl": ("degenerate",),
            "duplicate.stl": ("duplicates",), "flipped.stl": ("inconsistent normals",),
            "big.stl": ("outside the drum",)}


def test_each_bad_mesh_exits_2_with_one_line_naming_the_file_and_the_fault(tmp_path):
    for name, words in bad_files(tmp_path).items():
        r = pancoat("check", str(scene_with(tmp_path, name)))
        assert r.returncode == 2, (name, r.stderr)
        err = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert len(err) == 1 and "mesh[0].file" in err[0] and name in err[0], err
        assert any(w in err[0] for w in words), err


def test_baffles_are_closed_consistent_prisms_inside_the_drum(tmp_path):
    R, W = 0.06, 0.04
    for profile, per in (("plate", 12), ("triangle", 8)):
        t = mesh.baffles(4, R, 0.02, 0.03, 0.003, phase_deg=10, profile=profile, angle_deg=20)
        assert len(t.faces) == 4 * per
        mesh.check(t, "baffles")                      # closed with consistent normals
        r = np.hypot(t.vertices[:, 0], t.vertices[:, 2])
        assert r.min() == pytest.approx(R - 0.02, rel=0.05) and r.max() < R * 1.01
        # each prism's volume from the divergence theorem: outward normals give it positive
        c = t.corners
        vol = np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum() / 6
        expect = 4 * 0.03 * 0.003 * (0.02 + R * 0.002) * (1.0 if profile == "plate" else 0.5)
        assert vol == pytest.approx(expect, rel=0.05)
    s = load_scene(scene_toml(particles=TABLET_8MM, drum=DRUM) + "[drum.baffles]\ncount = 4\nheight = 0.015\n")
    walls = mesh.scene_meshes(s)
    assert len(walls) == 1 and walls[0].turns and len(walls[0].triangles.faces) == 48
    path = tmp_path / "baffles.stl"
    mesh.write_stl(str(path), walls[0].triangles)
    back = mesh.read_stl(str(path))
    np.testing.assert_allclose(back.corners, walls[0].triangles.corners, atol=1e-8)


def test_baffle_keys_refused_by_name():
    base = scene_toml(particles=TABLET_8MM, drum=DRUM)
    for extra, key in (("count = 4\nheight = 0.08\n", "drum.baffles.height"),
                       ("count = 4\nheight = 0.01\nlength = 0.05\n", "drum.baffles.length"),
                       ("count = 4\nheight = 0.01\nlength = 0.03\naxial_offset = 0.01\n", "drum.baffles.axial_offset"),
                       ("count = 0\nheight = 0.01\n", "drum.baffles.count"),
                       ("count = 4\nheight = 0.01\nprofile = \"fin\"\n", "drum.baffles.profile")):
        with pytest.raises(SceneError) as e:
            load_scene(base + "[drum.baffles]\n" + extra)
        assert e.value.key == key, (extra, e.value.message)


def test_mesh_walls_need_a_pan_mesh_and_a_kernel(tmp_path):
    with pytest.raises(SceneError) as e:
        load_scene(scene_toml(particles=TABLET_8MM, drum=DRUM | {"walls": "mesh"}))
    assert e.value.key == "drum.walls"
    with pytest.raises(SceneError) as e:
        load_scene(scene_toml(particles={"shape": "capsule", "diameter": 0.004, "length": 0.012}, drum=DRUM)
                   + "[drum.baffles]\ncount = 4\nheight = 0.015\n")
    assert e.value.key == "particles.shape" and "mesh walls" in e.value.message


def test_features_flat_grid_and_bent_cylinder():
    f = mesh.features(square(n=4))
    # interior edges of a flat grid are no features; the 16 boundary edges are
    assert f.edge.sum() == 16
    # corners: only those on the boundary bend (open rim); interior ones lie flat
    assert f.vertex.sum() == 16
    cyl = mesh.cylinder(0.06, 0.04, 60)
    assert len(cyl.faces) == 240
    mesh.check(cyl, "cylinder")
    fc = mesh.features(cyl)
    # every edge of the 60-gon bends (6 deg between wall facets, 90 at the rims, 6 between
    # cap wedges is flat: the caps are planar fans) -> wall-wall, wall-cap edges active
    n_edges = 240 * 3 // 2
    flat_cap_edges = 2 * 60                 # the spokes of the two planar end caps
    flat_wall_diagonals = 60                # each wall quad's diagonal is flat
    assert fc.edge.sum() == n_edges - flat_cap_edges - flat_wall_diagonals
    # cylinder normals point into the drum
    c = cyl.corners.mean(axis=1)
    n = cyl.normals
    wall = np.abs(n[:, 1]) < 0.5
    assert np.all(np.einsum("ij,ij->i", n[wall], c[wall]) < 0)


def test_point_triangle_distance_against_sampling():
    rng = np.random.default_rng(3)
    tri = np.array([[0.0, 0, 0], [1.0, 0.2, 0], [0.3, 0.9, 0.4]])
    p = rng.normal(size=(400, 3))
    u, v = np.meshgrid(np.linspace(0, 1, 301), np.linspace(0, 1, 301))
    m = u + v <= 1
    s = tri[0] + u[m, None] * (tri[1] - tri[0]) + v[m, None] * (tri[2] - tri[0])
    brute = np.min(np.linalg.norm(p[:, None, :] - s[None, :, :], axis=2), axis=1)
    d = mesh.point_triangle_distance(p, tri)
    assert np.all(d <= brute + 1e-12) and np.max(brute - d) < 5e-3


def test_check_writes_the_walls_as_stl(tmp_path):
    text = scene_toml(particles=TABLET_8MM, drum=DRUM) + "[drum.baffles]\ncount = 3\nheight = 0.01\n"
    (tmp_path / "s.toml").write_text(text)
    out = tmp_path / "walls.stl"
    r = pancoat("check", str(tmp_path / "s.toml"), "--walls-stl", str(out))
    assert r.returncode == 0, r.stderr
    back = mesh.read_stl(str(out))
    assert len(back.faces) == 36
    np.testing.assert_allclose(back.corners, mesh.scene_meshes(load_scene(text))[0].triangles.corners, atol=1e-8)
    r = pancoat("check", str(scene_with(tmp_path, "x.stl")), "--walls-stl", str(out))
    assert r.returncode == 2 and "x.stl" in r.stderr and "no such file" in r.stderr
