"""The spray / coating GUI: the Spray group writes [[spray]], the view draws the guns and
colours by coating, the CoV plot fills live and on replay (issue 23 item 5)."""
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from PySide6.QtCore import Qt

from pancoat.core.scene import dump_toml, load_scene
from pancoat.resources import SCENES

G_PER_MIN = 1e-3 / 60.0          # kg/s
NOTES = Path("/work/notes")


def coating_rgb(share) -> np.ndarray:
    """The coating map (ui/render.py COATING_COLOURS) at these shares of the mean, 0-255."""
    from pancoat.ui.render import COATING_COLOURS
    x = [c[0] for c in COATING_COLOURS]
    return np.stack([255 * np.interp(share, x, [c[1][j] for c in COATING_COLOURS]) for j in range(3)], axis=1)


def small_spray_scene(tmp_path) -> Path:
    """The bundled default (tablets in a 12 cm drum at 20 rpm) with 60 tablets, 0.15 s of
    settling with the drum still (the fill has landed: the gun finds a bed surface), then
    0.2 s of turning: about 6 s of simulation on one core."""
    raw = tomllib.loads((SCENES / "default.toml").read_text())
    raw["particles"]["count"] = 60
    raw["run"].update(duration=0.2, output_interval=0.02)
    raw["drum"]["settle_time"] = 0.15
    p = tmp_path / "spray_gui.toml"
    p.write_text(dump_toml(raw))
    return p


@pytest.fixture
def form(qtbot):
    from pancoat.ui.form import SceneForm
    f = SceneForm()
    qtbot.addWidget(f)
    return f


def test_the_spray_group_writes_spray_tables_in_si_and_marks_errors_at_their_field(form, qtbot):
    f = form
    g = f.spray
    assert g.note.text().endswith("Not modelled: drying, spray drying, overwetting, air flow. In this ray model "
                                  "the inter-tablet CoV does not depend on the spray rate.")
    assert "spray" not in f.raw() and f.scene.sprays == () and f.scene.coating is None
    qtbot.mouseClick(g.add_btn, Qt.LeftButton)
    ed = g.nozzles[0]
    ed.gun_to_bed.setValue(30.0)                    # mm
    ed.axial_position.setValue(-5.0)                # mm
    ed.rate.setValue(50.0)                          # g/min
    ed.solids.setValue(20.0)                        # %
    ed.half_angles.parts[0].setValue(30.0)          # deg
    ed.start_mode.setCurrentText("when settled")
    f.revalidate()
    assert f.error is None, f.error
    sp, = f.scene.sprays
    assert sp.gun_to_bed == pytest.approx(0.030) and sp.axial_position == pytest.approx(-0.005)
    assert sp.rate == pytest.approx(50.0 * G_PER_MIN) and sp.solids_fraction == pytest.approx(0.2)
    assert sp.pattern == "fan" and sp.half_angles_deg == pytest.approx((30.0, 8.0)) and sp.start == "settled"
    assert f.scene.coating is not None
    assert "solids 10 g/min" in ed.info.text()      # 50 g/min x 20 %
    # a bad value is refused by the loader and marked at its field, by key
    ed.solids.setValue(0.0)
    f.revalidate()
    assert f.error.key == "spray[0].solids_fraction" and ed.solids.styleSheet() != ""
    assert "spray[0].solids_fraction" in f.error_label.text()
    ed.solids.setValue(15.0)
    ed.placement.setCurrentText("position and aim")
    ed.position.set_si([0.0, 0.0, 0.07])            # outside the 12 cm drum
    ed.pattern.setCurrentText("cone")
    ed.half_angle.setValue(15.0)
    f.revalidate()
    assert f.error.key == "spray[0].position"
    assert f.widget_for("spray[0].position") is ed.position and ed.position.styleSheet() != ""
    ed.position.set_si([0.01, 0.0, 0.02])
    ed.direction.set_si([0.0, 0.0, -1.0])
    qtbot.mouseClick(g.add_btn, Qt.LeftButton)
    f.revalidate()
    assert f.error is None, f.error
    a, b = f.scene.sprays
    assert a.pattern == "cone" and a.half_angle_deg == 15.0 and a.position == pytest.approx((0.01, 0.0, 0.02))
    assert b.gun_to_bed is not None and "spray[1].rate" in f.fields
    g.remove_nozzle(0)
    f.revalidate()
    assert len(f.scene.sprays) == 1 and "spray[1].rate" not in f.fields
    # a scene file's [[spray]] loads into the group and back to the same scene
    text = f.scene.to_toml()
    f.load_scene_text(text, "again")
    assert load_scene(f.toml_text()) == load_scene(text)
    qtbot.mouseClick(g.nozzles[0].remove_btn, Qt.LeftButton)
    f.revalidate()
    assert f.scene.sprays == () and "spray" not in f.raw()


def test_the_view_draws_each_gun_and_colours_by_coating_share():
    from pancoat.ui.render import DrumRenderer, DrumView
    raw = tomllib.loads((SCENES / "default.toml").read_text())
    bare = load_scene(dump_toml(raw))
    raw["spray"] = [{"gun_to_bed": 0.025, "rate": 6.7e-4, "solids_fraction": 0.15},
                    {"position": [0.02, 0.0, 0.02], "direction": [-0.3, 0.0, -1.0], "pattern": "cone",
                     "half_angle_deg": 15.0, "rate": 6.7e-4, "solids_fraction": 0.15}]
    view = DrumView.for_scene(load_scene(dump_toml(raw)))
    assert len(view.nozzles) == 2 and view.nozzles[1].position == pytest.approx((0.02, 0.0, 0.02))
    rng = np.random.default_rng(1)
    n = 40
    pos = np.c_[rng.uniform(-0.03, 0.03, n), rng.uniform(-0.01, 0.01, n), rng.uniform(-0.05, -0.03, n)]
    q = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    speed = rng.uniform(0, 0.2, n)
    mass = rng.gamma(4.0, 1e-6, n)
    mass[:10] = 0.0
    r0 = DrumRenderer(DrumView.for_scene(bare), (320, 240))
    r = DrumRenderer(view, (320, 240))
    try:
        plain = r0.render(pos, q, speed, speed_range=(0, 0.2))
        by_speed = r.render(pos, q, speed, speed_range=(0, 0.2))
        assert np.mean(np.any(plain != by_speed, axis=2)) > 0.01        # the guns and their patterns
        speed_colours = r.particle_colours.copy()
        by_coating = r.render(pos, q, speed, coating=mass, colour_by="coating")
        coating_colours = r.particle_colours.copy()
        assert np.mean(np.any(by_coating != by_speed, axis=2)) > 0.01
        assert np.any(coating_colours != speed_colours, axis=1).mean() > 0.8
        assert np.abs(coating_colours.astype(int) - coating_rgb(mass / mass.mean())).max() <= 4
        assert np.abs(coating_colours[:10] - coating_rgb(np.zeros(1))).max() <= 1   # uncoated: the bare colour
        with pytest.raises(ValueError, match="coating"):
            r.render(pos, q, speed, colour_by="coating")
    finally:
        r.close()
        r0.close()


@pytest.mark.slow          # a run in the GUI, 10-40 s on a shared machine
def test_add_a_nozzle_run_and_see_coating_colours_and_the_cov_plot(qtbot, window, tmp_path):
    win = window
    assert win.open_path(small_spray_scene(tmp_path))
    f = win.form
    assert f.scene.sprays == () and not win.plots.cov.isVisible()
    qtbot.mouseClick(f.spray.add_btn, Qt.LeftButton)      # the user adds a nozzle in the form
    ed = f.spray.nozzles[0]
    ed.gun_to_bed.setValue(25.0)                          # mm above the bed
    ed.pattern.setCurrentText("cone")                     # a wide footprint on this small bed
    ed.half_angle.setValue(30.0)                          # deg
    ed.rate.setValue(60.0)                                # g/min
    ed.start_mode.setCurrentText("when settled")          # spray as the drum starts turning
    f.revalidate()
    assert f.error is None, f.error
    assert f.scene.sprays[0].rate == pytest.approx(60.0 * G_PER_MIN)
    assert win.colour_by.currentText() == "coating" and win.plots.cov.isVisible()
    qtbot.mouseClick(win.run_btn, Qt.LeftButton)
    # live: the CoV plot gets points from the progressed frames' coating_mass
    qtbot.waitUntil(lambda: len(win.plots.cov.t) >= 2, timeout=40000)
    assert all(c > 0 for c in win.plots.cov.cov)
    qtbot.waitUntil(lambda: win.run_state == "idle", timeout=40000)
    assert win.last_status == "complete", win.last_error
    # the finished run is open for replay: the whole CoV series, coating colours per frame
    assert win.replay is not None and win.replay_coating is not None
    nf = win.slider.maximum() + 1
    assert win.replay_coating.shape[0] == nf
    assert len(win.plots.cov.t) >= 6 and win.plots.cov.guide.getData()[0] is not None
    mass = win.replay_coating[()]
    coated = (mass > 0).mean(axis=1)
    partly = np.flatnonzero((coated > 0) & (coated < 1))
    k = int(partly[-1]) if len(partly) else nf - 1
    renderer = win.renderer

    def drawn(i, mode):
        n0 = win.images_shown
        win.colour_by.setCurrentText(mode)
        win.slider.setValue(i)
        qtbot.waitUntil(lambda: win.images_shown > n0, timeout=10000)
        qtbot.wait(150)                                   # a tick started before the change may land first
        n1 = win.images_shown
        win.renderer.set_colour_by(mode)                  # one more draw of this frame, in this mode
        qtbot.waitUntil(lambda: win.images_shown > n1, timeout=10000)
        return renderer.renderer.particle_colours.copy(), win.view.image.copy()

    by_speed, img_speed = drawn(k, "speed")
    by_coating, img_coating = drawn(k, "coating")
    assert by_coating.shape == by_speed.shape == (mass.shape[1], 3)
    assert np.any(by_coating != by_speed, axis=1).mean() > 0.5          # coating colours, not speed
    assert np.mean(np.any(img_coating != img_speed, axis=2)) > 0.005
    # each particle's colour is its frame-k coating as a share of the mean, on the coating map
    assert np.abs(by_coating.astype(int) - coating_rgb(mass[k] / mass[k].mean())).max() <= 4
    bare_rgb = coating_rgb(np.zeros(1))[0]
    off_bare = np.abs(by_coating.astype(int) - bare_rgb).sum(axis=1)
    well_coated = mass[k] > 0.25 * mass[k].mean()
    assert well_coated.any() and np.all(off_bare[well_coated] > 40)       # coated particles are not bare
    assert np.all(off_bare[mass[k] == 0] <= 3)                            # uncoated ones are
    # scrubbing changes the coating colours: an earlier frame, before or early in the spray
    early, _ = drawn(0, "coating")
    assert np.any(early != by_coating, axis=1).mean() > 0.2
    drawn(nf - 1, "coating")
    scroll = win.form.parentWidget().parentWidget()
    scroll.ensureWidgetVisible(win.form.spray)
    shot = tmp_path / "gui-spray.png"
    assert win.grab().save(str(shot), "PNG") and shot.stat().st_size > 20_000
    if NOTES.is_dir():
        shutil.copy(shot, NOTES / "gui-spray.png")
