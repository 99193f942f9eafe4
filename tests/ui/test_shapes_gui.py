"""The GUI asks the particle shape (core/shapes.py ParticleShape): the form's rows, the
side-view sketch and the render glyph of tablets, spheres and capsules."""
import math

import numpy as np
import pytest
from PySide6.QtGui import QImage

from factories import TABLET_8MM, scene_toml
from pancoat.core.scene import dump_toml, load_scene
from pancoat.core.shapes import CapsuleGeometry, SphereGeometry, TabletGeometry
from pancoat.core.simulation import drum_fill_positions
from pancoat.ui.render import AROUND, DrumRenderer, DrumView, revolved_surface

#: the [particles] length keys of each shape, as the scene reference (README) states them
KEYS = {"tablet": {"diameter", "center_thickness", "edge_thickness"},
        "sphere": {"diameter"},
        "capsule": {"diameter", "length"}}
CAPSULE = {"shape": "capsule", "diameter": 0.006, "length": 0.015}


@pytest.fixture
def form(qtbot):
    from pancoat.ui.form import SceneForm
    f = SceneForm()
    qtbot.addWidget(f)
    f.show()
    return f


def shown_length_keys(f):
    return {key for key, w in f.length_rows.items() if w.isVisible()}


def test_capsule_form_shows_its_rows_and_round_trips_through_load_scene(form):
    f = form
    assert [f.shape.itemText(i) for i in range(f.shape.count())] == ["tablet", "sphere", "capsule"]
    assert shown_length_keys(f) == KEYS["tablet"]
    f.shape.setCurrentText("capsule")
    f.diameter.setValue(6.0)            # mm
    f.length.setValue(15.0)             # mm
    f.revalidate()
    assert f.error is None, f.error
    assert shown_length_keys(f) == KEYS["capsule"]
    assert f.length.suffix() == " mm" and f.diameter.suffix() == " mm"
    raw = f.raw()
    assert set(raw["particles"]) == {"shape", "count"} | KEYS["capsule"]
    geom = load_scene(dump_toml(raw)).particles.geometry
    assert isinstance(geom, CapsuleGeometry)
    assert geom.diameter == pytest.approx(6e-3, rel=1e-12) and geom.length == pytest.approx(15e-3, rel=1e-12)
    # the info line is the capsule's: V = pi r^2 (L - d) + 4/3 pi r^3, m = rho V
    v = math.pi * 3e-3 ** 2 * 9e-3 + 4 / 3 * math.pi * 3e-3 ** 3
    assert f"volume {v * 1e9:.2f} mm³" in f.shape_info.text()
    assert f"mass {v * f.scene.material.density * 1e6:.1f} mg" in f.shape_info.text()
    # back to a sphere and a tablet: each shows and emits only its own keys
    for name in ("sphere", "tablet"):
        f.shape.setCurrentText(name)
        f.revalidate()
        assert f.error is None, f.error
        assert shown_length_keys(f) == KEYS[name]
        assert set(f.raw()["particles"]) == {"shape", "count"} | KEYS[name]
        assert load_scene(f.toml_text()).particles.shape == name


def test_a_capsule_scene_file_loads_into_the_form(form, tmp_path):
    p = tmp_path / "capsules.toml"
    p.write_text(scene_toml(particles=CAPSULE | {"count": 40},
                            drum={"diameter": 0.2, "width": 0.05, "speed_rpm": 10}))
    form.load_file(p)
    assert form.error is None, form.error
    assert form.shape.currentText() == "capsule" and shown_length_keys(form) == KEYS["capsule"]
    assert form.diameter.value() == pytest.approx(6.0) and form.length.value() == pytest.approx(15.0)
    assert {k: v for k, v in form.raw()["particles"].items()} == CAPSULE | {"count": 40}


def test_a_length_below_the_diameter_is_marked_at_the_length_row(form):
    form.shape.setCurrentText("capsule")
    form.diameter.setValue(8.0)
    form.length.setValue(5.0)
    form.revalidate()
    assert form.error is not None and form.error.key == "particles.length"
    assert form.length.styleSheet() != "" and form.sketch.section() is None


def image_array(widget):
    img = widget.grab().toImage().convertToFormat(QImage.Format_RGB888)
    w, h = img.width(), img.height()
    buf = np.frombuffer(img.constBits(), np.uint8, count=img.bytesPerLine() * h)
    return buf.reshape(h, img.bytesPerLine())[:, :3 * w].reshape(h, w, 3).copy()   # img's memory goes with it


def drawn_extent(widget):
    """Width and height [px] of what is drawn over the background, and the widget's size."""
    img = image_array(widget).astype(int)
    ys, xs = np.nonzero(np.abs(img - [30, 32, 36]).sum(axis=2) > 60)
    return xs.max() - xs.min() + 1, ys.max() - ys.min() + 1, img.shape[1], img.shape[0]


@pytest.mark.parametrize("particles, across, up", [
    (CAPSULE, 0.015, 0.006),                     # a capsule lies on its side: length across
    (TABLET_8MM, 2 * math.hypot(0.004, 0.0016), 0.0051),   # a tablet lies flat: the band sphere's
                                                            # diameter 2 R1 across, L2 up
])
def test_sketch_draws_the_profile_to_scale(form, particles, across, up):
    """The sketch (from the shape's outline) spans the shape's two extents at one scale,
    the largest that leaves 8 px on each side."""
    f = form
    f.load_scene_text(scene_toml(particles=particles | {"count": 10},
                                 drum={"diameter": 0.2, "width": 0.05, "speed_rpm": 10}), "t")
    assert f.error is None, f.error
    w, h, width, height = drawn_extent(f.sketch)
    s = min((width - 16) / across, (height - 16) / up)   # px per metre
    pen = 2.5                                            # the 1.5 px outline, antialiased
    assert w == pytest.approx(across * s + pen, abs=2.0)
    assert h == pytest.approx(up * s + pen, abs=2.0)
    filled = lambda: int(np.sum(np.abs(image_array(f.sketch).astype(int) - [70, 130, 200]).sum(axis=2) < 30))
    assert filled() > 0.5 * across * up * s * s          # the section is filled (a domed tablet: ~0.75)
    f.sketch.set_geometry(None)                          # an invalid shape: a message, no profile
    assert filled() == 0


def test_capsule_glyph_is_its_revolved_profile_shaded_smooth_and_the_tablet_keeps_its_crease():
    """The glyph's surface points lie on the shape and its normals are the surface's: for a
    capsule (radius r, axis segment +-l) the direction from the nearest axis point,
    everywhere (smooth: one normal a point); a tablet's rims carry two normals each."""
    cap = DrumView.for_geometry(CapsuleGeometry(6e-3, 15e-3), 0.05, 0.03)
    r, z = cap.outline
    assert max(r) == pytest.approx(3e-3) and (min(z), max(z)) == pytest.approx((-7.5e-3, 7.5e-3))
    pts, nrm, tris = revolved_surface(cap.outline)
    assert len(pts) == AROUND * len(r)                    # no vertex doubled: no crease
    axis = np.c_[np.zeros((len(pts), 2)), np.clip(pts[:, 2], -4.5e-3, 4.5e-3)]
    assert np.linalg.norm(pts - axis, axis=1) == pytest.approx(3e-3, rel=1e-9)
    true_n = (pts - axis) / 3e-3
    # vertex normals are the mean of the two segments' (15 deg apart on the arcs, 90 deg
    # turned through at the ends of the cylinder): within half a segment of the surface's
    assert np.min(np.sum(nrm * true_n, axis=1)) > math.cos(math.radians(7.6))
    # outward winding: each triangle's face normal points away from the axis
    face = np.cross(pts[tris[:, 1]] - pts[tris[:, 0]], pts[tris[:, 2]] - pts[tris[:, 0]])
    centre = pts[tris].mean(axis=1)
    c_axis = np.c_[np.zeros((len(tris), 2)), np.clip(centre[:, 2], -4.5e-3, 4.5e-3)]
    assert np.all(np.sum(face * (centre - c_axis), axis=1) > 0)
    tab = DrumView.for_geometry(TabletGeometry(3.2e-3, 5.1e-3, 8e-3), 0.05, 0.03)
    pts, nrm, _ = revolved_surface(tab.outline)
    assert len(pts) == AROUND * (len(tab.outline[0]) + 2)   # the two rims are doubled
    rim = np.isclose(np.hypot(pts[:, 0], pts[:, 1]), 4e-3) & np.isclose(np.abs(pts[:, 2]), 1.6e-3)
    assert rim.sum() == 2 * 2 * AROUND
    # at the top rim: the band sphere's normal (through the centre) and the cap sphere's
    # (through (0, 0, -Z)), Z = R2 - L2/2 with R2 = ((L3/2)^2 + h^2) / 2h
    h = (5.1e-3 - 3.2e-3) / 2
    Z = (4e-3 ** 2 + h * h) / (2 * h) - 2.55e-3
    p0 = np.array([4e-3, 0.0, 1.6e-3])
    at = np.flatnonzero(np.all(np.isclose(pts, p0, atol=1e-12), axis=1))
    expected = [p0 / np.linalg.norm(p0), (p0 + [0, 0, Z]) / np.linalg.norm(p0 + [0, 0, Z])]
    # (the segments' normals: within half a segment, 2 atan(L1/L3) / 6 / 2 = 3.6 deg on the band)
    for e in expected:
        assert max(float(nrm[i] @ e) for i in at) > math.cos(math.radians(4.0))
    assert float(expected[0] @ expected[1]) < math.cos(math.radians(30.0))    # a real crease
    assert DrumView.for_geometry(SphereGeometry(8e-3), 0.05, 0.03).outline is None


def test_capsule_axis_is_body_z_as_the_tablets():
    """One capsule at the centre, seen from +y with world z up: unrotated its axis (body z)
    is vertical, so it is length/diameter times taller than wide; turned 90 deg about y
    (body z -> world x) it is as much wider than tall."""
    r = DrumRenderer(DrumView.for_geometry(CapsuleGeometry(6e-3, 15e-3), 0.012, 0.01), (240, 240))
    bg = r.render(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), 0.0, speed_range=(0, 0.2))
    ext = []
    for q in ([1.0, 0.0, 0.0, 0.0], [math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0]):
        img = r.render(np.zeros((1, 3)), np.array([q]), [0.1], 0.0, speed_range=(0, 0.2))
        ys, xs = np.nonzero(np.any(img != bg, axis=2))
        ext.append((xs.max() - xs.min() + 1, ys.max() - ys.min() + 1))
    r.close()
    (w0, h0), (w1, h1) = ext
    assert h0 / w0 == pytest.approx(2.5, rel=0.1)
    assert w1 / h1 == pytest.approx(2.5, rel=0.1)


def test_a_capsule_scene_renders_its_particles():
    scene = load_scene(scene_toml(particles=CAPSULE | {"count": 12},
                                  drum={"diameter": 0.1, "width": 0.03, "speed_rpm": 10}))
    view = DrumView.for_scene(scene)
    assert view.outline is not None
    rng = np.random.default_rng(3)
    pos = drum_fill_positions(scene, 12, rng)
    q = rng.normal(size=(12, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    r = DrumRenderer(view, (320, 240))
    img = r.render(pos, q, rng.uniform(0, 0.2, 12), 0.0, speed_range=(0, 0.2))
    empty = r.render(np.zeros((0, 3)), np.zeros((0, 4)), np.zeros(0), 0.0, speed_range=(0, 0.2))
    r.close()
    hit = np.any(img != empty, axis=2)
    # 12 capsules of about 6 x 15 mm in a 10 cm drum filling 240 px of height at 1.06 R:
    # each covers some 6 x 15 / (1.06 * 100 / 240)^2 ~ 460 px seen side-on, fewer end-on
    assert 0.01 < hit.mean() < 0.2
    assert len(np.unique(img[hit], axis=0)) > 100          # shaded and speed-coloured
