"""The ``pancoat export`` command: a run's frames for ParaView and other VTK tools.

``--xdmf`` writes an XDMF 2 file (``RUN.xdmf`` beside ``RUN.h5`` unless ``-o`` names it)
whose data items point into the run's own datasets: each frame is a hyperslab of
``/frames/<field>``, so nothing of the frame data is copied and the run file is only read.
ParaView's *XDMF Reader* (VTK's ``vtkXdmfReader``) opens it as a time series of points
(Polyvertex topology, one vertex cell per particle) carrying

- ``orientation``: the quaternion (w, x, y, z), body -> world, 4 components;
- ``body_z``: the body z axis in the world (the symmetry axis of a tablet or capsule),
  the third column of the rotation of ``orientation``, computed by the reader from the
  quaternion's components (an XDMF Function data item: no derived data is stored);
- ``velocity`` and ``angular_velocity`` (world frame);
- every other per-particle dataset under ``/frames``: a numeric dataset of shape (F, N) is
  exported as a scalar, (F, N, 3) as a vector, (F, N, k) as a k-component array, under
  its own name (so a coating field a later writer adds there is exported as it comes);
- ``mass`` (from ``/particles/mass``) and ``id`` (the particle's index, constant in time);
- ``drum_angle`` [rad] as field data of each time step;

with the frame times as the time steps.  Fields a scene's ``[output].fields`` left out
are simply absent; ``position`` is needed.  A small legacy VTK file ``RUN.glyph.vtk``
beside it holds the particle's surface (its symmetry axis along x, as ParaView's Glyph
filter orients a glyph's x axis along the chosen vector) for *Glyph With Custom Source*
oriented by ``body_z`` (docs/paraview.md).

``--vtp DIR`` writes ``DIR/RUN_00000.vtp`` ... (VTK XML PolyData, appended raw binary,
zlib-compressed): each particle's surface placed by its pose, with its normals, its
``id`` and its per-particle fields on the surface points, and ``DIR/RUN.pvd`` listing
them with their times.  The surface is the shape's outline revolved about body z
(:func:`pancoat.core.shapes.revolved_surface`, the GUI's glyph).  It needs VTK (the
``gui`` extra), imported only here.

``--every K`` and ``--frames A:B`` (Python slice bounds over the frame indices) pick the
frames of either output.  The XDMF lists the frames present when it was written: export
again after a run has grown.
"""
from __future__ import annotations

import os
import sys
import time
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from pancoat.console import EXIT_INPUT, EXIT_OK, StatusLine, fmt_eta

#: the per-particle frame fields with a role beyond "an array of that name"
POSITION, ORIENTATION = "position", "orientation"


class ExportError(Exception):
    """Bad input: the message is printed as one line and the command exits 2."""


# ----------------------------------------------------------------------- the run file
class RunFile:
    """What an export needs to know of a run file: its frames, particles and fields.

    Attributes
    ----------
    frames : int
        Frames every exported dataset holds (the shortest of /frames/time and the
        per-particle fields: a run being written may have resized one before another).
    n : int
        Particles.
    fields : list of str
        The per-particle datasets under /frames (numbers, of shape (F, N) or (F, N, k)),
        in the order of the /frames attr ``fields``, then any others by name.
    """

    def __init__(self, path):
        import h5py
        self.path = os.fspath(path)
        if not os.path.exists(self.path):
            raise ExportError(f"{self.path}: no such file")
        if not h5py.is_hdf5(self.path):
            raise ExportError(f"{self.path} is not an HDF5 file")
        try:
            self.f = h5py.File(self.path, "r")
        except OSError as e:
            raise ExportError(f"cannot read {self.path}: {e}") from None
        try:
            self._inspect()
        except BaseException:
            self.f.close()
            raise

    def _inspect(self):
        import h5py
        f = self.f
        for need in ("frames/time", "frames/drum_angle", "particles/mass"):
            if need not in f:
                raise ExportError(f"{self.path} is not a pancoat run file (no /{need})")
        fr = f["frames"]
        self.n = int(f["particles/mass"].shape[0])
        if self.n == 0:
            raise ExportError(f"{self.path} holds no particles")
        listed = [v.decode() if isinstance(v, bytes) else str(v) for v in fr.attrs.get("fields", ())]
        names = [k for k in listed if k in fr] + sorted(k for k in fr if k not in listed)
        self.fields = [k for k in names if isinstance(fr[k], h5py.Dataset) and fr[k].dtype.kind in "fiu"
                       and fr[k].ndim in (2, 3) and fr[k].shape[1] == self.n]
        if POSITION not in self.fields:
            raise ExportError(f"{self.path} has no /frames/position (the scene's [output].fields left it out): "
                              "there is nothing to place the particles at")
        self.frames = min([fr["time"].shape[0], fr["drum_angle"].shape[0]] + [fr[k].shape[0] for k in self.fields])
        if self.frames == 0:
            raise ExportError(f"{self.path} holds no frames yet")

    def width(self, name) -> int:
        """Components of a per-particle field: 1 for an (F, N) dataset."""
        ds = self.f["frames"][name]
        return 1 if ds.ndim == 2 else int(ds.shape[2])

    @property
    def times(self) -> np.ndarray:
        return self.f["frames/time"][: self.frames]

    def geometry(self):
        """The particle shape the GUI draws (the scene stored in the file)."""
        from pancoat.core.scene import SceneError, load_particles
        try:
            return load_particles(self.f.attrs["scene"]).geometry
        except (KeyError, SceneError) as e:
            raise ExportError(f"the scene stored in {self.path} cannot be read: {e}") from None

    def close(self):
        self.f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def select_frames(n_frames: int, frames: str | None = None, every: int = 1) -> list[int]:
    """The frame indices ``range(n_frames)[A:B:every]`` of ``--frames A:B --every K``.

    ``frames`` is ``"A:B"`` (either bound may be left out, negative counts from the end,
    as a Python slice) or ``"A"`` (that one frame); raises ExportError when it is
    malformed or picks no frame."""
    if every < 1:
        raise ExportError(f"--every = {every}: must be an integer >= 1")
    sel = range(n_frames)
    if frames is not None:
        try:
            parts = [int(p) if p.strip() else None for p in frames.split(":")]
        except ValueError:
            parts = []
        if len(parts) == 1 and parts[0] is not None:
            i = parts[0]
            if not -n_frames <= i < n_frames:
                raise ExportError(f"--frames {frames}: the run has frames 0 to {n_frames - 1}")
            i %= n_frames
            sel = sel[i:i + 1]
        elif len(parts) == 2:
            sel = sel[parts[0]:parts[1]]
        else:
            raise ExportError(f"--frames {frames}: must be A:B (frame indices, as a Python slice) or A")
    out = list(sel[::every])
    if not out:
        raise ExportError(f"--frames {frames} selects none of the run's {n_frames} frames")
    return out


# ------------------------------------------------------------------------------ XDMF
def _number_type(dtype) -> tuple[str, int]:
    """XDMF's NumberType and Precision of a numpy dtype."""
    dt = np.dtype(dtype)
    kinds = {"f": "Float", "i": "Int", "u": "UInt"}
    if dt.kind not in kinds or (dt.kind == "f" and dt.itemsize not in (4, 8)):
        raise ExportError(f"a dataset of type {dt} has no XDMF number type")
    name = kinds[dt.kind]
    if dt.itemsize == 1:
        name = {"i": "Char", "u": "UChar"}[dt.kind]
    elif dt.itemsize == 2:
        name = {"i": "Short", "u": "UShort"}[dt.kind]
    return name, dt.itemsize


def _dims(*d) -> str:
    return " ".join(str(int(v)) for v in d)


def _ref(name: str, dims: str) -> str:
    return f'<DataItem Reference="XML" Dimensions="{dims}">/Xdmf/Domain/DataItem[@Name="{name}"]</DataItem>'


def _slab(name: str, shape, i: int, component: int | None = None) -> str:
    """Frame ``i`` of /frames/<name> (shape (F, N) or (F, N, k)), or one component of it,
    as a HyperSlab over the domain's data item of that name."""
    n = shape[1]
    if len(shape) == 2:
        sel, out = f"{i} 0 1 1 1 {n}", _dims(n)
        return (f'<DataItem ItemType="HyperSlab" Dimensions="{out}"><DataItem Dimensions="3 2" Format="XML">'
                f'{sel}</DataItem>{_ref(name, _dims(*shape))}</DataItem>')
    k = shape[2]
    if component is None:
        # a k-component array: VTK's XDMF 2 reader takes the component count of a
        # Matrix from the last of three dimensions (with two it reads one long tuple)
        sel, out = f"{i} 0 0 1 1 1 1 {n} {k}", (_dims(n, k) if k == 3 else _dims(n, 1, k))
    else:
        sel, out = f"{i} 0 {component} 1 1 1 1 {n} 1", _dims(n)
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{out}"><DataItem Dimensions="3 3" Format="XML">'
            f'{sel}</DataItem>{_ref(name, _dims(*shape))}</DataItem>')


#: the body z axis, the third column of the rotation matrix of q = (w, x, y, z) = ($0 .. $3):
#: (2(xz + wy), 2(yz - wx), w^2 - x^2 - y^2 + z^2).  Written for XDMF 2's expression parser:
#: ',' (interlace) binds tighter than '*', hence the brackets; scalar - array evaluates
#: array - scalar there, so the last component is the array-only form of 1 - 2(x^2 + y^2).
BODY_Z_FUNCTION = ("JOIN((2 * ($1 * $3 + $0 * $2)) , (2 * ($2 * $3 - $0 * $1)) , "
                   "($0 * $0 - $1 * $1 - $2 * $2 + $3 * $3))")


def _attribute(name: str, kind: str, item: str, center: str = "Node", active: bool = False) -> str:
    act = ' Active="1"' if active else ""
    return f'<Attribute Name="{name}" AttributeType="{kind}" Center="{center}"{act}>{item}</Attribute>'


def xdmf_text(run: RunFile, h5_ref: str, frames: list[int]) -> tuple[str, list[str]]:
    """The XDMF document for ``frames`` of ``run``, its HDF5 file named ``h5_ref`` (a
    path relative to the XDMF file's directory, as the reader resolves it); and the
    point arrays each time step carries."""
    fr = run.f["frames"]
    n = run.n
    items, arrays = [], []

    def domain_item(name, path, ds):
        t, p = _number_type(ds.dtype)
        items.append(f'<DataItem Name="{name}" Dimensions="{_dims(*ds.shape)}" NumberType="{t}" Precision="{p}" '
                     f'Format="HDF">{escape(h5_ref)}:{path}</DataItem>')

    for name in run.fields:
        domain_item(name, f"/frames/{name}", fr[name])
    domain_item("mass", "/particles/mass", run.f["particles/mass"])
    domain_item("drum_angle", "/frames/drum_angle", fr["drum_angle"])
    items.append(f'<DataItem Name="id" Dimensions="{n}" NumberType="Int" Precision="4" Format="XML">'
                 + " ".join(map(str, range(n))) + "</DataItem>")
    quaternion = ORIENTATION in run.fields and run.width(ORIENTATION) == 4
    others = [k for k in run.fields if k != POSITION]
    arrays = ([ORIENTATION, "body_z"] if quaternion else []) + [k for k in others if k != ORIENTATION or not quaternion]
    arrays += ["mass", "id"]

    times = run.times
    angle_shape = fr["drum_angle"].shape
    grids = []
    for i in frames:
        parts = [f'<Time Value="{float(times[i])!r}"/>',
                 f'<Topology TopologyType="Polyvertex" NumberOfElements="{n}" NodesPerElement="1"/>',
                 f'<Geometry GeometryType="XYZ">{_slab(POSITION, fr[POSITION].shape, i)}</Geometry>']
        for name in others:
            shape = fr[name].shape
            if name == ORIENTATION and quaternion:
                parts.append(_attribute(name, "Matrix", _slab(name, shape, i)))
                comps = "".join(_slab(name, shape, i, c) for c in range(4))
                fn = (f'<DataItem ItemType="Function" Function="{BODY_Z_FUNCTION}" Dimensions="{_dims(n, 3)}">'
                      f"{comps}</DataItem>")
                parts.append(_attribute("body_z", "Vector", fn, active=True))
                continue
            k = 1 if len(shape) == 2 else shape[2]
            kind = "Scalar" if k == 1 else "Vector" if k == 3 else "Matrix"
            parts.append(_attribute(name, kind, _slab(name, shape, i)))
        parts.append(_attribute("mass", "Scalar", _ref("mass", _dims(n))))
        parts.append(_attribute("id", "Scalar", _ref("id", _dims(n))))
        angle = (f'<DataItem ItemType="HyperSlab" Dimensions="1"><DataItem Dimensions="3 1" Format="XML">{i} 1 1'
                 f'</DataItem>{_ref("drum_angle", _dims(*angle_shape))}</DataItem>')
        parts.append(_attribute("drum_angle", "Scalar", angle, center="Grid"))
        grids.append(f'   <Grid Name="frame {i}" GridType="Uniform">\n    ' + "\n    ".join(parts) + "\n   </Grid>")
    text = ('<?xml version="1.0" ?>\n'
            f"<!-- pancoat export: {len(frames)} of the {run.frames} frames of {escape(h5_ref)}, {n} particles; "
            "open with ParaView's XDMF Reader -->\n"
            '<Xdmf Version="2.0">\n <Domain>\n  ' + "\n  ".join(items) + "\n"
            '  <Grid Name="particles" GridType="Collection" CollectionType="Temporal">\n'
            + "\n".join(grids) + "\n  </Grid>\n </Domain>\n</Xdmf>\n")
    return text, arrays


def _glyph_axis_x(points: np.ndarray) -> np.ndarray:
    """Body-frame coordinates turned so that body z lies along x: (x, y, z) -> (z, x, y),
    a proper rotation (normals and the winding stay outward)."""
    return np.ascontiguousarray(points[:, [2, 0, 1]])


def glyph_vtk_text(geometry) -> str:
    """The particle's surface as a legacy VTK PolyData file (ASCII, with normals), its
    symmetry axis along x: the source of ParaView's *Glyph With Custom Source*, which
    turns a glyph's x axis onto the orientation vector."""
    from pancoat.core.shapes import revolved_surface
    pts, nrm, tris = revolved_surface(geometry.outline(6))
    pts, nrm = _glyph_axis_x(pts), _glyph_axis_x(nrm)
    fmt = lambda a: "\n".join(" ".join(f"{v:.17g}" for v in row) for row in a)
    return (f"# vtk DataFile Version 3.0\npancoat glyph: {type(geometry).__name__}, body z along x [m]\n"
            f"ASCII\nDATASET POLYDATA\nPOINTS {len(pts)} double\n{fmt(pts)}\n"
            f"POLYGONS {len(tris)} {4 * len(tris)}\n"
            + "\n".join(f"3 {a} {b} {c}" for a, b, c in tris)
            + f"\nPOINT_DATA {len(pts)}\nNORMALS Normals double\n{fmt(nrm)}\n")


def _replace(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file: a reader never sees half a file."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_xdmf(run: RunFile, xdmf_path, frames: list[int]) -> dict:
    """Write the XDMF file and the glyph file beside it (``X.glyph.vtk`` for ``X.xdmf``).

    Returns ``{"xdmf": path, "glyph": path, "arrays": [point arrays]}``."""
    xdmf_path = os.path.abspath(os.fspath(xdmf_path))
    out_dir = os.path.dirname(xdmf_path)
    glyph_path = os.path.splitext(xdmf_path)[0] + ".glyph.vtk"
    run_real = os.path.realpath(run.path)
    for p in (xdmf_path, glyph_path):
        if os.path.realpath(p) == run_real:
            raise ExportError(f"{p} is the run file itself: name another output")
    try:
        ref = os.path.relpath(os.path.abspath(run.path), out_dir)
    except ValueError:                        # another drive (Windows): an absolute path
        ref = os.path.abspath(run.path)
    text, arrays = xdmf_text(run, ref, frames)
    glyph = glyph_vtk_text(run.geometry())
    os.makedirs(out_dir, exist_ok=True)
    _replace(xdmf_path, text)
    _replace(glyph_path, glyph)
    return {"xdmf": xdmf_path, "glyph": glyph_path, "arrays": arrays}


# ------------------------------------------------------------------------------- VTP
def rotations(q: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation matrices of (N, 4) unit quaternions (w, x, y, z), body -> world."""
    w, x, y, z = (np.asarray(q, float)[:, c] for c in range(4))
    return np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                     np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                     np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def placed_surfaces(body_points, position, orientation) -> np.ndarray:
    """(N * M, 3): the M body-frame points of the surface turned by each particle's
    orientation (None: unturned) and moved to its position, particle after particle."""
    pos = np.asarray(position, float)
    if orientation is None:
        out = body_points[None, :, :] + pos[:, None, :]
    else:
        out = np.einsum("nij,mj->nmi", rotations(orientation), body_points) + pos[:, None, :]
    return out.reshape(-1, 3)


def pvd_text(entries) -> str:
    """A ParaView collection file of (time, file name) entries."""
    rows = "\n".join(f'    <DataSet timestep="{t!r}" group="" part="0" file={quoteattr(name)}/>' for t, name in entries)
    return ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">\n'
            f"  <Collection>\n{rows}\n  </Collection>\n</VTKFile>\n")


def vtk_missing() -> str | None:
    """None when VTK's data model and XML writer import, else why not."""
    try:
        import vtkmodules.vtkCommonDataModel  # noqa: F401
        import vtkmodules.vtkIOXML  # noqa: F401
    except ImportError as e:
        return str(e)
    return None


def write_vtp_series(run: RunFile, out_dir, frames: list[int], progress=None) -> dict:
    """One ``<stem>_<frame>.vtp`` per frame in ``out_dir`` and ``<stem>.pvd`` listing them.

    Returns ``{"pvd": path, "files": [paths], "points_per_particle": M}``.  ``progress(k,
    n)`` is called after each file.  Interrupted (Ctrl-C), the .pvd of the files written so
    far is still written."""
    from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
    from vtkmodules.vtkCommonCore import vtkPoints
    from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
    from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

    from pancoat.core.shapes import revolved_surface

    geometry = run.geometry()
    fr = run.f["frames"]
    oriented = ORIENTATION in run.fields and run.width(ORIENTATION) == 4
    if not oriented and getattr(geometry, "oriented", True):
        raise ExportError(f"{run.path} has no /frames/orientation (the scene's [output].fields left it out): "
                          f"--vtp cannot turn the {type(geometry).__name__} surfaces")
    body, body_n, tris = revolved_surface(geometry.outline(6))
    n, m = run.n, len(body)
    # the connectivity is the same every frame: particle i's triangles index its M points
    conn = (tris[None, :, :] + (m * np.arange(n))[:, None, None]).reshape(-1)
    cells = vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, len(conn) + 1, 3, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(conn.astype(np.int64), deep=True))
    ids = np.repeat(np.arange(n, dtype=np.int32), m)
    carried = [k for k in run.fields if k not in (POSITION, ORIENTATION)]
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(run.path))[0]
    digits = max(5, len(str(run.frames - 1)))
    times = run.times
    entries, files = [], []
    writer = vtkXMLPolyDataWriter()
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()
    writer.SetCompressorTypeToZLib()
    writer.SetHeaderTypeToUInt64()
    pvd = os.path.join(out_dir, f"{stem}.pvd")
    try:
        for k, i in enumerate(frames):
            q = fr[ORIENTATION][i] if oriented else None
            poly = vtkPolyData()
            pts = vtkPoints()
            pts.SetData(numpy_to_vtk(placed_surfaces(body, fr[POSITION][i], q).astype(np.float32), deep=True))
            poly.SetPoints(pts)
            poly.SetPolys(cells)
            normals = placed_surfaces(body_n, np.zeros((n, 3)), q).astype(np.float32)
            arr = numpy_to_vtk(normals, deep=True)
            arr.SetName("Normals")
            poly.GetPointData().SetNormals(arr)
            arr = numpy_to_vtk(ids, deep=True)
            arr.SetName("id")
            poly.GetPointData().AddArray(arr)
            for name in carried:
                v = np.asarray(fr[name][i])
                v = v.astype(np.float32) if v.dtype.kind == "f" else v
                arr = numpy_to_vtk(np.ascontiguousarray(np.repeat(v, m, axis=0)), deep=True)
                arr.SetName(name)
                poly.GetPointData().AddArray(arr)
            name = f"{stem}_{i:0{digits}d}.vtp"
            path = os.path.join(out_dir, name)
            writer.SetFileName(path)
            writer.SetInputData(poly)
            if writer.Write() != 1:
                raise ExportError(f"cannot write {path}")
            entries.append((float(times[i]), name))
            files.append(path)
            if progress is not None:
                progress(k + 1, len(frames))
    finally:
        if entries:
            _replace(pvd, pvd_text(entries))
    return {"pvd": pvd, "files": files, "points_per_particle": m}


# ------------------------------------------------------------------------------- CLI
class _Progress(StatusLine):
    """``pancoat export: 12/40 frames [####----] 30.0%  ETA 00:41``."""

    def __init__(self, quiet: bool):
        super().__init__(quiet)
        self.t0 = time.monotonic()

    def __call__(self, k: int, n: int) -> None:
        if not self.due(force=k == n):
            return
        width = 24
        done = int(width * k / n)
        elapsed = time.monotonic() - self.t0
        eta = elapsed / k * (n - k) if k else float("nan")
        self.show(f"pancoat export: {k}/{n} frames [{'#' * done}{'-' * (width - done)}] {100 * k / n:5.1f}%  "
                  f"ETA {fmt_eta(eta)}")


def main(args) -> int:
    want_xdmf = bool(args.xdmf or args.output)
    if not want_xdmf and args.vtp is None:
        print("pancoat export: nothing to do: give --xdmf (or -o OUT.xdmf) and/or --vtp DIR", file=sys.stderr)
        return EXIT_INPUT
    if args.vtp is not None:
        missing = vtk_missing()
        if missing:
            print(f"pancoat export: --vtp needs VTK, which is not installed ({missing}); install it with "
                  "`pip install 'pancoat[gui]'`", file=sys.stderr)
            return EXIT_INPUT
    try:
        with RunFile(args.run) as run:
            frames = select_frames(run.frames, args.frames, args.every)
            if want_xdmf:
                out = args.output or (os.path.splitext(args.run)[0] + ".xdmf")
                res = write_xdmf(run, out, frames)
                if not args.quiet:
                    glyph = os.path.splitext(out)[0] + ".glyph.vtk"
                    print(f"pancoat export: wrote {out} ({len(frames)} time steps, {run.n} points: "
                          f"{', '.join(res['arrays'])}; drum_angle as field data) and {glyph}", file=sys.stderr)
            if args.vtp is not None:
                bar = _Progress(args.quiet)
                try:
                    res = write_vtp_series(run, args.vtp, frames, progress=bar)
                finally:
                    bar.finish()
                if not args.quiet:
                    print(f"pancoat export: wrote {len(res['files'])} .vtp files ({res['points_per_particle']} "
                          f"surface points a particle) and {res['pvd']}", file=sys.stderr)
    except ExportError as e:
        print(f"pancoat export: {e}", file=sys.stderr)
        return EXIT_INPUT
    except OSError as e:                      # an output that cannot be written, a damaged input
        print(f"pancoat export: {e}", file=sys.stderr)
        return EXIT_INPUT
    return EXIT_OK
