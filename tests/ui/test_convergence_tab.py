"""The "Error vs run time" tab: a study of the form's scene, run in the background, shown
as a table and a log-log plot; bad fields are named; Cancel stops between chunks."""
import math

import pytest
from PySide6.QtCore import Qt

from factories import scene_path
from pancoat.core.scene import load_scene
from pancoat.ui.convergence_tab import SHORT_COUNT, SHORT_DURATION, short_scene

TWO_TABLETS = scene_path("two_tablets_table43.toml")


def two_tablet_file(tmp_path, duration):
    """The Table 4.3 two-tablet impact (the rebound is over by 0.3 ms), lasting ``duration`` [s]."""
    text = open(TWO_TABLETS).read().replace("duration = 0.01\n", f"duration = {duration!r}\n")
    p = tmp_path / "two.toml"
    p.write_text(text)
    return p


def column(tab, head):
    heads = [tab.table.horizontalHeaderItem(j).text() for j in range(tab.table.columnCount())]
    j = heads.index(head)
    return [tab.table.item(i, j).text() for i in range(tab.table.rowCount())]


def test_the_tab_exists_and_states_the_short_version_of_a_drum_scene(window):
    win = window
    names = [win.tabs.tabText(i) for i in range(win.tabs.count())]
    assert names == ["Run", "Error vs run time"]
    # the default scene: 180 tablets in a 12 cm drum, 2.5 s of turning
    scene = win.form.scene
    assert scene.drum is not None and scene.particle_count == 180
    text, said = short_scene(scene)
    short = load_scene(text)
    assert short.particle_count == SHORT_COUNT and short.run.duration == SHORT_DURATION
    assert short.drum.diameter == scene.drum.diameter and short.drum.speed_rpm == scene.drum.speed_rpm
    assert f"{SHORT_COUNT} of 180 particles" in win.convergence.scene_label.text() == said
    assert "collision scenes run as they are" in win.convergence.rule.text()


def test_a_study_of_a_collision_fills_table_and_plot(qtbot, window, tmp_path):
    win = window
    assert win.open_path(two_tablet_file(tmp_path, 0.001))
    tab = win.convergence
    assert "run as it is: 2 bodies" in tab.scene_label.text()
    win.tabs.setCurrentWidget(tab)
    # 3e-4 s is past the stability limit (9.3e-5 s): the guard stops that run, not the study
    tab.dt_edit.setText("2e-6, 5e-6, 2e-5, 3e-4")
    tab.ref_edit.setText("5e-7")
    qtbot.mouseClick(tab.run_btn, Qt.LeftButton)
    assert tab.state == "running" and not tab.run_btn.isEnabled() and not win.run_btn.isEnabled()
    qtbot.waitUntil(lambda: tab.state == "idle", timeout=15000)
    assert tab.last_status == "complete", tab.message.text()
    assert win.run_btn.isEnabled()
    # the failed dt is named above the table, the study is still complete
    assert tab.message.isVisible() and "dt = 0.0003 s failed (guard:" in tab.message.text()
    # one row per dt, the auto row between, and the reference last
    dts = [float(x) for x in column(tab, "dt [s]")]
    which = column(tab, "which")
    assert which == ["", "auto", "", "", "", "reference"]
    listed = [d for d, w in zip(dts, which) if w == ""]
    assert listed == [2e-6, 5e-6, 2e-5, 3e-4] and dts[-1] == 5e-7
    walls = [float(x) for x in column(tab, "wall [s]")]
    assert all(math.isfinite(w) and w > 0 for w in walls)
    # the failed dt is shown as failed; the others are reported
    status = column(tab, "status")
    assert status[4].startswith("guard:") and column(tab, "velocity error [m/s]")[4] == "failed"
    ok = [i for i, w in enumerate(which) if w == "" and not status[i].startswith("guard")]
    for m, unit in (("velocity", "m/s"), ("spin", "rad/s")):
        err = [float(column(tab, f"{m} error [{unit}]")[i]) for i in ok]
        assert 0 < err[0] < err[1] < err[2], (m, err)          # smaller dt, smaller error
    # each finished run was handed over as it ended, the reference last
    assert [r.label for r in tab.results][-1] == "reference" and len(tab.results) == 6
    assert "done in" in tab.progress_label.text()
    # the plot: one curve per metric, the auto point labelled with its dt
    assert set(tab.curves) == {"velocity", "spin", "energy"}
    x, y = tab.curves["velocity"].getData()
    assert len(x) == 4                                       # 3 good dts + auto
    auto_dt = next(r.dt for r in tab.study.rows if r.label == "auto")
    assert auto_dt == pytest.approx(dts[which.index("auto")], rel=1e-3)
    assert tab.auto_label.toPlainText() == f'dt = "auto" = {auto_dt:.3g} s'
    assert "wall time" in tab.plot.getAxis("bottom").labelText


@pytest.mark.parametrize("field, dts, ref, says", [
    ("dt", "1e-6, abc", "", "dt list = '1e-6, abc'"),
    ("dt", "0, 1e-6", "", "dt list"),
    ("ref", "1e-6,2e-6", "5e-6", "reference dt = 5e-06 s: must be smaller"),
])
def test_a_bad_field_is_named_and_nothing_runs(qtbot, window, field, dts, ref, says):
    tab = window.convergence
    window.tabs.setCurrentWidget(tab)
    tab.dt_edit.setText(dts)
    tab.ref_edit.setText(ref)
    qtbot.mouseClick(tab.run_btn, Qt.LeftButton)
    assert tab.state == "idle" and tab.worker is None
    assert tab.message.isVisible() and says in tab.message.text()
    edit = tab.dt_edit if field == "dt" else tab.ref_edit
    assert "border" in edit.styleSheet()
    tab.dt_edit.setText("1e-6")                               # editing clears the mark
    assert edit.styleSheet() == ""


def test_an_invalid_scene_is_named_in_the_tab(qtbot, window):
    win = window
    win.form.shape.setCurrentText("tablet")
    win.form.center.setValue(5.1)
    win.form.edge.setValue(6.0)                 # edge thicker than the centre: not a tablet
    win.form.revalidate()
    assert win.form.error.key == "particles.edge_thickness"
    tab = win.convergence
    win.tabs.setCurrentWidget(tab)
    qtbot.mouseClick(tab.run_btn, Qt.LeftButton)
    assert tab.state == "idle" and tab.message.isVisible()
    assert win.form.error.key in tab.message.text() and "form" in tab.message.text()


def test_cancel_stops_at_the_next_chunk(qtbot, window, tmp_path):
    win = window
    assert win.open_path(two_tablet_file(tmp_path, 0.01))
    tab = win.convergence
    win.tabs.setCurrentWidget(tab)
    tab.dt_edit.setText("1e-7")                              # and a 2.5e-8 s reference: ~0.5 M steps
    qtbot.mouseClick(tab.run_btn, Qt.LeftButton)
    # (a precondition, not a speed claim: on a busy 2-core CI machine run 1 took over 10 s)
    qtbot.waitUntil(lambda: tab.progress_label.text().startswith("run 2"), timeout=60000)
    worker, thread = tab.worker, tab.thread
    qtbot.mouseClick(tab.cancel_btn, Qt.LeftButton)
    assert tab.state == "cancelling" and not tab.cancel_btn.isEnabled()
    qtbot.waitUntil(lambda: tab.state == "idle", timeout=5000)
    assert tab.last_status == "cancelled" and "cancelled" in tab.progress_label.text()
    assert worker.cancelled_at - worker.cancel_requested_at < 0.5
    assert thread.wait(2000) and tab.study is None
    assert tab.run_btn.isEnabled() and win.run_btn.isEnabled()
