"""The triangle-mesh walls in the form: the Baffles group and the Mesh walls group.

:class:`BafflesGroup` edits ``[drum.baffles]`` (core/scene.py ``Baffles``: baffles
generated on the drum wall, turning with it) in user units (mm, deg) and hands the form a
raw table in SI units, or None when the group is unchecked or the count is 0 (then no
table is written).  :class:`MeshGroup` holds the ``[[mesh]]`` walls loaded from STL files
(one :class:`MeshEditor` a file: its units, whether it turns with the drum, its friction)
and the drum's ``walls`` choice (the analytic cylinder, or the loaded pan), shown once a
mesh is loaded.  As for every field, :func:`pancoat.core.scene.load_scene` checks what
they write: a ``SceneError`` key such as ``drum.baffles.height`` or ``mesh[0].file`` is
marked at its widget through their ``fields()``, and a file the loader refuses (a file in
mm read as m lies outside the drum) shows the loader's message at its entry.  Keys of a
loaded table that the editors do not show (a mesh's ``offset``, ``orientation``,
``restitution``; the baffles' ``friction``, ``restitution``) are kept as written.
"""
from __future__ import annotations

import math
import os

import numpy as np
from PySide6.QtCore import Qt, Signal
from PySide6.QtWidgets import (QComboBox, QFileDialog, QFormLayout, QGroupBox, QLabel, QLineEdit, QPushButton,
                               QSpinBox, QVBoxLayout)

from pancoat.ui.form import AutoNumber, Number

#: the [drum.baffles] keys the group writes; any other key of a loaded table is kept
BAFFLE_KEYS = ("count", "height", "thickness", "length", "axial_offset", "phase_deg", "angle_deg", "profile")

#: an STL file's length unit -> [[mesh]] scale (file units -> m)
MESH_UNITS = {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "in": 0.0254}

#: the [[mesh]] keys an editor writes
MESH_KEYS = ("file", "scale", "moves_with", "friction")

WALLS = {"analytic": "analytic: the cylinder and its end walls", "mesh": "mesh: the loaded pan bounds the bed"}

ENTRY_ERROR_STYLE = "color: #ff8080;"


def _rows(group: QGroupBox) -> QFormLayout:
    f = QFormLayout(group)
    f.setLabelAlignment(Qt.AlignRight)
    f.setFieldGrowthPolicy(QFormLayout.AllNonFixedFieldsGrow)
    return f


class BafflesGroup(QGroupBox):
    """The form's Baffles group (checkable): ``[drum.baffles]``.

    Parameters
    ----------
    defaults : callable, optional
        () -> a raw table (SI) shown the first time the group is checked with nothing loaded.
    width : callable, optional
        () -> the drum's width [m], shown as the length of full-width baffles.
    """

    changed = Signal()

    def __init__(self, defaults=None, width=None):
        super().__init__("Baffles")
        self.defaults = defaults or (lambda: {})
        self.width = width or (lambda: 0.0)
        self.table: dict = {}
        self._shown = False           # holds a table (loaded, or the defaults once checked)
        self.setCheckable(True)
        self.setChecked(False)
        self._fields: dict = {}
        f = self.rows = _rows(self)
        self.count = self._row("count", "count", QSpinBox(), "baffles evenly round the wall (0: none)")
        self.count.setRange(0, 360)
        self.height = self._row("height", "height", Number("mm", 2, 0, 1e5, 1),
                                "radially inward from the wall")
        self.thickness = self._row("thickness", "thickness", Number("mm", 2, 0, 1e5, 0.5),
                                   "a plate's thickness, or a triangle's base on the wall")
        self.length = self._row("length", "length", AutoNumber("mm", 2, 0, 1e5, "full width"),
                                "along the axis (full width: the drum's width)")
        self.axial_offset = self._row("axial_offset", "axial offset", Number("mm", 2, -1e5, 1e5, 1),
                                      "centre of the baffles along the axis (0 = mid-width)")
        self.phase = self._row("phase_deg", "phase", Number("deg", 1, -360, 360, 5),
                               "angular position of the first baffle, from +x towards +z")
        self.angle = self._row("angle_deg", "angle to the axis", Number("deg", 1, -90, 90, 5),
                               "0: straight along the axis; otherwise each is turned about its radial "
                               "line (plough baffles)")
        self.profile = self._row("profile", "profile", QComboBox(), "cross-section: a plate, or a triangle "
                                 "whose base lies on the wall")
        self.profile.addItems(["plate", "triangle"])
        self.info = QLabel("")
        self.info.setWordWrap(True)
        f.addRow(self.info)
        for w in (self.count, self.height, self.thickness, self.axial_offset, self.phase, self.angle):
            w.valueChanged.connect(lambda _v: self.changed.emit())
        self.length.changed.connect(self.changed.emit)
        self.profile.currentIndexChanged.connect(lambda _i: self.changed.emit())
        self.toggled.connect(self._toggled)
        self.load(None)

    def _row(self, key, label, widget, tip):
        self._fields[key] = widget
        widget.setToolTip(tip)
        widget.setProperty("tip", tip)
        self.rows.addRow(label, widget)
        return widget

    def _toggled(self, on: bool) -> None:
        if on and not self._shown:
            self._show(self.defaults())
        self.changed.emit()

    def _show(self, t: dict) -> None:
        self._shown = True
        self.table = dict(t)
        self.count.setValue(int(t.get("count", 4)))
        self.height.set_si(t.get("height", 0.01))
        self.thickness.set_si(t.get("thickness", 0.003))
        self.length.number.set_si(t.get("length") or self.width())    # full width: the width, shown
        self.length.set_value("auto" if t.get("length") is None else t["length"])
        self.axial_offset.set_si(t.get("axial_offset", 0.0))
        self.phase.setValue(float(t.get("phase_deg", 0.0)))
        self.angle.setValue(float(t.get("angle_deg", 0.0)))
        self.profile.setCurrentText(t.get("profile", "plate"))

    def load(self, t: dict | None) -> None:
        """Show a raw [drum.baffles] table (SI units), or None: unchecked."""
        self.blockSignals(True)
        self.setChecked(t is not None)
        self.blockSignals(False)
        if t is not None:
            self._show(t)
        else:
            self._shown = False
            self.table = {}

    def raw(self) -> dict | None:
        """The table in SI units (on top of its loaded keys not shown), or None."""
        if not self.isChecked() or self.count.value() == 0:
            return None
        t = {k: v for k, v in self.table.items() if k not in BAFFLE_KEYS}
        t.update(count=self.count.value(), height=self.height.si(), thickness=self.thickness.si())
        length = self.length.value()
        if length != "auto":
            t["length"] = length
        t.update(axial_offset=self.axial_offset.si(), phase_deg=self.phase.value(),
                 angle_deg=self.angle.value(), profile=self.profile.currentText())
        return t

    def fields(self) -> dict:
        """Scene key path -> widget: ``drum.baffles.key``, and ``drum.baffles`` for the group."""
        out = {"drum.baffles": self}
        out.update((f"drum.baffles.{k}", w) for k, w in self._fields.items())
        return out

    def update_info(self, scene) -> None:
        drum = None if scene is None else scene.drum
        b = None if drum is None else drum.baffles
        if scene is None:
            return
        if b is None:
            self.info.setText("no baffles")
            return
        from pancoat.core import mesh
        tri = mesh.scene_meshes(scene)[-1].triangles      # each [[mesh]], then the baffles
        gap = 2.0 * math.pi * (drum.radius - b.height) / b.count - b.thickness
        length = drum.width if b.length is None else b.length
        self.info.setText(f"{b.count} {b.profile} baffles, {b.height * 1e3:.3g} mm high, {length * 1e3:.4g} mm "
                          f"long; {gap * 1e3:.3g} mm apart at their tips"
                          + f"; {len(tri.faces)} triangles")


class MeshEditor(QGroupBox):
    """One ``[[mesh]]`` table.  ``fields`` maps its keys (``"file"``) to their widgets;
    ``error`` shows the loader's message about this entry."""

    changed = Signal()
    removeRequested = Signal(object)

    def __init__(self, table: dict):
        super().__init__("mesh")
        self.table = dict(table)
        self.fields: dict = {}
        f = self.rows = _rows(self)
        self.remove_btn = QPushButton("Remove mesh")
        self.remove_btn.clicked.connect(lambda: self.removeRequested.emit(self))
        f.addRow(self.remove_btn)
        self.file = self._row("file", "file", QLineEdit(), "the STL file (its absolute path is written)")
        self.file.setReadOnly(True)
        self.units = self._row("scale", "file units", QComboBox(),
                               "the length unit of the file's coordinates (scale to metres)")
        for name, scale in MESH_UNITS.items():
            self.units.addItem(name, scale)
        self.moves_with = self._row("moves_with", "moves with", QComboBox(),
                                    "drum: turns with it (the file is in the drum's frame at angle 0, axis "
                                    "along y, origin at the drum centre); lab: stays fixed")
        self.moves_with.addItems(["drum", "lab"])
        self.friction = self._row("friction", "friction", AutoNumber("", 3, 0, 10, "the material's wall friction"),
                                  "this wall's Coulomb coefficient")
        self.error = QLabel("")
        self.error.setWordWrap(True)
        self.error.setObjectName("meshError")
        self.error.setStyleSheet(ENTRY_ERROR_STYLE)
        self.error.setVisible(False)
        f.addRow(self.error)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        f.addRow(self.info)
        self.load(table)
        self.units.currentIndexChanged.connect(lambda _i: self.changed.emit())
        self.moves_with.currentIndexChanged.connect(lambda _i: self.changed.emit())
        self.friction.changed.connect(self.changed.emit)

    def _row(self, key, label, widget, tip):
        self.fields[key] = widget
        widget.setToolTip(tip)
        widget.setProperty("tip", tip)
        self.rows.addRow(label, widget)
        return widget

    def load(self, t: dict) -> None:
        """Show a raw [[mesh]] table (SI units; the file's path as the loader takes it)."""
        self.file.setText(str(t.get("file", "")))
        self.file.setCursorPosition(0)
        scale = float(t.get("scale", 1.0))
        k = next((i for i in range(self.units.count()) if math.isclose(self.units.itemData(i), scale)), -1)
        if k < 0:                                   # a scale that is no unit of the list: kept as written
            self.units.addItem(f"× {scale:g}", scale)
            k = self.units.count() - 1
        self.units.setCurrentIndex(k)
        self.moves_with.setCurrentText(t.get("moves_with", "drum"))
        self.friction.set_value("auto" if t.get("friction") is None else t["friction"])

    @property
    def path(self) -> str:
        return self.file.text()

    def raw(self) -> dict:
        t = {k: v for k, v in self.table.items() if k not in MESH_KEYS}
        t.update(file=self.file.text(), scale=float(self.units.currentData()),
                 moves_with=self.moves_with.currentText())
        fr = self.friction.value()
        if fr != "auto":
            t["friction"] = fr
        return t

    def show_error(self, message: str | None) -> None:
        self.error.setText("" if message is None else "⚠ " + message)
        self.error.setVisible(message is not None)


class MeshGroup(QGroupBox):
    """The form's Mesh walls group: "Load mesh…", one MeshEditor a ``[[mesh]]``, and the
    drum's walls choice (shown once a mesh is loaded).

    Signals
    -------
    changed()          a value was edited
    fieldsChanged()    a mesh was added or removed: :meth:`fields` changed
    """

    changed = Signal()
    fieldsChanged = Signal()

    def __init__(self):
        super().__init__("Mesh walls")
        self.meshes: list[MeshEditor] = []
        self.has_drum = True
        lay = QVBoxLayout(self)
        self.note = QLabel("Triangle-mesh walls from STL files: a pan from CAD, or fixed walls in the lab.")
        self.note.setWordWrap(True)
        lay.addWidget(self.note)
        self.list = QVBoxLayout()
        lay.addLayout(self.list)
        self.load_btn = QPushButton("Load mesh…")
        self.load_btn.setToolTip("add a [[mesh]] wall from an STL file (ASCII or binary)")
        self.load_btn.clicked.connect(self.load_dialog)
        lay.addWidget(self.load_btn)
        walls = QGroupBox()
        walls.setFlat(True)
        wf = _rows(walls)
        wf.setContentsMargins(0, 0, 0, 0)
        self.walls = QComboBox()
        for key, text in WALLS.items():
            self.walls.addItem(text, key)
        tip = ("what bounds the bed: the analytic cylinder and its two end walls, or only the [[mesh]] walls "
               "that move with the drum (a pan from CAD; the drum's diameter and width still size the fill)")
        self.walls.setToolTip(tip)
        self.walls.setProperty("tip", tip)
        self.walls.currentIndexChanged.connect(lambda _i: self.changed.emit())
        wf.addRow("drum walls", self.walls)
        self.walls_row = walls
        lay.addWidget(walls)
        self.info = QLabel("")
        self.info.setWordWrap(True)
        lay.addWidget(self.info)
        self._renumber()

    # ---- entries
    def load_dialog(self) -> None:
        path, _ = QFileDialog.getOpenFileName(self, "Load a mesh wall", "", "STL files (*.stl *.STL);;All files (*)")
        if path:
            self.load_mesh(path)

    def load_mesh(self, path, units: str = "m", moves_with: str = "drum") -> MeshEditor:
        """Add the STL file at ``path`` as a [[mesh]] (what "Load mesh…" calls with the
        chosen file): its absolute path, in ``units`` (a MESH_UNITS key)."""
        return self.add_mesh({"file": os.path.abspath(str(path)), "scale": MESH_UNITS[units],
                              "moves_with": moves_with})

    def add_mesh(self, table: dict) -> MeshEditor:
        ed = self._editor(table)
        self._renumber()
        return ed

    def _editor(self, table):
        ed = MeshEditor(table)
        ed.changed.connect(self.changed.emit)
        ed.removeRequested.connect(self.remove_mesh)
        self.meshes.append(ed)
        self.list.addWidget(ed)
        return ed

    def remove_mesh(self, ed) -> None:
        if isinstance(ed, int):
            ed = self.meshes[ed]
        self.meshes.remove(ed)
        self.list.removeWidget(ed)
        ed.deleteLater()
        self._renumber()

    def _renumber(self):
        for i, ed in enumerate(self.meshes):
            ed.setTitle(f"{os.path.basename(ed.path) or 'mesh'}  (mesh[{i}])")
        self.walls_row.setVisible(bool(self.meshes) and self.has_drum)
        self.fieldsChanged.emit()
        self.changed.emit()

    def load(self, tables, walls: str = "analytic", has_drum: bool = True) -> None:
        """Show a scene's raw [[mesh]] tables and its drum.walls (no choice without a [drum])."""
        self.has_drum = bool(has_drum)
        for ed in list(self.meshes):
            self.meshes.remove(ed)
            self.list.removeWidget(ed)
            ed.deleteLater()
        for t in tables or []:
            self._editor(t)
        k = self.walls.findData(walls)
        self.walls.setCurrentIndex(k if k >= 0 else 0)
        self._renumber()

    # ---- to the form
    def raw(self) -> list:
        """The [[mesh]] tables (SI units); [] without meshes."""
        return [ed.raw() for ed in self.meshes]

    def walls_value(self) -> str | None:
        """drum.walls: "analytic" or "mesh" while a mesh is loaded; None (not written) without."""
        return self.walls.currentData() if self.meshes and self.has_drum else None

    def fields(self) -> dict:
        """Scene key path -> widget: ``mesh[i].key``, ``mesh[i]`` for the entry, ``mesh`` for
        the group, ``drum.walls`` for the walls choice."""
        out = {"mesh": self, "drum.walls": self.walls}
        for i, ed in enumerate(self.meshes):
            out[f"mesh[{i}]"] = ed
            out.update((f"mesh[{i}].{k}", w) for k, w in ed.fields.items())
        return out

    def show_error(self, e) -> None:
        """The loader's message at the entry its key names (``mesh[i]...``); None clears."""
        key = getattr(e, "key", "") or ""
        for i, ed in enumerate(self.meshes):
            mine = key == f"mesh[{i}]" or key.startswith(f"mesh[{i}].")
            ed.show_error(e.message if e is not None and mine else None)

    def update_info(self, scene) -> None:
        """Each mesh's size as loaded (triangles, how far it reaches), in the scene frame."""
        if scene is None:
            return
        self.info.setText("" if self.meshes else "no mesh walls")
        for ed, m in zip(self.meshes, scene.meshes):
            v = m.triangles.vertices
            r = float(np.max(np.hypot(v[:, 0], v[:, 2])))
            lo, hi = v.min(axis=0), v.max(axis=0)
            size = " x ".join(f"{d * 1e3:.4g}" for d in hi - lo)
            ed.info.setText(f"{len(m.triangles.faces)} triangles, {size} mm; reaches {r * 1e3:.4g} mm from the "
                            f"axis, y {lo[1] * 1e3:.4g} to {hi[1] * 1e3:.4g} mm"
                            + ("; turns with the drum" if m.moves_with == "drum" else "; fixed in the lab"))
