"""`pancoat export`: the XDMF over a run's HDF5 file read back by VTK's XDMF reader, the
.vtp surfaces against the poses, the glyph file through VTK's glyph filter (what
ParaView's Glyph With Custom Source runs), and the one-line refusals.

The VTK tests need the gui extra (`make test` installs it, so CI runs them); without
VTK they skip, saying so."""
import hashlib
import importlib.util
import os
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import h5py
import numpy as np
import pytest

from factories import TABLET_8MM, scene_toml
from pancoat import __version__
from pancoat.cli import main
from pancoat.core.runner import run_to_file
from pancoat.core.scene import load_scene
from pancoat.core.shapes import SphereGeometry, TabletGeometry, revolved_surface
from pancoat.core.simulation import Simulation
from pancoat.export import select_frames

needs_vtk = pytest.mark.skipif(importlib.util.find_spec("vtkmodules") is None,
                               reason="VTK is not installed (the gui extra): pip install -e '.[gui]'")

N = 12
#: a turning drum, no settling: 6 frames (t = 0 to 25 ms), every field written
SCENE = scene_toml(run={"duration": 0.025, "output_interval": 0.005},
                   particles=TABLET_8MM | {"count": N},
                   drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 30, "settle_time": 0.0})


def _run(path, text):
    res = run_to_file(Simulation(load_scene(text)), str(path), __version__)
    assert res.frames > 0
    return path


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("export") / "run.h5", SCENE)


def export(*args, capsys=None):
    """``pancoat export ARGS`` in this interpreter: (exit code, stderr)."""
    rc = main(["export", *map(str, args)])
    err = capsys.readouterr().err if capsys is not None else ""
    return rc, err


def digest(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def rotate(q, v):
    """v turned by the unit quaternions q (w, x, y, z): v + 2w (u x v) + 2 u x (u x v)."""
    w, u = q[:, :1], q[:, 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def read_xdmf(path):
    """Every time step of an XDMF file through VTK's XDMF 2 reader: the times and, per
    step, (points, {point array: values}, {field array: values})."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    r = vtkXdmfReader()
    r.SetFileName(str(path))
    r.UpdateInformation()
    times = r.GetOutputInformation(0).Get(vtkStreamingDemandDrivenPipeline.TIME_STEPS())
    steps = []
    for t in times:
        r.UpdateTimeStep(t)
        o = r.GetOutputDataObject(0)
        point, field = ({d.GetArray(j).GetName(): vtk_to_numpy(d.GetArray(j)).copy()
                         for j in range(d.GetNumberOfArrays())} for d in (o.GetPointData(), o.GetFieldData()))
        steps.append((vtk_to_numpy(o.GetPoints().GetData()).copy(), point, field, o.GetNumberOfCells()))
    return np.array(times), steps


# --------------------------------------------------------------------------- XDMF
@needs_vtk
def test_xdmf_is_read_back_by_vtk_as_the_runs_time_series(run_file, tmp_path, capsys):
    before = digest(run_file)
    rc, err = export(run_file, "--xdmf", capsys=capsys)
    assert rc == 0, err
    xdmf = run_file.with_suffix(".xdmf")
    assert xdmf.exists() and run_file.with_suffix(".glyph.vtk").exists()
    assert digest(run_file) == before                      # the run's own file is only read
    times, steps = read_xdmf(xdmf)
    with h5py.File(run_file, "r") as f:
        fr = {k: f["frames"][k][()] for k in f["frames"]}
        mass = f["particles/mass"][()]
    assert len(times) == len(fr["time"]) == 6
    assert times == pytest.approx(fr["time"], abs=0, rel=1e-15)
    assert np.ptp(fr["drum_angle"]) > 0                     # the drum turned: the angle says which frame
    for i, (points, arrays, field, cells) in enumerate(steps):
        assert points.shape == (N, 3) and cells == N       # one vertex cell a particle
        assert set(arrays) == {"orientation", "body_z", "velocity", "angular_velocity", "mass", "id"}
        assert arrays["orientation"].shape == (N, 4)        # the quaternion, w x y z
        np.testing.assert_array_equal(points, fr["position"][i])
        for k in ("orientation", "velocity", "angular_velocity"):
            np.testing.assert_array_equal(arrays[k], fr[k][i])
        np.testing.assert_array_equal(arrays["mass"], mass)
        np.testing.assert_array_equal(arrays["id"], np.arange(N))
        # the body z axis: the quaternion turning (0, 0, 1), computed here independently
        ez = rotate(fr["orientation"][i], np.tile([0.0, 0.0, 1.0], (N, 1)))
        np.testing.assert_allclose(arrays["body_z"], ez, rtol=0, atol=1e-12)
        assert field["drum_angle"] == pytest.approx([fr["drum_angle"][i]], rel=1e-15)
    # the orientations are not all the same (else the axis check would be weak)
    assert np.ptp(steps[0][1]["body_z"], axis=0).max() > 0.5


def test_xdmf_points_into_the_run_and_copies_no_frame_data(run_file, tmp_path, capsys):
    """Written without VTK: every heavy data item is a dataset of the run file, named by
    a path relative to the XDMF file; time steps carry their times; --frames and --every
    pick the grids; -o names the file elsewhere."""
    out = tmp_path / "elsewhere" / "view.xdmf"
    rc, err = export(run_file, "-o", out, "--frames", "1:", "--every", "2", capsys=capsys)
    assert rc == 0, err
    assert (tmp_path / "elsewhere" / "view.glyph.vtk").exists()
    root = ET.parse(out).getroot()
    hdf = [d.text for d in root.iter("DataItem") if d.get("Format") == "HDF"]
    rel = os.path.relpath(run_file, out.parent)
    assert sorted(hdf) == sorted(f"{rel}:{p}" for p in ("/frames/position", "/frames/orientation", "/frames/velocity",
                                                         "/frames/angular_velocity", "/frames/drum_angle",
                                                         "/particles/mass"))
    grids = root.find("Domain").find("Grid").findall("Grid")
    with h5py.File(run_file, "r") as f:
        t = f["frames/time"][()]
    assert [float(g.find("Time").get("Value")) for g in grids] == [t[1], t[3], t[5]]
    assert os.path.getsize(out) < 20_000                     # a few kB of XML, no numbers of the frames


@needs_vtk
def test_fields_left_out_are_absent_and_other_per_particle_datasets_are_exported(tmp_path, capsys):
    """A scene writing position and velocity only exports just those; a per-particle
    dataset a later writer adds under /frames, (F, N) or (F, N, k), comes out as a point
    array of k components under its name; other shapes are left out."""
    text = SCENE + '[output]\nfields = ["position", "velocity"]\n'
    run = _run(tmp_path / "lean.h5", text)
    rc, err = export(run, "--xdmf", capsys=capsys)
    assert rc == 0, err
    _, steps = read_xdmf(run.with_suffix(".xdmf"))
    assert set(steps[0][1]) == {"velocity", "mass", "id"}
    # --vtp cannot turn a tablet without its orientation: one line, exit 2
    rc, err = export(run, "--vtp", tmp_path / "v", capsys=capsys)
    assert rc == 2 and err.count("\n") == 1 and "orientation" in err
    coated = tmp_path / "coated.h5"
    shutil.copy(_run(tmp_path / "full.h5", SCENE), coated)
    rng = np.random.default_rng(1)
    with h5py.File(coated, "a") as f:
        nf = f["frames/time"].shape[0]
        f["frames"].create_dataset("coating_mass", data=rng.random((nf, N)), chunks=(1, N), compression="gzip")
        f["frames"].create_dataset("film", data=rng.random((nf, N, 2)).astype(np.float32))
        f["frames"].create_dataset("counts_per_frame", data=np.arange(nf))      # not per particle
        film = f["frames/film"][()]
        coating = f["frames/coating_mass"][()]
    rc, err = export(coated, "--xdmf", capsys=capsys)
    assert rc == 0, err
    _, steps = read_xdmf(coated.with_suffix(".xdmf"))
    assert {"coating_mass", "film"} <= set(steps[2][1]) and "counts_per_frame" not in steps[2][1]
    np.testing.assert_array_equal(steps[2][1]["coating_mass"], coating[2])
    np.testing.assert_array_equal(steps[2][1]["film"], film[2])          # (N, 2): two components


# ---------------------------------------------------------------------------- VTP
def _read_vtp(path):
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkIOXML import vtkXMLPolyDataReader
    r = vtkXMLPolyDataReader()
    r.SetFileName(str(path))
    r.Update()
    o = r.GetOutput()
    pd = o.GetPointData()
    arrays = {pd.GetArray(j).GetName(): vtk_to_numpy(pd.GetArray(j)) for j in range(pd.GetNumberOfArrays())}
    return vtk_to_numpy(o.GetPoints().GetData()).astype(float), arrays, o.GetNumberOfPolys()


@needs_vtk
def test_vtp_series_holds_each_tablets_surface_at_its_pose(run_file, tmp_path, capsys):
    out = tmp_path / "vtp"
    rc, err = export(run_file, "--vtp", out, "--every", "2", capsys=capsys)
    assert rc == 0, err
    with h5py.File(run_file, "r") as f:
        fr = {k: f["frames"][k][()] for k in f["frames"]}
    coll = ET.parse(out / "run.pvd").getroot().find("Collection").findall("DataSet")
    assert [d.get("file") for d in coll] == ["run_00000.vtp", "run_00002.vtp", "run_00004.vtp"]
    assert [float(d.get("timestep")) for d in coll] == list(fr["time"][[0, 2, 4]])
    body, body_n, tris = revolved_surface(TabletGeometry(**{k: TABLET_8MM[k] for k in TabletGeometry.scene_keys})
                                          .outline(6))
    m = len(body)
    points, arrays, polys = _read_vtp(out / "run_00004.vtp")
    assert points.shape == (N * m, 3) and polys == N * len(tris)
    q, x = fr["orientation"][4], fr["position"][4]
    expected = np.concatenate([rotate(np.tile(q[i], (m, 1)), body) + x[i] for i in range(N)])
    np.testing.assert_allclose(points, expected, rtol=0, atol=1e-8)      # float32 points, ~0.1 m
    np.testing.assert_array_equal(arrays["id"], np.repeat(np.arange(N), m))
    np.testing.assert_allclose(arrays["velocity"], np.repeat(fr["velocity"][4], m, axis=0), rtol=1e-6)
    assert {"Normals", "angular_velocity"} <= set(arrays)
    n = arrays["Normals"].reshape(N, m, 3)[3]                             # particle 3's normals are its own, turned
    np.testing.assert_allclose(n, rotate(np.tile(q[3], (m, 1)), body_n), rtol=0, atol=1e-6)


@needs_vtk
def test_glyph_file_through_vtks_glyph_filter_gives_the_vtp_surfaces(run_file, tmp_path, capsys):
    """The ParaView recipe of docs/paraview.md: the XDMF points, the glyph file as the
    custom source, oriented by body_z, unscaled (vtkGlyph3D, which ParaView's Glyph filter
    is).  The tablet is a solid of revolution: each glyph is its .vtp surface up to a turn
    about the axis, so their points' heights along the axis and distances from it agree."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkFiltersCore import vtkGlyph3D
    from vtkmodules.vtkIOLegacy import vtkPolyDataReader
    from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
    out = tmp_path / "g.xdmf"
    rc, err = export(run_file, "-o", out, "--vtp", tmp_path / "v", "--frames", "3", capsys=capsys)
    assert rc == 0, err
    reader = vtkXdmfReader()
    reader.SetFileName(str(out))
    src = vtkPolyDataReader()
    src.SetFileName(str(tmp_path / "g.glyph.vtk"))
    g = vtkGlyph3D()
    g.SetInputConnection(reader.GetOutputPort())
    g.SetSourceConnection(src.GetOutputPort())
    g.SetInputArrayToProcess(1, 0, 0, 0, "body_z")
    g.SetVectorModeToUseVector()
    g.OrientOn()
    g.SetScaleModeToDataScalingOff()
    g.Update()
    glyphs = vtk_to_numpy(g.GetOutput().GetPoints().GetData()).astype(float)
    surf, _, _ = _read_vtp(tmp_path / "v" / "run_00003.vtp")
    assert glyphs.shape == surf.shape
    with h5py.File(run_file, "r") as f:
        x, q = f["frames/position"][3], f["frames/orientation"][3]
    axis = rotate(q, np.tile([0.0, 0.0, 1.0], (N, 1)))
    m = len(surf) // N

    def profile(pts, i):
        d = pts[i * m:(i + 1) * m] - x[i]
        h = d @ axis[i]
        r = np.linalg.norm(d - np.outer(h, axis[i]), axis=1)
        return np.array(sorted(zip(np.round(h, 7), np.round(r, 7))))

    for i in range(N):
        np.testing.assert_allclose(profile(glyphs, i), profile(surf, i), atol=2e-7)


@needs_vtk
def test_spheres_need_no_orientation(tmp_path, capsys):
    """A sphere's surface does not turn: a run that wrote no orientation still gets its
    .vtp surfaces, the sphere's half circle revolved."""
    text = scene_toml(run={"duration": 0.01, "output_interval": 0.005},
                      particles={"shape": "sphere", "diameter": 0.008, "count": N},
                      drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 30, "settle_time": 0.0},
                      output={"fields": ["position", "velocity"]})
    run = _run(tmp_path / "spheres.h5", text)
    rc, err = export(run, "--vtp", tmp_path / "v", "--frames", "-1", capsys=capsys)
    assert rc == 0, err
    points, arrays, _ = _read_vtp(tmp_path / "v" / "spheres_00002.vtp")
    m = len(revolved_surface(SphereGeometry(0.008).outline(6))[0])
    with h5py.File(run, "r") as f:
        x = f["frames/position"][2]
    assert points.shape == (N * m, 3)
    dist = np.linalg.norm(points.reshape(N, m, 3) - x[:, None, :], axis=2)
    np.testing.assert_allclose(dist, 0.004, rtol=1e-6)                   # on each sphere, about its centre


# ------------------------------------------------------------------------ refusals
def test_bad_inputs_get_one_line_and_exit_2(run_file, tmp_path, capsys):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5\n")
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=[1.0])
    noposition = tmp_path / "nopos.h5"
    shutil.copy(run_file, noposition)
    with h5py.File(noposition, "a") as f:
        del f["frames/position"]
    cases = [((tmp_path / "missing.h5", "--xdmf"), "no such file"),
             ((text, "--xdmf"), "not an HDF5 file"),
             ((other, "--xdmf"), "not a pancoat run file"),
             ((noposition, "--xdmf"), "no /frames/position"),
             ((run_file,), "nothing to do"),
             ((run_file, "--xdmf", "--frames", "4:2"), "selects none"),
             ((run_file, "--xdmf", "--frames", "x"), "must be A:B"),
             ((run_file, "--xdmf", "--frames", "9"), "frames 0 to 5"),
             ((run_file, "--xdmf", "--every", "0"), "--every = 0")]
    for args, words in cases:
        rc, err = export(*args, capsys=capsys)
        assert rc == 2 and err.count("\n") == 1 and err.startswith("pancoat export: ") and words in err, (args, err)
    # an output that is the run file itself
    rc, err = export(run_file, "-o", run_file, capsys=capsys)
    assert rc == 2 and "the run file itself" in err and err.count("\n") == 1
    with h5py.File(run_file, "r") as f:                     # ... which is left as it was
        assert f["frames/position"].shape[0] == 6


def test_vtp_without_vtk_is_refused_in_one_line_and_xdmf_needs_no_vtk(run_file, tmp_path):
    code = ("import sys\n"
            "sys.modules['vtkmodules'] = None; sys.modules['vtk'] = None   # as if VTK were not installed\n"
            "from pancoat.cli import main\n"
            f"rc = main(['export', {str(run_file)!r}, '--vtp', {str(tmp_path / 'v')!r}])\n"
            "assert rc == 2, rc\n"
            f"rc = main(['export', {str(run_file)!r}, '-o', {str(tmp_path / 'x.xdmf')!r}, '--quiet'])\n"
            "sys.exit(rc)\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("\n") == 1 and "--vtp needs VTK" in r.stderr
    assert not (tmp_path / "v").exists() and (tmp_path / "x.xdmf").exists()


def test_frame_selection_is_a_python_slice():
    assert select_frames(6) == [0, 1, 2, 3, 4, 5]
    assert select_frames(6, "1:4") == [1, 2, 3]
    assert select_frames(6, "-2:") == [4, 5]
    assert select_frames(6, ":", every=4) == [0, 4]
    assert select_frames(6, "-1") == [5]
    assert select_frames(6, "2", every=3) == [2]


@needs_vtk
def test_a_run_started_from_another_exports_without_that_run(tmp_path, capsys):
    """The glyph shape comes from the run's own [particles]: a [start] naming a run that
    is gone does not stop the export (the source's path is stored absolute, and only
    the resume needs it)."""
    src = _run(tmp_path / "settled.h5", SCENE)
    scene = tmp_path / "next.toml"
    scene.write_text(scene_toml(run={"duration": 0.01, "output_interval": 0.005},
                                particles={k: v for k, v in TABLET_8MM.items()},
                                drum={"diameter": 0.08, "width": 0.03, "speed_rpm": 10},
                                start={"from": "settled.h5"}))
    out = _run(tmp_path / "next.h5", scene.read_text().replace('"settled.h5"', f'"{src}"'))
    assert load_scene(scene).start.source == str(src)          # relative to the scene file, stored absolute
    os.remove(src)
    rc, err = export(out, "--xdmf", "--quiet", capsys=capsys)
    assert rc == 0, err
    assert (tmp_path / "next.xdmf").exists() and (tmp_path / "next.glyph.vtk").exists()
