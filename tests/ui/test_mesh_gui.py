"""Triangle-mesh walls in the GUI: the Baffles group writes [drum.baffles], the Mesh walls
group loads STL files as [[mesh]] (errors marked at the entry), the view draws the walls
and turns those that move with the drum, and the baffled pan runs in the window."""
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt

from pancoat.core import mesh
from pancoat.core.scene import Baffles, dump_toml, load_scene
from pancoat.resources import SCENES


@pytest.fixture
def form(qtbot):
    from pancoat.ui.form import SceneForm
    f = SceneForm()
    qtbot.addWidget(f)
    return f


def drum_scene(**drum) -> str:
    """The bundled default (a 12 cm x 3 cm drum) with these [drum] keys."""
    raw = tomllib.loads((SCENES / "default.toml").read_text())
    raw["drum"].update(drum)
    return dump_toml(raw)


def red(widget) -> bool:
    return "#e05050" in widget.styleSheet()


def test_the_baffles_group_writes_drum_baffles_in_si_and_marks_errors_at_their_field(form, qtbot):
    f, g = form, form.baffles
    assert not g.isChecked() and "baffles" not in f.raw()["drum"] and f.scene.drum.baffles is None
    g.setChecked(True)                              # the user ticks the group: four plates, as shown
    f.revalidate()
    assert f.error is None, f.error
    assert f.scene.drum.baffles == Baffles(count=4, height=pytest.approx(0.009), thickness=0.003)
    assert g.length.value() == "auto" and g.length.number.si() == pytest.approx(0.03)   # full width, shown
    g.count.setValue(3)
    g.height.setValue(12.0)                         # mm
    g.thickness.setValue(4.0)                       # mm
    g.length.set_value(0.02)                        # m: 20 mm of the 30 mm width
    g.axial_offset.setValue(-4.0)                   # mm
    g.phase.setValue(15.0)                          # deg
    g.angle.setValue(20.0)                          # deg
    g.profile.setCurrentText("triangle")
    f.revalidate()
    assert f.error is None, f.error
    want = Baffles(count=3, height=0.012, thickness=0.004, length=0.02, axial_offset=-0.004, phase_deg=15.0,
                   angle_deg=20.0, profile="triangle")
    for scene in (f.scene, load_scene(f.toml_text())):   # the form's TOML loads as the CLI loads it
        b = scene.drum.baffles
        assert (b.count, b.profile) == (want.count, want.profile)
        for k in ("height", "thickness", "length", "axial_offset", "phase_deg", "angle_deg"):
            assert getattr(b, k) == pytest.approx(getattr(want, k)), k
    assert "3 triangle baffles" in g.info.text()
    # the loader's refusals, marked at the field its key names
    g.length.set_value("auto")
    g.axial_offset.setValue(0.0)
    g.height.setValue(58.0)                         # >= 0.9 x the 60 mm radius
    f.revalidate()
    assert f.error.key == "drum.baffles.height" and red(g.height) and "drum.baffles.height" in f.error_label.text()
    assert f.widget_for("drum.baffles.height") is g.height
    g.height.setValue(12.0)
    g.axial_offset.setValue(10.0)                   # a full-width baffle moved off the middle
    f.revalidate()
    assert f.error.key == "drum.baffles.axial_offset" and red(g.axial_offset) and not red(g.height)
    g.axial_offset.setValue(0.0)
    g.angle.setValue(85.0)                          # beyond the loader's +-80 deg
    f.revalidate()
    assert f.error.key == "drum.baffles.angle_deg" and red(g.angle)
    g.angle.setValue(0.0)
    f.revalidate()
    assert f.error is None and f.scene.drum.baffles.length is None     # full width: no length written
    # no table without baffles: count 0, or the group unchecked
    g.count.setValue(0)
    f.revalidate()
    assert "baffles" not in f.raw()["drum"] and f.scene.drum.baffles is None
    g.count.setValue(2)
    g.setChecked(False)
    f.revalidate()
    assert "baffles" not in f.raw()["drum"] and f.scene.drum.baffles is None
    # a scene file's [drum.baffles] fills the group, and its keys not shown are kept
    text = drum_scene(baffles={"count": 6, "height": 0.01, "thickness": 0.002, "friction": 0.2})
    f.load_scene_text(text, "six")
    assert g.isChecked() and g.count.value() == 6 and g.height.value() == pytest.approx(10.0)
    assert f.scene.drum.baffles.friction == 0.2 and load_scene(f.toml_text()).drum == load_scene(text).drum


def _turning_points(actor, points):
    """Where the actor's matrix puts these points (the drawn positions)."""
    m = actor.GetMatrix()
    M = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
    return np.c_[points, np.ones(len(points))] @ M.T[:, :3]


def test_the_view_draws_the_baffles_and_turns_them_with_the_drum(tmp_path):
    from pancoat.ui.render import DrumRenderer, DrumView
    plain = load_scene(drum_scene())
    baffled = load_scene(drum_scene(baffles={"count": 4, "height": 0.015, "thickness": 0.004}))
    lab_wall = tmp_path / "lab.stl"                 # a fixed plate in the lab, below the axis
    mesh.write_stl(str(lab_wall), mesh.baffles(1, 0.05, 0.01, 0.02, 0.004, phase_deg=-90.0))
    raw = tomllib.loads(drum_scene(baffles={"count": 4, "height": 0.015, "thickness": 0.004}))
    raw["mesh"] = [{"file": str(lab_wall), "moves_with": "lab"}]
    both = load_scene(dump_toml(raw))
    view = DrumView.for_scene(both)
    assert [(g.kind, g.turns) for g in view.meshes] == [("wall", False), ("baffles", True)]
    assert DrumView.for_scene(plain).meshes == () and view.cylinder
    n = 30
    rng = np.random.default_rng(2)
    pos = np.c_[rng.uniform(-0.03, 0.03, n), rng.uniform(-0.01, 0.01, n), rng.uniform(-0.05, -0.03, n)]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    v = rng.uniform(0, 0.2, n)
    r0 = DrumRenderer(DrumView.for_scene(plain), (320, 240))
    r = DrumRenderer(view, (320, 240))
    try:
        (lab, *lab_actors), (baffles, *baffle_actors) = r.mesh_actors
        assert baffles.triangles == mesh.scene_meshes(baffled)[0].triangles
        a0 = r.render(pos, q, v, 0.0, speed_range=(0, 0.2))
        assert np.mean(np.any(a0 != r0.render(pos, q, v, 0.0, speed_range=(0, 0.2)), axis=2)) > 0.005
        angle = 0.7
        a1 = r.render(pos, q, v, angle, speed_range=(0, 0.2))
        assert np.mean(np.any(a0 != a1, axis=2)) > 0.005
        # a point p of a turning wall at drum angle 0 is drawn at (c x + s z, y, -s x + c z)
        p = baffles.triangles.vertices
        c, s = math.cos(angle), math.sin(angle)
        want = np.c_[c * p[:, 0] + s * p[:, 2], p[:, 1], -s * p[:, 0] + c * p[:, 2]]
        for actor in baffle_actors:                # the surface and its outline
            assert np.allclose(_turning_points(actor, p), want, atol=1e-12)
        for actor in lab_actors:                   # the lab wall stays where it is
            assert np.allclose(_turning_points(actor, lab.triangles.vertices), lab.triangles.vertices)
        r.render(pos, q, v, 0.0, speed_range=(0, 0.2))
        assert np.allclose(_turning_points(baffle_actors[0], p), p, atol=1e-12)
    finally:
        r.close()
        r0.close()


def pan_stl(tmp_path, scale=1.0) -> Path:
    """A closed 40-gon pan just inside the 12 cm x 3 cm drum, its coordinates x ``scale``."""
    path = tmp_path / f"pan_x{scale:g}.stl"
    mesh.write_stl(str(path), mesh.cylinder(0.0595, 0.0298, sides=40).transformed(scale))
    return path


def test_a_loaded_stl_is_a_mesh_wall_and_a_file_in_mm_read_as_m_is_marked_at_its_entry(form, qtbot, tmp_path,
                                                                                        monkeypatch):
    from pancoat.ui.render import DrumView
    f, g = form, form.meshes
    assert g.meshes == [] and not g.walls_row.isVisibleTo(g) and "mesh" not in f.raw()
    monkeypatch.chdir(tmp_path)
    pan = pan_stl(tmp_path)
    ed = f.load_mesh(pan.name)                      # as "Load mesh…" calls it with the chosen file
    f.revalidate()
    assert f.error is None, f.error
    m, = f.scene.meshes
    assert f.raw()["mesh"][0]["file"] == str(pan) and m.file == str(pan)    # the absolute path is written
    assert len(m.triangles.faces) == 160 and m.moves_with == "drum" and m.friction is None
    assert g.walls_row.isVisibleTo(g) and "walls" in f.raw()["drum"] and "160 triangles" in ed.info.text()
    assert not ed.error.isVisibleTo(ed)
    # the same pan in mm, loaded as m: the loader's message at the entry, the file marked
    big = pan_stl(tmp_path, 1000.0)
    ed2 = f.load_mesh(str(big))
    f.revalidate()
    assert f.error.key == "mesh[1].file" and red(ed2.file) and not red(ed.file)
    assert ed2.error.isVisibleTo(ed2) and "lies outside the drum" in ed2.error.text()
    assert ed2.error.text() == "⚠ " + f.error.message and not ed.error.isVisibleTo(ed)
    ed2.units.setCurrentText("mm")                  # the file's unit: scale 0.001
    ed2.moves_with.setCurrentText("lab")
    ed2.friction.set_value(0.3)
    f.revalidate()
    assert f.error is None, f.error
    assert not ed2.error.isVisibleTo(ed2) and not red(ed2.file)
    assert f.scene.meshes[1].scale == 0.001 and f.scene.meshes[1].moves_with == "lab"
    assert f.scene.meshes[1].friction == 0.3
    a, b = (m.triangles for m in f.scene.meshes)    # the same pan, in metres (to float32's digits)
    assert np.array_equal(a.faces, b.faces) and np.allclose(a.vertices, b.vertices, rtol=1e-6, atol=1e-9)
    # the pan bounds the bed: the view draws no analytic cylinder
    g.walls.setCurrentIndex(g.walls.findData("mesh"))
    f.revalidate()
    assert f.error is None, f.error
    assert f.scene.drum.walls == "mesh" and not DrumView.for_scene(f.scene).cylinder
    # walls = "mesh" with no pan that turns: the loader's error at the walls choice
    ed.moves_with.setCurrentText("lab")
    f.revalidate()
    assert f.error.key == "drum.walls" and red(g.walls)
    # a scene file's [[mesh]], relative to the file, loads into the group and back
    (tmp_path / "scenes").mkdir()
    raw = tomllib.loads(drum_scene(walls="mesh"))
    raw["mesh"] = [{"file": f"../{pan.name}", "restitution": 0.5}]
    scene_file = tmp_path / "scenes" / "pan.toml"
    scene_file.write_text(dump_toml(raw))
    f.load_file(scene_file)
    assert f.error is None, f.error
    assert [e.path for e in g.meshes] == [str(pan)] and f.scene.meshes[0].restitution == 0.5
    again = load_scene(f.toml_text())
    assert (again.drum, again.meshes) == (load_scene(scene_file).drum, load_scene(scene_file).meshes)
    # removing the last mesh leaves the analytic drum
    qtbot.mouseClick(g.meshes[0].remove_btn, Qt.LeftButton)
    f.revalidate()
    assert f.error is None and f.scene.meshes == () and f.scene.drum.walls == "analytic"
    assert "mesh" not in f.raw() and "walls" not in f.raw()["drum"] and not g.walls_row.isVisibleTo(g)
    # without a [drum] a mesh is a lab wall, and there is no walls choice to make
    raw = tomllib.loads((SCENES / "drop_on_floor.toml").read_text())
    raw["mesh"] = [{"file": str(pan), "moves_with": "lab"}]
    f.load_raw(raw, "floor")
    assert f.error is None, f.error
    assert len(f.scene.meshes) == 1 and not g.walls_row.isVisibleTo(g) and "drum" not in f.raw()
    assert not f.baffles.isEnabled()


def short_baffled_pan(tmp_path, count=60, duration=0.3) -> Path:
    """resources/scenes/baffled_pan.toml with 60 tablets, 0.1 s of settling and 0.3 s of
    turning (0.19 rad at 6 rpm): about 10 s in the window on one core."""
    raw = tomllib.loads((SCENES / "baffled_pan.toml").read_text())
    raw["particles"]["count"] = count
    raw["run"].update(duration=duration, output_interval=0.02)
    raw["drum"]["settle_time"] = 0.1
    p = tmp_path / "baffled_pan_short.toml"
    p.write_text(dump_toml(raw))
    return p


@pytest.mark.slow          # a run in the GUI, 10-40 s on a shared machine
def test_the_baffled_pan_runs_in_the_window_with_its_baffles_turning(qtbot, window, tmp_path):
    win = window
    assert win.open_path(short_baffled_pan(tmp_path))
    f = win.form
    assert f.baffles.isChecked() and f.baffles.count.value() == 4 and f.baffles.height.value() == pytest.approx(20.0)
    qtbot.mouseClick(win.run_btn, Qt.LeftButton)
    qtbot.waitUntil(lambda: win.run_state == "idle", timeout=90000)
    assert win.last_status == "complete", win.last_error
    assert win.replay is not None
    renderer = win.renderer
    nf = win.slider.maximum() + 1
    angles = win.replay["frames/drum_angle"][()]
    assert angles[-1] - angles[0] > 0.05                    # the drum turned

    def drawn(i):
        n0 = win.images_shown
        win.slider.setValue(i)
        qtbot.waitUntil(lambda: win.images_shown > n0, timeout=10000)
        qtbot.wait(150)                                     # a tick started before the change may land first
        n1 = win.images_shown
        renderer.set_camera(0.0, 0.0, 1.0)                  # one more draw of this frame
        qtbot.waitUntil(lambda: win.images_shown > n1, timeout=10000)
        (g, surface, _outline), = renderer.renderer.mesh_actors
        return g, surface.GetOrientation()[1], win.view.image.copy()

    g, first_deg, img_first = drawn(0)
    assert g.kind == "baffles" and g.turns
    g, last_deg, img_last = drawn(nf - 1)
    # the baffles' actor is turned by each frame's drum angle (VTK reports the y angle in
    # (-90, 90] here: the drum turned well under a quarter turn)
    assert math.radians(first_deg) == pytest.approx(angles[0], abs=1e-6)
    assert math.radians(last_deg) == pytest.approx(angles[-1], abs=1e-6)
    assert np.mean(np.any(img_first != img_last, axis=2)) > 0.005
    assert len(np.unique(img_last.reshape(-1, 3), axis=0)) > 200
    scroll = f.parentWidget().parentWidget()
    scroll.ensureWidgetVisible(f.baffles)
    shot = tmp_path / "gui-baffles.png"
    assert win.grab().save(str(shot), "PNG") and shot.stat().st_size > 20_000
