"""The summary of a sweep: each case's outputs, the table (CSV and HDF5) and the plots.

A row is a flat dict: ``case``, the axis keys, ``status``, ``exit_code``, ``error``,
then outputs.  Every case records the basic outputs of its run (:data:`BASIC`); a drum
case that finished also records the scalar outputs of
:func:`pancoat.core.analysis.analyze` (angle of repose, Froude number, steady state,
fill, contact shares, mean surface speed) and of :func:`pancoat.core.mixing.analyze_mixing`
(:data:`MIXING_SCALARS`).  Units are in
:data:`UNITS`; the CSV header writes them in brackets (``angle_mean [deg]``), the HDF5
table as a ``unit`` attribute, the plots on their axes.
"""
from __future__ import annotations

import csv
import math
import os
import re
from pathlib import Path

#: the outputs every case records, whatever its scene
BASIC = ("particles", "frames", "steps", "final_time", "wall_time", "final_kinetic_energy")
#: units of the known output columns ("" = dimensionless or a count)
UNITS = {
    "final_time": "s", "wall_time": "s", "final_kinetic_energy": "J",
    "angle_mean": "deg", "angle_std": "deg", "steady_time": "s", "surface_speed_mean": "m/s",
    "coating.cov_sqrt_t": "s^1/2", "coating.weight_gain_final": "%", "coating.film_thickness_final_um": "um",
    "mixing.t90_axial": "s", "mixing.t90_side": "s", "mixing.axial_dispersion": "m^2/s",
    "mixing.axial_dispersion_err": "m^2/s",
    **{f"impacts.{k}.{q}": u for k in ("particle-particle", "walls") for q, u in
       (("median", "J"), ("p90", "J"), ("rate", "1/s"))},
}
#: columns of a row that are not outputs
FIXED = ("case", "status", "exit_code", "error")
#: numeric outputs not worth a plot
NOT_PLOTTED = ("exit_code", "particles", "frames", "steps", "final_time")
#: the scalar outputs of RunAnalysis (the analysis contract) that the table records;
#: the per-frame series and profiles stay in the analysis, not the table
ANALYSIS_SCALARS = ("steady", "steady_time", "angle_mean", "angle_std", "froude", "regime",
                    "fill_fraction_asked", "fill_fraction_reached")
#: the scalar outputs of CoatingAnalysis (core/coating_analysis.py) a case with [[spray]]
#: records, as coating.<name>
COATING_SCALARS = ("cov_final", "cov_sqrt_t", "b", "b_err", "weight_gain_final", "film_thickness_final_um",
                   "intra_cov_mean", "band_cap_ratio", "spray_loss")
#: the scalar outputs of MixingAnalysis (core/mixing.py, its ``scalars``) a drum case
#: records, as mixing.<name>: the time to 90 % mixed of the axial and side colourings
#: and the axial dispersion coefficient
MIXING_SCALARS = ("t90_axial", "t90_side", "axial_dispersion", "axial_dispersion_err")


# --------------------------------------------------------------------- one case
def case_outputs(path, analyse: bool = True) -> tuple[dict, str]:
    """The outputs of one case's HDF5 file, and a note ("" when all went well).

    Parameters
    ----------
    path : path
        The case's run file.
    analyse : bool
        Run the drum analysis (only for a finished run of a scene with a [drum]).
    """
    import h5py
    import numpy as np
    from pancoat.core.scene import load_scene

    out: dict = {}
    with h5py.File(path, "r") as f:
        scene = load_scene(f.attrs["scene"])
        frames = int(f["frames/time"].shape[0])
        out["particles"] = int(f["frames/position"].shape[1])
        out["frames"] = frames
        out["steps"] = int(f.attrs["steps"])
        out["final_time"] = float(f["frames/time"][-1]) if frames else 0.0
        out["wall_time"] = float(f.attrs["wall_seconds"])
        out["final_kinetic_energy"] = float(f["energy/kinetic"][-1]) if frames else math.nan
    note = ""
    if analyse and scene.drum is not None and out["particles"] > 0:
        try:
            from pancoat.core.analysis import analyze
            drum = analyze(str(path))
            d = drum.to_dict()
        except Exception as e:      # the run is kept; the table says why it has no analysis
            return out, f"analysis failed: {type(e).__name__}: {e}"
        for key in ANALYSIS_SCALARS:
            if _is_scalar(d.get(key)):
                out[key] = d.get(key)
        for pair, share in (d.get("contact_fractions") or {}).items():
            out[f"contact_fraction.{pair}"] = share
        speed = d.get("speed_mean")        # the drum module's mean over its averaging window
        out["surface_speed_mean"] = (speed if _is_number(speed) else
                                     _steady_mean(d.get("time"), d.get("mean_speed"), d.get("steady_time"),
                                                  d.get("rotation_start") or 0.0))
        out["warnings"] = "; ".join(str(w) for w in d.get("warnings") or ())
        try:
            from pancoat.core.analysis import json_clean
            from pancoat.core.mixing import analyze_mixing
            mix = json_clean(analyze_mixing(str(path), drum=drum).scalars)
        except Exception as e:      # the drum's outputs are kept; the note says why there is no mixing
            note = f"mixing analysis failed: {type(e).__name__}: {e}"
        else:
            for key in MIXING_SCALARS:
                out[f"mixing.{key}"] = mix.get(key)
        try:
            from pancoat.core.impacts import analyze_impacts
            imp = analyze_impacts(str(path), window=drum.window if drum.steady else None)
        except Exception as e:      # older files have no impact counts
            note = (note + "; " if note else "") + f"no impact spectrum: {e}"
        else:
            for k in imp.kinds:     # impacts.<kind>.median, .p90, .rate: kinds are "walls", "mesh: LABEL"
                for key, value in (("median", k.median_energy), ("p90", k.p90_energy),
                                   ("rate", k.rate_per_particle)):
                    out[f"impacts.{k.kind}.{key}"] = value if math.isfinite(value) else None
    if analyse and scene.sprays and out["particles"] > 0:
        try:
            from pancoat.core.coating_analysis import analyze_coating
            c = analyze_coating(str(path)).to_dict()
        except Exception as e:      # the run is kept; the table says why it has no coating analysis
            return out, f"coating analysis failed: {type(e).__name__}: {e}"
        for key in COATING_SCALARS:
            if _is_scalar(c.get(key)):
                out[f"coating.{key}"] = c.get(key)
        for zone in ("rays", "zone"):
            ratio = (c.get("passes") or {}).get(zone, {}).get("ratio_measured_to_renewal")
            if _is_scalar(ratio):
                out[f"coating.renewal_ratio_{zone}"] = ratio
    return out, note


def _is_scalar(v) -> bool:
    return v is None or isinstance(v, (bool, int, float, str))


def _steady_mean(time, speed, steady_time, rotation_start=0.0) -> float:
    """Mean surface speed [m/s] over the steady window; nan if never steady.

    ``steady_time`` counts from the start of rotation, ``time`` is the file's time.
    """
    import numpy as np
    if time is None or speed is None or steady_time is None:
        return math.nan
    t, v = np.asarray(time, float), np.asarray(speed, float)
    if not math.isfinite(float(steady_time)) or t.shape != v.shape:
        return math.nan
    sel = (t - rotation_start >= float(steady_time)) & np.isfinite(v)
    return float(np.mean(v[sel])) if np.any(sel) else math.nan


# ------------------------------------------------------------------------ table
def header(column: str) -> str:
    unit = UNITS.get(column, "")
    return f"{column} [{unit}]" if unit else column


def _column_of(head: str) -> str:
    return re.sub(r" \[[^\]]*\]$", "", head)


def columns(sweep, rows: dict) -> list[str]:
    """Column order: case, the axes, status, exit_code, error, basic, then the rest as first seen."""
    cols = ["case", *sweep.axes, "status", "exit_code", "error", *BASIC]
    for case in sweep.cases:
        for k in rows.get(case.name, {}):
            if k not in cols:
                cols.append(k)
    return cols


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "nan" if math.isnan(v) else repr(v)
    if isinstance(v, list):
        return "[" + ", ".join(_cell(x) for x in v) + "]"
    return str(v)


def parse_cell(text: str):
    """A CSV cell back to a value: "" -> None, true/false, numbers, else the text."""
    if text == "":
        return None
    if text in ("true", "false"):
        return text == "true"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def write_csv(path, sweep, rows: dict) -> None:
    """Rewrite the table (atomically: a crash never leaves half a file)."""
    path = Path(path)
    cols = columns(sweep, rows)
    tmp = path.with_suffix(".csv.part")
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow([header(c) for c in cols])
        for case in sweep.cases:
            if case.name in rows:
                r = rows[case.name]
                w.writerow([_cell(r.get(c)) for c in cols])
    os.replace(tmp, path)


def read_rows(path) -> dict:
    """The rows of an existing table by case name ({} when there is none)."""
    path = Path(path)
    if not path.exists():
        return {}
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        try:
            head = [_column_of(h) for h in next(reader)]
        except StopIteration:
            return {}
        out = {}
        for line in reader:
            if len(line) != len(head):
                continue
            row = {h: parse_cell(c) for h, c in zip(head, line)}
            if isinstance(row.get("case"), str):
                out[row["case"]] = row
    return out


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def write_h5(path, sweep, rows: dict) -> Path:
    """The table as HDF5: ``/case``, ``/parameters/<axis>``, ``/outputs/<column>``.

    Numeric columns are float64 (nan where a case has no value), the others strings;
    each dataset has a ``unit`` attribute.  Root attributes: ``sweep`` (the sweep file's
    text), ``mode``, ``status`` per row in ``/status``.
    """
    import h5py
    import numpy as np
    from pancoat import __version__

    path = Path(path)
    listed = [c for c in sweep.cases if c.name in rows]
    cols = columns(sweep, rows)
    tmp = path.with_suffix(".h5.part")
    str_dt = h5py.string_dtype()
    with h5py.File(tmp, "w") as f:
        f.attrs["pancoat_version"] = __version__
        f.attrs["sweep"] = sweep.text
        f.attrs["mode"] = sweep.mode
        f.create_dataset("case", data=np.array([c.name for c in listed], dtype=object), dtype=str_dt)
        params, outputs = f.create_group("parameters"), f.create_group("outputs")
        for col in cols[1:]:
            values = [rows[c.name].get(col) for c in listed]
            group = params if col in sweep.axes else (f if col in ("status", "error") else outputs)
            name = col
            if all(v is None or _is_number(v) for v in values):
                data = np.array([math.nan if v is None else float(v) for v in values], float)
                ds = group.create_dataset(name, data=data)
            elif all(v is None or isinstance(v, bool) for v in values) and any(isinstance(v, bool) for v in values):
                ds = group.create_dataset(name, data=np.array([-1 if v is None else int(v) for v in values], "i1"))
                ds.attrs["meaning"] = "1 true, 0 false, -1 no value"
            else:
                ds = group.create_dataset(name, data=np.array([_cell(v) for v in values], dtype=object),
                                          dtype=str_dt)
            ds.attrs["unit"] = UNITS.get(col, "")
    os.replace(tmp, path)
    return path


# ------------------------------------------------------------------------ plots
def _axis_label(key: str) -> str:
    """The scene key with the schema's description of it (which holds its unit)."""
    from pancoat.core.scene import SCHEMA
    table, doc = SCHEMA, ""
    for part in key.split("."):
        part = re.sub(r"\[\d+\]$", "", part)
        row = next((r for r in table.rows if r.key == part), None)
        if row is None:
            return key
        doc = row.doc
        table = getattr(row.kind, "table", None) or table
    return f"{key} ({doc})" if doc else key


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9.=+,\-]", "_", text)


def plot_outputs(out_dir, sweep, rows: dict) -> list[str]:
    """One PNG per numeric output and axis; returns the paths written.

    In a product sweep with several axes, each line holds the other axes fixed
    (labelled in the legend).  Cases without a value (failed) leave gaps and are
    counted in the title.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    listed = [c for c in sweep.cases if c.name in rows]
    if not listed:
        return []
    cols = columns(sweep, rows)
    numeric = [c for c in cols if c not in FIXED and c not in sweep.axes and c not in NOT_PLOTTED
               and all(rows[k.name].get(c) is None or _is_number(rows[k.name].get(c)) for k in listed)
               and any(_is_number(rows[k.name].get(c)) and math.isfinite(rows[k.name][c]) for k in listed)]
    axes = [a for a in sweep.axes if all(not isinstance(c.params[a], list) for c in listed)]
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for axis in axes:
        others = [a for a in sweep.axes if a != axis] if sweep.mode == "product" else []
        groups: dict = {}
        for c in listed:
            groups.setdefault(tuple(c.params[o] for o in others), []).append(c)
        categorical = not all(_is_number(c.params[axis]) for c in listed)
        order = list(dict.fromkeys(str(c.params[axis]) for c in listed))
        for col in numeric:
            fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
            missing = 0
            for key, members in list(groups.items())[:10]:
                pts = []
                for c in members:
                    v = rows[c.name].get(col)
                    y = float(v) if _is_number(v) and math.isfinite(v) else math.nan
                    missing += math.isnan(y)
                    x = order.index(str(c.params[axis])) if categorical else float(c.params[axis])
                    pts.append((x, y))
                pts.sort()
                label = ", ".join(f"{o}={c}" for o, c in zip(others, key)) or None
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=label)
            if categorical:
                ax.set_xticks(range(len(order)), order)
            unit = UNITS.get(col, "")
            ax.set_xlabel(_axis_label(axis))
            ax.set_ylabel(f"{col} [{unit}]" if unit else col)
            title = f"{col} against {axis}"
            if missing:
                title += f" ({missing} case{'s' if missing > 1 else ''} without a value)"
            ax.set_title(title, fontsize=10)
            if others:
                ax.legend(fontsize=8)
            ax.grid(alpha=0.3)
            fig.tight_layout()
            p = out_dir / f"{_safe(col)}_vs_{_safe(axis)}.png"
            fig.savefig(p)
            plt.close(fig)
            written.append(str(p))
    for stale in out_dir.glob("*.png"):      # plots of outputs no case has any more
        if str(stale) not in written:
            stale.unlink()
    return written
