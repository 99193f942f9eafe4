"""The "Error vs run time" tab: ``pancoat convergence`` on a short version of the form's scene.

The study itself is :func:`pancoat.core.convergence.study`, run by
:class:`~pancoat.ui.worker.ConvergenceWorker` in its own thread; this tab only turns the
form's scene into the short one, checks the dt fields, and shows the progress, the
table and the log-log plot (relative error against wall time, one curve per metric).

The short version (:func:`short_scene`) keeps a study to minutes instead of hours:

- drum scenes keep at most :data:`SHORT_COUNT` particles (the analysis needs
  ``analysis.MIN_PARTICLES`` = 50 for a free surface), turn for at most
  :data:`SHORT_DURATION` after settling, and settle for at most :data:`SHORT_SETTLE`
  when the settling time is a number ("auto" stays auto);
- collision scenes run as they are (they are short already).
"""
from __future__ import annotations

import math
import time
import tomllib

import numpy as np
import pyqtgraph as pg
from PySide6.QtCore import QThread, Qt, Signal
from PySide6.QtGui import QColor
from PySide6.QtWidgets import (QAbstractItemView, QCheckBox, QHBoxLayout, QHeaderView, QLabel, QLineEdit,
                               QProgressBar, QPushButton, QSplitter, QTableWidget, QTableWidgetItem,
                               QVBoxLayout, QWidget)

from pancoat.core import analysis
from pancoat.core.convergence import metrics_for, scene_kind
from pancoat.core.scene import SceneError, dump_toml, load_scene

#: the CLI's default dt list (``pancoat convergence --dt``) [s]
DEFAULT_DTS = "1e-6,2e-6,5e-6,1e-5,2e-5"
#: the short drum scene: at most this many particles ...
SHORT_COUNT = 60
#: ... turning at most this long [s] ...
SHORT_DURATION = 0.5
#: ... after settling at most this long [s] (when settle_time is a number)
SHORT_SETTLE = 0.3
#: the rule as the tab states it
RULE = (f"Short version: drum scenes keep at most {SHORT_COUNT} particles (the analysis needs "
        f"{analysis.MIN_PARTICLES} for a surface), turn at most {SHORT_DURATION:g} s and settle at most "
        f"{SHORT_SETTLE:g} s (auto stays auto); collision scenes run as they are.")

UNITS = dict(velocity="m/s", spin="rad/s", energy="J", angle="deg", profile="m/s")
COLOURS = dict(velocity=(90, 170, 255), spin=(255, 190, 60), energy=(240, 120, 120),
               angle=(90, 170, 255), profile=(120, 220, 140))
SYMBOLS = dict(velocity="o", spin="s", energy="t", angle="o", profile="s")
ERROR_STYLE = "border: 2px solid #ff6060;"


class LogAxis(pg.AxisItem):
    """A log axis that labels only 1, 2 and 5 times a power of ten: pyqtgraph's labels
    for every minor tick run into each other within a decade."""

    def logTickStrings(self, values, scale, spacing):
        out = super().logTickStrings(values, scale, spacing)
        keep = []
        for v, text in zip(values, out):
            x = 10 ** float(v) * scale
            if 1e-3 <= x < 1e4:
                text = f"{x:g}"          # "20", not "2·10¹", where plain numbers are short
            mantissa = 10 ** (float(v) - math.floor(float(v) + 1e-9)) * scale
            keep.append(text if min(abs(mantissa - k) for k in (1, 2, 5, 10)) < 1e-6 * 10 else "")
        return keep


def short_scene(scene):
    """The study's scene for the form's ``scene``: (TOML text, one line saying what was cut)."""
    kind = scene_kind(scene)             # ValueError for a scene with nothing to compare
    if kind == "collision":
        return scene.to_toml(), (f"collision scene, run as it is: {len(scene.bodies)} bodies, "
                                 f"{scene.run.duration:g} s")
    raw = tomllib.loads(scene.to_toml())
    n = scene.particle_count
    run, drum = raw["run"], raw["drum"]
    short_n = min(n, SHORT_COUNT)
    raw["particles"]["count"] = short_n
    drum.pop("fill_fraction", None)      # the count now says how many
    duration = min(float(run["duration"]), SHORT_DURATION)
    run["duration"] = duration
    run["output_interval"] = min(float(run["output_interval"]), duration / 10.0)
    settle = drum.get("settle_time", "auto")
    if settle != "auto":
        drum["settle_time"] = min(float(settle), SHORT_SETTLE)
    text = dump_toml(raw)
    load_scene(text)                     # the short scene must be valid too (SceneError otherwise)
    settle_txt = "auto" if settle == "auto" else f"{drum['settle_time']:g} s"
    return text, (f"drum scene, short version: {short_n} of {n} particles, {duration:g} s of "
                  f"{scene.run.duration:g} s turning, settling {settle_txt}, frames every "
                  f"{run['output_interval'] * 1e3:.3g} ms")


def parse_dts(text: str) -> list:
    """The dt list field: comma- (or space-) separated time steps > 0 [s]."""
    items = [x for x in text.replace(";", ",").replace(" ", ",").split(",") if x.strip()]
    try:
        dts = [float(x) for x in items]
    except ValueError:
        dts = []
    if not dts or any(not (math.isfinite(d) and d > 0) for d in dts):
        raise ValueError(f"dt list = '{text.strip()}': must be a comma-separated list of time steps > 0 [s], "
                         f"e.g. {DEFAULT_DTS}")
    return sorted(set(dts))


def parse_reference(text: str, dts) -> float | None:
    """The reference dt field: empty (= the smallest dt / 4) or a time step below the list [s]."""
    if not text.strip():
        return None
    try:
        ref = float(text)
    except ValueError:
        ref = math.nan
    if not (math.isfinite(ref) and ref > 0):
        raise ValueError(f"reference dt = '{text.strip()}': must be a time step > 0 [s], or empty for "
                         f"the smallest dt / 4")
    if ref >= min(dts):
        raise ValueError(f"reference dt = {ref:g} s: must be smaller than the smallest dt of the list "
                         f"({min(dts):g} s), or errors are measured against a coarser run")
    return ref


def _eta(s: float) -> str:
    if not math.isfinite(s):
        return "--:--"
    m, sec = divmod(int(s + 0.5), 60)
    return f"{m:02d}:{sec:02d}"


class ConvergenceTab(QWidget):
    """Error against run time for a short version of the current scene.

    Attributes (read by the tests)
    ------------------------------
    state : str           "idle", "running" or "cancelling"
    study : Study or None the last complete study
    last_status : str     "complete", "cancelled" or "failed" after a study
    message : QLabel      the error line (names the field)
    table : QTableWidget  one row per dt (and auto), then the reference
    """

    runningChanged = Signal(bool)

    def __init__(self):
        super().__init__()
        self.scene = None
        self.scene_error = ""
        self.main_busy = False
        self.state = "idle"
        self.study = None
        self.last_status = ""
        self.worker = self.thread = None
        self.results = []
        self._last_ui = 0.0

        lay = QVBoxLayout(self)
        row = QHBoxLayout()
        self.dt_edit = QLineEdit(DEFAULT_DTS)
        self.dt_edit.setToolTip("time steps to compare [s], comma-separated (pancoat convergence --dt)")
        self.ref_edit = QLineEdit()
        self.ref_edit.setPlaceholderText("smallest / 4")
        self.ref_edit.setToolTip("the fine run every error is measured against [s]; empty = the smallest dt / 4")
        self.ref_edit.setMaximumWidth(130)
        self.auto_box = QCheckBox('also dt = "auto"')
        self.auto_box.setChecked(True)
        self.run_btn = QPushButton("Run study")
        self.cancel_btn = QPushButton("Cancel")
        self.run_btn.clicked.connect(self.start)
        self.cancel_btn.clicked.connect(self.cancel)
        row.addWidget(QLabel("dt list [s]"))
        row.addWidget(self.dt_edit, 1)
        row.addWidget(QLabel("reference dt [s]"))
        row.addWidget(self.ref_edit)
        row.addWidget(self.auto_box)
        row.addWidget(self.run_btn)
        row.addWidget(self.cancel_btn)
        lay.addLayout(row)
        self.dt_edit.textChanged.connect(self._clear_marks)
        self.ref_edit.textChanged.connect(self._clear_marks)

        self.rule = QLabel(RULE)
        self.rule.setWordWrap(True)
        self.rule.setStyleSheet("color: #bbb;")
        self.scene_label = QLabel("")
        self.scene_label.setWordWrap(True)
        self.message = QLabel("")
        self.message.setWordWrap(True)
        self.message.setStyleSheet("color: #ff8080;")
        self.message.setVisible(False)
        for w in (self.rule, self.scene_label, self.message):
            lay.addWidget(w)
        prow = QHBoxLayout()
        self.progress = QProgressBar()
        self.progress.setRange(0, 1000)
        self.progress.setFormat("")
        self.progress.setFixedWidth(260)
        self.progress_label = QLabel("")
        prow.addWidget(self.progress)
        prow.addWidget(self.progress_label, 1)
        lay.addLayout(prow)

        self.table = QTableWidget(0, 0)
        self.table.setEditTriggers(QAbstractItemView.NoEditTriggers)
        self.table.verticalHeader().setVisible(False)
        self.table.setAlternatingRowColors(True)
        self.table.verticalHeader().setDefaultSectionSize(22)     # the CLI's 5 dts, auto, reference fit
        self.plot = pg.PlotWidget(title="relative error against wall time",
                                  axisItems={"bottom": LogAxis("bottom"), "left": LogAxis("left")})
        self.plot.setLogMode(x=True, y=True)
        self.plot.setLabel("bottom", "wall time of the run [s]")
        self.plot.setLabel("left", "relative error against the reference [-]")
        self.plot.showGrid(x=True, y=True, alpha=0.25)
        for side in ("bottom", "left"):          # no "(x0.001)" on a log axis: the ticks say the value
            self.plot.getAxis(side).enableAutoSIPrefix(False)
        self.plot.getPlotItem().layout.setContentsMargins(4, 4, 20, 4)
        self.legend = self.plot.addLegend(offset=(-10, 10), brush=(30, 32, 36, 210))
        self.notes = QLabel("")
        self.notes.setWordWrap(True)
        self.notes.setStyleSheet("color: #bbb;")
        split = QSplitter(Qt.Vertical)
        split.addWidget(self.table)
        bottom = QWidget()
        bl = QVBoxLayout(bottom)
        bl.setContentsMargins(0, 0, 0, 0)
        bl.addWidget(self.plot, 1)
        bl.addWidget(self.notes)
        split.addWidget(bottom)
        split.setSizes([230, 470])
        lay.addWidget(split, 1)
        self._update_buttons()

    # ------------------------------------------------------------------ scene and fields
    def set_scene(self, scene, error: str = "") -> None:
        """The form's scene (None while it holds an error, named in ``error``)."""
        self.scene, self.scene_error = scene, error
        if self.state != "idle":
            return                       # the label says what is being studied; updated at the end
        if scene is None:
            self.scene_label.setText(f"the form holds an error: {error}" if error else "no scene")
        else:
            try:
                self.scene_label.setText(short_scene(scene)[1])
            except (ValueError, SceneError) as e:
                self.scene_label.setText(str(getattr(e, "message", e)))
        self._update_buttons()

    def set_main_busy(self, busy: bool) -> None:
        """A run in the main tab shares the cores: no study meanwhile (its timings would lie)."""
        self.main_busy = busy
        self._update_buttons()

    def _update_buttons(self):
        idle = self.state == "idle"
        self.run_btn.setEnabled(idle and not self.main_busy)
        self.run_btn.setToolTip("a run is under way in the Run tab" if self.main_busy else "")
        self.cancel_btn.setEnabled(self.state == "running")
        for w in (self.dt_edit, self.ref_edit, self.auto_box):
            w.setEnabled(idle)

    def _clear_marks(self, *_):
        for w in (self.dt_edit, self.ref_edit):
            w.setStyleSheet("")

    def show_error(self, text: str, field: QWidget | None = None) -> None:
        self.message.setText("⚠ " + text)
        self.message.setVisible(True)
        if field is not None:
            field.setStyleSheet(ERROR_STYLE)

    # ------------------------------------------------------------------ running
    def start(self) -> None:
        if self.state != "idle" or self.main_busy:
            return
        self.message.setVisible(False)
        self._clear_marks()
        try:
            dts = parse_dts(self.dt_edit.text())
        except ValueError as e:
            self.show_error(str(e), self.dt_edit)
            return
        try:
            ref = parse_reference(self.ref_edit.text(), dts)
        except ValueError as e:
            self.show_error(str(e), self.ref_edit)
            return
        if self.scene is None:
            self.show_error(f"the scene is invalid: {self.scene_error or 'no scene'}. Fix this field in the "
                            f"form first.")
            return
        try:
            text, _ = short_scene(self.scene)
        except SceneError as e:
            self.show_error(f"the short version of the scene is invalid: {e.message}")
            return
        except ValueError as e:
            self.show_error(f"the scene cannot be studied: {e}")
            return
        from pancoat.ui.worker import ConvergenceWorker
        self.kind = scene_kind(self.scene)
        self.metrics = metrics_for(self.kind)
        self.study, self.results = None, []
        self._setup_table()
        self._clear_plot()
        self.notes.setText("")
        self.worker = ConvergenceWorker(text, dts, ref, self.auto_box.isChecked())
        self.thread = QThread(self)
        self.thread.setObjectName("pancoat-convergence")
        self.worker.moveToThread(self.thread)
        self.thread.started.connect(self.worker.run)
        self.worker.progressed.connect(self._progressed)
        self.worker.finished.connect(self._finished)
        self.worker.finished.connect(self.thread.quit)
        self.state = "running"
        self.t_start = time.perf_counter()
        self.progress.setValue(0)
        self.progress_label.setText("starting…")
        self._update_buttons()
        self.runningChanged.emit(True)
        self.thread.start()

    def cancel(self) -> None:
        if self.worker is not None and self.state == "running":
            self.worker.cancel()
            self.state = "cancelling"
            self.progress_label.setText("cancelling at the end of the chunk under way…")
            self._update_buttons()

    def wait(self, timeout_ms=10000) -> bool:
        return self.thread is None or self.thread.wait(timeout_ms)

    def shutdown(self) -> None:
        if self.worker is not None:
            self.worker.cancel()
        if self.thread is not None:
            self.thread.quit()
            self.thread.wait(10000)

    def _progressed(self, p):
        if p.result is not None:
            self.results.append(p.result)
            self._fill_table(self.results, None)
        now = time.perf_counter()
        if p.result is None and now - self._last_ui < 0.05 and p.fraction > 0:
            return                       # collision chunks come fast: 20 updates a second are plenty
        self._last_ui = now
        self.progress.setValue(int(1000 * p.overall))
        self.progress.setFormat(f"{100 * p.overall:.0f} %")
        which = "reference" if p.label == "reference" else ("auto" if p.label == "auto" else "")
        if self.state == "running":
            self.progress_label.setText(f"run {p.index + 1} of {p.runs}: dt = {p.dt:.3g} s"
                                        + (f" ({which})" if which else "")
                                        + f", {100 * p.fraction:.0f} %   ETA {_eta(p.eta_seconds)}")

    def _finished(self, status, payload):
        self.state = "idle"
        self.last_status = status
        wall = time.perf_counter() - self.t_start
        self.worker = None
        if status == "complete":
            self.show_study(payload)
            failed = [r for r in payload.rows if not r.status.startswith("ok")]
            if failed:
                self.show_error("; ".join(f"dt = {r.dt:g} s failed ({r.status})" for r in failed)
                                + ". Its row is marked failed; the other runs are reported.")
            self.progress.setValue(1000)
            self.progress.setFormat("100 %")
            self.progress_label.setText(f"done in {wall:.1f} s wall ({len(payload.rows)} runs and the reference)")
        elif status == "cancelled":
            self._fill_table(payload, None)
            self.progress_label.setText(f"cancelled after {wall:.1f} s wall: {len(payload)} runs finished; no "
                                        f"errors without the reference run")
        else:
            field = self.dt_edit if payload.startswith("dt list") else (
                self.ref_edit if payload.startswith("reference dt") else None)
            self.show_error(payload, field)
            self.progress_label.setText(f"failed after {wall:.1f} s wall")
        self._update_buttons()
        self.set_scene(self.scene, self.scene_error)     # the form may have changed meanwhile
        self.runningChanged.emit(False)

    def show_study(self, st) -> None:
        """Show a finished :class:`~pancoat.core.convergence.Study` (table, plot, notes)."""
        self.study, self.kind, self.metrics = st, st.kind, st.metrics
        self._setup_table()
        self._fill_table(st.rows, st.reference)
        self._fill_plot(st)
        self._notes(st)

    # ------------------------------------------------------------------ table
    def _setup_table(self):
        heads = ["dt [s]", "which", "steps", "wall [s]"]
        for m in self.metrics:
            heads += [f"{m} error [{UNITS[m]}]", f"{m} rel. [-]"]
        heads.append("status")
        self.table.clear()
        self.table.setColumnCount(len(heads))
        self.table.setHorizontalHeaderLabels(heads)
        self.table.setRowCount(0)
        h = self.table.horizontalHeader()
        h.setSectionResizeMode(QHeaderView.ResizeToContents)
        h.setStretchLastSection(True)

    def _fill_table(self, rows, reference):
        rows = sorted(rows, key=lambda r: (r.label == "reference", r.dt))
        if reference is not None:
            rows = rows + [reference]
        self.table.setRowCount(len(rows))
        for i, r in enumerate(rows):
            ok = r.status.startswith("ok")
            which = r.label if r.label in ("auto", "reference") else ""
            cells = [f"{r.dt:.4g}", which, f"{r.steps:d}", f"{r.wall_seconds:.3g}"]
            for m in self.metrics:
                if r.label == "reference":
                    cells += ["—", "—"]
                elif not ok:
                    cells += ["failed", "failed"]
                elif m in r.errors:
                    cells += [f"{r.errors[m]:.3e}", f"{r.relative[m]:.2e}"]
                else:
                    cells += ["…", "…"]
            cells.append(r.status if not ok else (r.status if r.status != "ok" else "ok"))
            for j, c in enumerate(cells):
                item = QTableWidgetItem(c)
                item.setTextAlignment(Qt.AlignRight | Qt.AlignVCenter if 0 < j < len(cells) - 1 or j == 0
                                      else Qt.AlignLeft | Qt.AlignVCenter)
                if not ok:
                    item.setForeground(QColor(255, 128, 128))
                elif r.label == "auto":
                    item.setForeground(QColor(255, 215, 120))
                self.table.setItem(i, j, item)

    # ------------------------------------------------------------------ plot
    def _clear_plot(self):
        self.plot.clear()
        self.legend.clear()
        self.curves = {}

    def _fill_plot(self, st):
        self._clear_plot()
        labels, xs, ys = [], [], []
        for m in st.metrics:
            pts = sorted(((r.wall_seconds, r.relative.get(m, math.nan), r) for r in st.rows
                          if r.status.startswith("ok") and r.wall_seconds > 0
                          and math.isfinite(r.relative.get(m, math.nan)) and r.relative[m] > 0),
                         key=lambda p: p[0])
            if not pts:
                continue
            c = COLOURS[m]
            x, y = np.array([p[0] for p in pts]), np.array([p[1] for p in pts])
            self.curves[m] = self.plot.plot(x, y, pen=pg.mkPen(c, width=2), symbol=SYMBOLS[m], symbolSize=8,
                                            symbolBrush=c, symbolPen=c, name=m)
            for w, e, r in pts:
                labels.append((w, e, r, c))
                xs.append(w)
                ys.append(e)
        # the auto point: a ring around it on every curve, its dt written once beside it
        autos = [(w, e) for w, e, r, _ in labels if r.label == "auto"]
        if autos:
            self.plot.plot([w for w, _ in autos], [e for _, e in autos], pen=None, symbol="o", symbolSize=20,
                           symbolPen=pg.mkPen((255, 255, 255), width=2), symbolBrush=pg.mkBrush(0, 0, 0, 0))
            w, e = max(autos, key=lambda p: p[1])
            r_auto = next(r for _, _, r, _ in labels if r.label == "auto")
            t = pg.TextItem(f'dt = "auto" = {r_auto.dt:.3g} s', color=(255, 255, 255), anchor=(-0.08, 1.1))
            t.setPos(math.log10(w), math.log10(e))
            self.plot.addItem(t)
            self.auto_label = t
        # every point's dt, small, under it (log mode: items sit at log10 coordinates)
        seen = set()
        for w, e, r, c in labels:
            if r.label == "auto" or (r.dt, "x") in seen:
                continue
            seen.add((r.dt, "x"))
            t = pg.TextItem(f"{r.dt:.2g}", color=(200, 200, 200), anchor=(0.5, -0.3))
            t.setPos(math.log10(w), math.log10(e))
            self.plot.addItem(t)
        # a drum bed is chaotic: the reference's own frame-to-frame angle scatter is the
        # floor below which an angle "error" is noise, not dt error
        o = st.reference.outputs
        self.noise_floor = None
        if st.kind == "drum" and o.get("angle") and math.isfinite(o.get("angle_std", math.nan)) \
                and o["angle_std"] > 0:
            floor = o["angle_std"] / abs(o["angle"])
            self.noise_floor = floor
            pen = pg.mkPen(COLOURS["angle"], width=1, style=Qt.DashLine)
            self.plot.addItem(pg.InfiniteLine(pos=math.log10(floor), angle=0, pen=pen))
            self.legend.addItem(pg.PlotDataItem([], [], pen=pen), "angle noise (ref. sd)")
            ys.append(floor)
        if xs and ys:
            # a decade of headroom above the data for the legend and the auto label, and
            # room at the sides for the point labels
            lx, ly = np.log10(xs), np.log10(ys)
            self.plot.setXRange(lx.min() - 0.08, lx.max() + 0.08, padding=0)
            self.plot.setYRange(ly.min() - 0.25, ly.max() + 1.0, padding=0)
        self.plot.setTitle(f"relative error against wall time (reference dt = {st.reference.dt:.3g} s; "
                           f"point labels: dt [s])")

    def _notes(self, st):
        if st.kind == "collision":
            txt = ("Relative errors: velocity against |v_ref|, spin against max(|ω_ref|, |v_ref| / bounding "
                   "radius), energy against the reference's initial |E|.")
        else:
            o = st.reference.outputs
            txt = (f"Relative errors: angle against the reference angle ({o['angle']:.1f}°, frame-to-frame sd "
                   f"{o['angle_std']:.1f}°: a drum bed is chaotic, differences of that order are noise), profile "
                   f"L2 against the reference profile's L2, energy against the reference mean kinetic energy.")
        self.notes.setText(txt + " Wall time: the engine only, on a machine that may be shared.")
