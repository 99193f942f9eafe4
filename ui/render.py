"""Off-screen VTK view of the drum: arrays in, an RGB image (numpy) out.

The GUI's VTK module.  The GUI shows its images in a label; ``pancoat render`` writes
them as PNG frames.  Nothing here knows Qt; outside this module only ``pancoat export
--vtp`` imports VTK (inside its function, to write files).

A particle is drawn as its shape's glyph (:meth:`pancoat.core.shapes.ParticleShape.glyph`):
a tablet or a capsule is its exact surface, the half-profile ``outline`` revolved about
body z (the symmetry axis of both; :func:`pancoat.core.shapes.revolved_surface`), a
sphere is a sphere.  The glyph is instanced once per particle by a glyph mapper oriented
by the particle's quaternion (w, x, y, z, body -> world) and coloured by its speed.  The
camera looks down the drum axis from +y (so a positive ``speed_rpm`` turns
counter-clockwise on screen); the far end wall is a disc with marks that turn with the
drum, the near rim is a ring, and the cylinder wall is drawn faintly, so the fill and its
free surface are seen through the open end.

A scene with ``[[spray]]`` nozzles draws each gun (a short barrel behind its position)
and its pattern, the elliptical cone of its half-angles (core/spray.py ``Nozzle``: a ray
along direction + X along + Y across is inside when (X/tan A)^2 + (Y/tan C)^2 <= 1), cut
where it reaches the bed: at the nearest particle inside the pattern, else at the wall.
The particles can be coloured by their coating mass instead of their speed, as a share of
the frame's mean (``colour_by="coating"``).

A scene's mesh walls (core/mesh.py ``scene_meshes``: its ``[[mesh]]`` files and the
baffles of ``[drum.baffles]``) are drawn as semi-transparent surfaces, one actor a wall;
a wall that moves with the drum is stored at drum angle 0 and its actor is turned about
+y by the drum angle (a point p at angle 0 is then at (c x + s z, y, -s x + c z), c, s =
cos, sin of the angle: VTK's RotateY), a lab wall stays where it is.  With ``drum.walls =
"mesh"`` the meshes are the pan: the analytic cylinder, its rims and end wall are not
drawn (its radius and width still frame the view).

Without a display (no DISPLAY or WAYLAND_DISPLAY) VTK >= 9.4 is told to use its EGL
render window (Mesa's software EGL needs no X server); set VTK_DEFAULT_OPENGL_WINDOW
to choose another (``vtkOSOpenGLRenderWindow`` for OSMesa).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
    os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")

import vtkmodules.vtkRenderingFreeType  # noqa: F401,E402  (text in the legend)
import vtkmodules.vtkRenderingOpenGL2  # noqa: F401,E402  (the render-window factory)
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray, vtk_to_numpy  # noqa: E402
from vtkmodules.vtkCommonCore import vtkLookupTable, vtkPoints  # noqa: E402
from vtkmodules.vtkCommonMath import vtkMatrix4x4  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData  # noqa: E402
from vtkmodules.vtkFiltersSources import (  # noqa: E402
    vtkCylinderSource, vtkDiskSource, vtkLineSource, vtkRegularPolygonSource, vtkSphereSource)
from vtkmodules.vtkIOImage import vtkPNGWriter  # noqa: E402
from vtkmodules.vtkCommonDataModel import vtkImageData  # noqa: E402
from vtkmodules.vtkRenderingAnnotation import vtkScalarBarActor  # noqa: E402
from vtkmodules.vtkRenderingCore import (  # noqa: E402
    vtkActor, vtkGlyph3DMapper, vtkPolyDataMapper, vtkRenderer, vtkRenderWindow, vtkTextActor,
    vtkWindowToImageFilter)

# the glyph's surface is pure geometry, shared with `pancoat export` (core/shapes.py)
from pancoat.core.shapes import GLYPH_AROUND as AROUND, revolved_surface  # noqa: E402,F401

BACKGROUND = (0.11, 0.12, 0.14)
#: marks on the far end wall that turn with the drum (so its rotation is visible)
DRUM_MARKS = 8


@dataclass(frozen=True)
class DrumView:
    """What stays fixed during a run: the drum and one particle's shape.

    Attributes
    ----------
    drum_radius, drum_width : float [m]
    outline : (r, z) lists [m] or None
        The half-profile of a ``"profile"`` glyph (``ParticleShape.glyph()``), revolved
        about body z; None for a ``"sphere"`` glyph.
    sphere_radius : float [m]
        Used when ``outline`` is None.
    """

    drum_radius: float
    drum_width: float
    outline: tuple | None = None
    sphere_radius: float = 0.0
    drum: bool = True                 # False: no drum is drawn; the radius only frames the view
    floor: tuple | None = None        # (point, normal) of a [floor] plane to draw
    nozzles: tuple = ()               # NozzleGlyph of each [[spray]] gun
    meshes: tuple = ()                # MeshGlyph of each mesh wall (baffles, [[mesh]] files)
    cylinder: bool = True             # False (drum.walls = "mesh"): the meshes are the pan

    @classmethod
    def for_geometry(cls, geometry, drum_radius: float, drum_width: float, **kw) -> "DrumView":
        """From a particle shape (``scene.particles.geometry``): its ``glyph()``."""
        glyph = geometry.glyph(6)
        if glyph["kind"] == "sphere":
            return cls(drum_radius, drum_width, sphere_radius=float(glyph["radius"]), **kw)
        if glyph["kind"] == "profile":
            r, z = glyph["outline"]
            return cls(drum_radius, drum_width, outline=(tuple(map(float, r)), tuple(map(float, z))), **kw)
        raise ValueError(f"no drawing for a glyph of kind {glyph['kind']!r} ({type(geometry).__name__})")

    @classmethod
    def for_scene(cls, scene) -> "DrumView":
        """From a Scene; a scene without a drum gets a frame around its bodies."""
        nozzles = nozzle_glyphs(scene)
        meshes = mesh_glyphs(scene)
        if scene.drum is not None:
            return cls.for_geometry(scene.particles.geometry, scene.drum.radius, scene.drum.width,
                                    nozzles=nozzles, meshes=meshes, cylinder=scene.drum.walls != "mesh")
        pts = np.array([b.position for b in scene.bodies]) if scene.bodies else np.zeros((1, 3))
        rb = scene.particles.geometry.bounding_radius
        r = float(np.max(np.hypot(pts[:, 0], pts[:, 2]))) + 4 * rb
        w = float(np.ptp(pts[:, 1])) + 4 * rb
        if meshes:                                    # lab walls: frame them too
            v = np.vstack([m.triangles.vertices for m in meshes])
            r = max(r, float(np.max(np.hypot(v[:, 0], v[:, 2]))))
            w = max(w, 2.0 * float(np.max(np.abs(v[:, 1]))))
        floor = None if scene.floor is None else (tuple(scene.floor.point), tuple(scene.floor.normal))
        return cls.for_geometry(scene.particles.geometry, r, w, drum=False, floor=floor, nozzles=nozzles,
                                meshes=meshes)


@dataclass(frozen=True)
class MeshGlyph:
    """A mesh wall as drawn: its label, its triangles (core.mesh.Triangles, compared by
    content) in the scene frame (at drum angle 0 for a wall that turns), whether it turns
    with the drum, and its part: "baffles" (of [drum.baffles]), "pan" (a [[mesh]] that
    bounds the bed, drum.walls = "mesh") or "wall" (any other [[mesh]])."""

    label: str
    triangles: object
    turns: bool
    kind: str = "wall"


def mesh_glyphs(scene) -> tuple:
    """The scene's mesh walls (``pancoat.core.mesh.scene_meshes``: each [[mesh]], then the
    baffles) as MeshGlyphs; () without [[mesh]] or [drum.baffles]."""
    from pancoat.core import mesh
    pan = scene.drum is not None and scene.drum.walls == "mesh"
    files = len(scene.meshes)
    return tuple(MeshGlyph(w.label, w.triangles, bool(w.turns),
                           "baffles" if k >= files else "pan" if pan and w.turns else "wall")
                 for k, w in enumerate(mesh.scene_meshes(scene)))


@dataclass(frozen=True)
class NozzleGlyph:
    """A spray gun as drawn: position [m], the orthonormal frame (direction, along, across)
    and the tangents of its half-angles (along, across); plain tuples, so views compare."""

    position: tuple
    direction: tuple
    along: tuple
    across: tuple
    tan_half: tuple

    @classmethod
    def of(cls, nozzle) -> "NozzleGlyph":
        """From a core/spray.py ``Nozzle``."""
        t = lambda v: tuple(float(c) for c in v)
        return cls(t(nozzle.position), t(nozzle.direction), t(nozzle.along), t(nozzle.across), t(nozzle.tan_half))


def nozzle_glyphs(scene, positions=None, directions=None) -> tuple:
    """The scene's guns: as placed before a run (``pancoat.core.spray.nozzle_geometry``: a
    gun_to_bed nozzle over the level bed of its fill), or at the (K, 3) ``positions`` and
    ``directions`` a run placed them (/coating attrs); () without [[spray]]."""
    sprays = getattr(scene, "sprays", ())
    if not sprays:
        return ()
    from pancoat.core import spray
    if positions is None:
        return tuple(NozzleGlyph.of(nz) for nz in spray.nozzle_geometry(scene))
    import dataclasses
    return tuple(NozzleGlyph.of(spray.place(dataclasses.replace(sp, position=tuple(map(float, p)),
                                                                direction=tuple(map(float, d)),
                                                                gun_to_bed=None, axial_position=None),
                                            i, scene))
                 for i, (sp, p, d) in enumerate(zip(sprays, positions, directions)))


def _poly(points, polys=(), lines=()) -> vtkPolyData:
    """Polydata from points (K, 3) and lists of point ids."""
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(np.ascontiguousarray(points, dtype=np.float64), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(pts)
    for ids, setter in ((polys, poly.SetPolys), (lines, poly.SetLines)):
        if ids:
            cells = vtkCellArray()
            for c in ids:
                cells.InsertNextCell(len(c), c)
            setter(cells)
    return poly


def _particle_source(view: DrumView) -> vtkPolyData:
    """The glyph: the revolved profile with its normals (creases at a tablet's rims), or a
    sphere."""
    if view.outline is None:
        s = vtkSphereSource()
        s.SetRadius(view.sphere_radius)
        s.SetThetaResolution(16)
        s.SetPhiResolution(12)
        s.Update()
        return s.GetOutput()
    points, normals, tris = revolved_surface(view.outline)
    pts = vtkPoints()
    pts.SetData(numpy_to_vtk(points, deep=True))
    cells = vtkCellArray()
    cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(tris) + 1, 3, dtype=np.int64), deep=True),
                  numpy_to_vtkIdTypeArray(tris.reshape(-1), deep=True))
    poly = vtkPolyData()
    poly.SetPoints(pts)
    poly.SetPolys(cells)
    n = numpy_to_vtk(normals, deep=True)
    n.SetName("Normals")
    poly.GetPointData().SetNormals(n)
    return poly


def speed_lookup_table(vmin: float, vmax: float) -> vtkLookupTable:
    lut = vtkLookupTable()
    lut.SetHueRange(0.667, 0.0)             # blue (slow) -> red (fast)
    lut.SetSaturationRange(0.85, 0.85)
    lut.SetValueRange(0.95, 0.95)
    lut.SetNumberOfTableValues(256)
    lut.SetTableRange(vmin, vmax)
    lut.Build()
    return lut


#: coating / mean -> colour: brown (bare) through near-white (the mean) to teal (twice it),
#: a diverging map (ColorBrewer BrBG, ends lifted off the dark background)
COATING_COLOURS = ((0.0, (0.55, 0.33, 0.07)), (0.5, (0.80, 0.60, 0.30)), (1.0, (0.93, 0.93, 0.90)),
                   (1.5, (0.40, 0.75, 0.70)), (2.0, (0.05, 0.50, 0.45)))
COATING_RANGE = (0.0, 2.0)


def coating_lookup_table() -> vtkLookupTable:
    lut = vtkLookupTable()
    n = 256
    lut.SetNumberOfTableValues(n)
    lut.SetTableRange(*COATING_RANGE)
    x = np.array([c[0] for c in COATING_COLOURS])
    rgb = np.array([c[1] for c in COATING_COLOURS])
    at = np.linspace(*COATING_RANGE, n)
    for k in range(n):
        lut.SetTableValue(k, *(float(np.interp(at[k], x, rgb[:, j])) for j in range(3)), 1.0)
    return lut


def coating_share(mass) -> np.ndarray:
    """Coating mass as a share of the mean (all 0 while nothing has landed)."""
    m = np.asarray(mass, dtype=np.float64).reshape(-1)
    mean = float(m.mean()) if m.size else 0.0
    return m / mean if mean > 0 else np.zeros_like(m)


def spray_reach(glyph: NozzleGlyph, position: np.ndarray, radius: float, width: float) -> float:
    """How far along its aim the pattern is drawn [m]: to the nearest particle centre inside
    it, else to the drum wall or an end wall (0.5 radius without a drum)."""
    p, d = np.asarray(glyph.position), np.asarray(glyph.direction)
    if len(position):
        from pancoat.core import spray
        inside = spray.inside_pattern(position, p, d, glyph.along, glyph.across, glyph.tan_half)
        if inside.any():
            return float(((position - p) @ d)[inside].min())
    reach = math.inf
    a = d[0] ** 2 + d[2] ** 2
    if a > 1e-12:                                      # |(p + t d)_xz| = R, the root ahead
        b = p[0] * d[0] + p[2] * d[2]
        c = p[0] ** 2 + p[2] ** 2 - radius ** 2
        disc = b * b - a * c
        if disc >= 0:
            reach = (-b + math.sqrt(disc)) / a
    if abs(d[1]) > 1e-12:
        reach = min(reach, ((width / 2 if d[1] > 0 else -width / 2) - p[1]) / d[1])
    return reach if math.isfinite(reach) and reach > 0 else 0.5 * radius


class DrumRenderer:
    """Keeps one off-screen VTK pipeline; each :meth:`render` returns a new image.

    All calls must come from one thread (the one that made it): VTK's GL context
    belongs to it.

    Parameters
    ----------
    view : DrumView
    size : (width, height) in pixels
    """

    def __init__(self, view: DrumView, size=(640, 480)):
        self.view = view
        self.azimuth = 0.0
        self.elevation = 0.0 if view.drum else 25.0     # a floor is seen from above, not edge-on
        self.zoom = 1.0
        self.ren = ren = vtkRenderer()
        ren.SetBackground(*BACKGROUND)
        self.win = win = vtkRenderWindow()
        win.SetOffScreenRendering(1)
        win.SetMultiSamples(0)
        win.AddRenderer(ren)
        win.SetSize(int(size[0]), int(size[1]))
        self._build_drum()
        self._build_meshes()
        self._build_particles()
        self._build_nozzles()
        self._build_annotations()
        self._grab = vtkWindowToImageFilter()
        self._grab.SetInput(win)
        self._grab.ReadFrontBufferOff()
        self._grab.SetInputBufferTypeToRGB()

    # ------------------------------------------------------------------ scene parts
    def _build_floor(self):
        from vtkmodules.vtkFiltersSources import vtkPlaneSource
        (p, n), R = self.view.floor, self.view.drum_radius
        plane = vtkPlaneSource()
        plane.SetCenter(*p)
        plane.SetNormal(*n)
        plane.SetXResolution(8)
        plane.SetYResolution(8)
        a = self._actor(plane, (0.45, 0.47, 0.5))
        a.SetScale(4 * R, 4 * R, 4 * R)
        a.SetOrigin(*p)
        a.GetProperty().EdgeVisibilityOn()
        a.GetProperty().SetEdgeColor(0.6, 0.62, 0.66)

    def _build_drum(self):
        self.marks = []
        self.surface_line = vtkLineSource()
        self.surface_actor = self._actor(self.surface_line, (1.0, 0.9, 0.2))
        self.surface_actor.GetProperty().SetLineWidth(2.0)
        self.surface_actor.GetProperty().LightingOff()
        self.surface_actor.VisibilityOff()
        if self.view.floor is not None:
            self._build_floor()
        if not (self.view.drum and self.view.cylinder):
            return
        R, W = self.view.drum_radius, self.view.drum_width
        plate = vtkDiskSource()
        plate.SetInnerRadius(0.0)
        plate.SetOuterRadius(R)
        plate.SetCircumferentialResolution(96)
        a = self._actor(plate, (0.30, 0.32, 0.36))
        a.RotateX(90.0)                     # disc normal z -> -y: the far end wall
        a.SetPosition(0.0, -W / 2, 0.0)
        a.GetProperty().LightingOff()
        # marks on the end wall, turned with the drum (drum_angle about +y)
        for k in range(DRUM_MARKS):
            phi = 2 * math.pi * k / DRUM_MARKS
            ln = vtkLineSource()
            ln.SetPoint1(0.55 * R * math.cos(phi), 0.0, 0.55 * R * math.sin(phi))
            ln.SetPoint2(0.97 * R * math.cos(phi), 0.0, 0.97 * R * math.sin(phi))
            m = self._actor(ln, (0.55, 0.58, 0.64) if k else (0.95, 0.75, 0.25))
            m.GetProperty().SetLineWidth(3.0 if k == 0 else 2.0)
            m.GetProperty().LightingOff()
            m.SetPosition(0.0, -W / 2 + 1e-4 * R, 0.0)
            self.marks.append(m)
        wall = vtkCylinderSource()             # axis along y, as the drum's
        wall.SetRadius(R)
        wall.SetHeight(W)
        wall.SetResolution(96)
        wall.CappingOff()
        w = self._actor(wall, (0.6, 0.65, 0.7))
        w.GetProperty().SetOpacity(0.18)
        w.GetProperty().FrontfaceCullingOn()  # see the inside of the far wall only
        for y, width in ((W / 2, 3.0), (-W / 2, 1.5)):
            ring = vtkRegularPolygonSource()
            ring.SetNumberOfSides(120)
            ring.SetRadius(R)
            ring.SetCenter(0.0, y, 0.0)
            ring.SetNormal(0.0, 1.0, 0.0)
            ring.GeneratePolygonOff()
            r = self._actor(ring, (0.85, 0.88, 0.92))
            r.GetProperty().SetLineWidth(width)
            r.GetProperty().LightingOff()

    #: colour, surface opacity and outline colour of each kind of mesh wall
    MESH_STYLE = {"baffles": ((0.78, 0.82, 0.90), 0.45, (0.92, 0.94, 0.98)),
                  "wall": ((0.80, 0.70, 0.50), 0.35, (0.95, 0.85, 0.65)),
                  "pan": ((0.60, 0.65, 0.70), 0.14, (0.85, 0.88, 0.92))}

    def _build_meshes(self):
        """Each mesh wall: its triangles as a surface and its sharp edges (the outline of a
        baffle, the rims of a pan) as lines; ``mesh_actors`` holds (MeshGlyph, surface,
        outline) and the actors of a turning wall are turned in :meth:`render`."""
        from vtkmodules.vtkFiltersCore import vtkFeatureEdges
        self.mesh_actors = []
        for g in self.view.meshes:
            t = g.triangles
            poly = vtkPolyData()
            pts = vtkPoints()
            pts.SetData(numpy_to_vtk(np.ascontiguousarray(t.vertices, dtype=np.float64), deep=True))
            poly.SetPoints(pts)
            cells = vtkCellArray()
            faces = np.ascontiguousarray(t.faces, dtype=np.int64)
            cells.SetData(numpy_to_vtkIdTypeArray(np.arange(0, 3 * len(faces) + 1, 3, dtype=np.int64), deep=True),
                          numpy_to_vtkIdTypeArray(faces.reshape(-1), deep=True))
            poly.SetPolys(cells)
            colour, opacity, line = self.MESH_STYLE.get(g.kind, self.MESH_STYLE["wall"])
            surface = self._poly_actor(poly, colour)
            surface.GetMapper().ScalarVisibilityOff()
            surface.GetProperty().SetOpacity(opacity)
            surface.GetProperty().SetSpecular(0.2)
            edges = vtkFeatureEdges()
            edges.SetInputData(poly)
            edges.BoundaryEdgesOn()
            edges.FeatureEdgesOn()
            edges.SetFeatureAngle(30.0)
            edges.NonManifoldEdgesOn()
            edges.ManifoldEdgesOff()
            edges.ColoringOff()
            outline = self._actor(edges, line)
            outline.GetMapper().ScalarVisibilityOff()
            outline.GetProperty().SetLineWidth(1.5)
            outline.GetProperty().LightingOff()
            outline.GetProperty().SetOpacity(0.9)
            self.mesh_actors.append((g, surface, outline))

    def _turn_meshes(self, drum_angle: float) -> None:
        """Turn the walls that move with the drum by ``drum_angle`` [rad] about +y."""
        for g, *actors in self.mesh_actors:
            if g.turns:
                for a in actors:
                    a.SetOrientation(0.0, 0.0, 0.0)
                    a.RotateY(math.degrees(drum_angle))

    def _build_particles(self):
        self.points = vtkPolyData()
        self.glyphs = g = vtkGlyph3DMapper()
        g.SetInputData(self.points)
        self._source = _particle_source(self.view)
        g.SetSourceData(self._source)
        g.ScalingOff()
        g.OrientOn()
        g.SetOrientationModeToQuaternion()
        g.SetOrientationArray("orientation")
        g.SetScalarModeToUsePointData()
        g.ScalarVisibilityOn()
        self.lut = speed_lookup_table(0.0, 1.0)
        self.coating_lut = coating_lookup_table()
        self.particle_colours = np.zeros((0, 3), np.uint8)   # the last frame's, (N, 3) RGB
        g.SetLookupTable(self.lut)
        g.UseLookupTableScalarRangeOn()
        a = vtkActor()
        a.SetMapper(g)
        a.GetProperty().SetSpecular(0.25)
        a.GetProperty().SetSpecularPower(20.0)
        self.ren.AddActor(a)

    def set_nozzles(self, glyphs) -> None:
        """Draw these guns (NozzleGlyph) from now on, e.g. once a run has placed a gun_to_bed
        nozzle over the real bed surface."""
        glyphs = tuple(glyphs)
        if glyphs == self.nozzles:
            return
        for actors in self.spray_actors:
            for a in actors:
                self.ren.RemoveActor(a)
        self._build_nozzles(glyphs)

    def _build_nozzles(self, glyphs=None):
        """Each gun's barrel and its pattern: an elliptical cone of unit length along the aim,
        scaled about the nozzle to its reach in each frame."""
        self.nozzles = tuple(self.view.nozzles if glyphs is None else glyphs)
        self.sprays, self.spray_actors = [], []
        R = self.view.drum_radius
        for nz in self.nozzles:
            p, d = np.array(nz.position), np.array(nz.direction)
            al, ac = np.array(nz.along), np.array(nz.across)
            ring = [d + nz.tan_half[0] * math.cos(s) * al + nz.tan_half[1] * math.sin(s) * ac
                    for s in np.linspace(0.0, 2 * math.pi, 64, endpoint=False)]
            pts = np.vstack([p] + [p + r for r in ring])
            k = len(ring)
            cone = _poly(pts, polys=[(0, 1 + i, 1 + (i + 1) % k) for i in range(k)])
            rim = _poly(pts, lines=[tuple(range(1, k + 1)) + (1,)])
            surface = self._poly_actor(cone, (0.55, 0.85, 1.0))
            surface.GetProperty().SetOpacity(0.22)
            surface.GetProperty().LightingOff()
            edge = self._poly_actor(rim, (0.75, 0.92, 1.0))
            edge.GetProperty().SetLineWidth(2.0)
            edge.GetProperty().LightingOff()
            for a in (surface, edge):
                a.SetOrigin(*p)
            radius = max(0.02 * R, 1.0e-3)
            barrel = vtkCylinderSource()                 # axis y, centred: turned onto -d behind p
            barrel.SetRadius(radius)
            barrel.SetHeight(4 * radius)
            barrel.SetResolution(24)
            b = self._actor(barrel, (0.92, 0.62, 0.25))
            e2 = np.cross(al, d)                          # (al, d, e2) right-handed: y -> d
            m = vtkMatrix4x4()
            for row in range(3):
                for col, v in enumerate((al, d, e2, p - 2 * radius * d)):
                    m.SetElement(row, col, float(v[row]))
            b.SetUserMatrix(m)
            self.sprays.append((nz, surface, edge))
            self.spray_actors.append((surface, edge, b))

    def _poly_actor(self, poly, color):
        m = vtkPolyDataMapper()
        m.SetInputData(poly)
        a = vtkActor()
        a.SetMapper(m)
        a.GetProperty().SetColor(*color)
        self.ren.AddActor(a)
        return a

    def _build_annotations(self):
        bar = vtkScalarBarActor()
        bar.SetLookupTable(self.lut)
        bar.SetTitle("speed [m/s]")
        bar.SetNumberOfLabels(5)
        bar.SetLabelFormat("%.3g")
        bar.SetOrientationToVertical()
        bar.SetPosition(0.87, 0.12)
        bar.SetWidth(0.11)
        bar.SetHeight(0.76)
        bar.UnconstrainedFontSizeOn()
        for tp in (bar.GetTitleTextProperty(), bar.GetLabelTextProperty()):
            tp.SetColor(0.9, 0.9, 0.9)
            tp.SetFontSize(13)
            tp.ItalicOff()
            tp.BoldOff()
            tp.ShadowOff()
        self.ren.AddViewProp(bar)
        self.bar = bar
        self.text = vtkTextActor()
        self.text.GetTextProperty().SetFontSize(15)
        self.text.GetTextProperty().SetColor(0.9, 0.9, 0.9)
        self.text.SetPosition(10, 10)
        self.ren.AddViewProp(self.text)

    def _actor(self, source, color):
        m = vtkPolyDataMapper()
        m.SetInputConnection(source.GetOutputPort())
        a = vtkActor()
        a.SetMapper(m)
        a.GetProperty().SetColor(*color)
        self.ren.AddActor(a)
        return a

    # ------------------------------------------------------------------ view
    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.win.GetSize())

    def resize(self, width: int, height: int) -> None:
        self.win.SetSize(max(16, int(width)), max(16, int(height)))

    def set_camera(self, azimuth: float | None = None, elevation: float | None = None,
                   zoom: float | None = None) -> None:
        """Orbit angles [deg] about the drum centre and a zoom factor (1 = drum fits)."""
        if azimuth is not None:
            self.azimuth = float(azimuth)
        if elevation is not None:
            self.elevation = max(-89.0, min(89.0, float(elevation)))
        if zoom is not None:
            self.zoom = max(0.2, min(20.0, float(zoom)))

    def _place_camera(self):
        R, W = self.view.drum_radius, self.view.drum_width
        cam = self.ren.GetActiveCamera()
        cam.SetViewAngle(20.0)      # narrow: little perspective between the end walls
        w, h = self.size
        aspect = w / h if h else 1.0
        # the near rim (at y = W/2) fits the height, and the width left of the legend
        # (which takes the right ~15 %: 0.72 of the half-width stays free)
        dist = 1.06 * R / math.tan(math.radians(10.0)) / min(1.0, 0.72 * aspect) + W / 2
        cam.SetFocalPoint(0.0, 0.0, 0.0)
        cam.SetPosition(0.0, dist, 0.0)
        cam.SetViewUp(0.0, 0.0, 1.0)
        cam.Azimuth(self.azimuth)
        cam.Elevation(self.elevation)
        cam.OrthogonalizeViewUp()
        cam.Zoom(self.zoom)
        self.ren.ResetCameraClippingRange()

    # ------------------------------------------------------------------ drawing
    def render(self, position, orientation, speed, drum_angle: float = 0.0, *,
               speed_range: tuple | None = None, surface=None, label: str = "",
               coating=None, colour_by: str = "speed", nozzles=None) -> np.ndarray:
        """Draw one frame.

        Parameters
        ----------
        position : (N, 3) array [m]
        orientation : (N, 4) array
            Unit quaternions (w, x, y, z), body -> world.
        speed : (N,) array [m/s]
            Colours the particles.
        drum_angle : float [rad]
            How far the drum has turned about +y (turns the end-wall marks and the mesh
            walls that move with the drum).
        speed_range : (vmin, vmax), optional
            The colour scale; default 0 to the frame's largest speed.
        surface : ((x0, z0), (x1, z1)), optional
            The free-surface chord to draw (from the analysis), or None.
        label : str
            Text in the lower-left corner (e.g. the time).
        coating : (N,) array [kg], optional
            Coating mass per particle (``frame["coating_mass"]``); needed for
            ``colour_by="coating"``.
        colour_by : "speed" | "coating"
            Colour by speed on ``speed_range``, or by coating as a share of the frame's mean
            on COATING_RANGE.  ``particle_colours`` keeps the (N, 3) colours drawn.
        nozzles : sequence of NozzleGlyph, optional
            The guns as placed now (:meth:`set_nozzles`); default: as they were.

        Returns
        -------
        numpy.ndarray
            (height, width, 3) uint8, top row first.
        """
        pos = np.ascontiguousarray(position, dtype=np.float64).reshape(-1, 3)
        quat = np.ascontiguousarray(orientation, dtype=np.float64).reshape(-1, 4)
        spd = np.ascontiguousarray(speed, dtype=np.float64).reshape(-1)
        if not (len(pos) == len(quat) == len(spd)):
            raise ValueError(f"position, orientation and speed differ in length "
                             f"({len(pos)}, {len(quat)}, {len(spd)})")
        pts = vtkPoints()
        pts.SetData(numpy_to_vtk(pos, deep=True))
        self.points = vtkPolyData()
        self.points.SetPoints(pts)
        q = numpy_to_vtk(quat, deep=True)
        q.SetName("orientation")
        self.points.GetPointData().AddArray(q)
        if colour_by == "coating":
            if coating is None:
                raise ValueError('colour_by="coating" needs the coating mass of each particle')
            share = coating_share(coating)
            if len(share) != len(pos):
                raise ValueError(f"coating has {len(share)} values for {len(pos)} particles")
            s, lut = numpy_to_vtk(share, deep=True), self.coating_lut
            s.SetName("coating / mean")
            self.bar.SetTitle("coating\n/ mean")
        elif colour_by == "speed":
            s, lut = numpy_to_vtk(spd, deep=True), self.lut
            s.SetName("speed")
            self.bar.SetTitle("speed [m/s]")
            if speed_range is None:
                top = float(spd.max()) if len(spd) and np.isfinite(spd).all() else 1.0
                speed_range = (0.0, top if top > 0 else 1.0)
            self.lut.SetTableRange(float(speed_range[0]), float(speed_range[1]))
        else:
            raise ValueError(f'colour_by = {colour_by!r}: "speed" or "coating"')
        self.points.GetPointData().SetScalars(s)
        self.glyphs.SetInputData(self.points)
        self.glyphs.SetLookupTable(lut)
        self.bar.SetLookupTable(lut)
        self.particle_colours = (vtk_to_numpy(lut.MapScalars(s, 0, -1))[:, :3].copy() if len(pos)
                                 else np.zeros((0, 3), np.uint8))
        if nozzles is not None:
            self.set_nozzles(nozzles)
        for nz, surface_actor, edge in self.sprays:
            reach = spray_reach(nz, pos, self.view.drum_radius, self.view.drum_width)
            for a in (surface_actor, edge):
                a.SetScale(reach, reach, reach)
        for m in self.marks:
            m.SetOrientation(0.0, 0.0, 0.0)
            m.RotateY(math.degrees(drum_angle))
        self._turn_meshes(drum_angle)
        if surface is not None:
            (x0, z0), (x1, z1) = surface
            y = self.view.drum_width / 2
            self.surface_line.SetPoint1(float(x0), y, float(z0))
            self.surface_line.SetPoint2(float(x1), y, float(z1))
            self.surface_actor.VisibilityOn()
        else:
            self.surface_actor.VisibilityOff()
        self.text.SetInput(label)
        self._place_camera()
        self.win.Render()
        self._grab.Modified()
        self._grab.Update()
        out = self._grab.GetOutput()
        w, h, _ = out.GetDimensions()
        img = vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)[::-1, :, :3]
        return np.ascontiguousarray(img)

    def close(self) -> None:
        self.win.Finalize()


def save_png(image: np.ndarray, path) -> None:
    """Write an (H, W, 3) uint8 image as PNG (VTK's writer: no extra dependency)."""
    img = np.ascontiguousarray(image[::-1], dtype=np.uint8)
    h, w = img.shape[:2]
    data = vtkImageData()
    data.SetDimensions(w, h, 1)
    arr = numpy_to_vtk(img.reshape(-1, img.shape[2]), deep=True)
    data.GetPointData().SetScalars(arr)
    writer = vtkPNGWriter()
    writer.SetFileName(str(path))
    writer.SetInputData(data)
    writer.Write()


def render_run(path, frames_dir, every: int = 1, size=(960, 720), progress=None) -> list[str]:
    """Write every ``every``-th frame of an HDF5 run as ``frame_00000.png`` in ``frames_dir``.

    The colour scale is fixed for the whole run (0 to the 99th percentile of all speeds
    drawn), so that frames of a video compare.  Returns the paths written.
    """
    import h5py
    from pancoat.core.scene import load_scene

    os.makedirs(frames_dir, exist_ok=True)
    with h5py.File(path, "r") as f:
        scene = load_scene(f.attrs["scene"])
        view = DrumView.for_scene(scene)
        fr = f["frames"]
        idx = list(range(0, fr["time"].shape[0], max(1, int(every))))
        if not idx:
            return []
        vel = fr["velocity"]
        top = max(float(np.percentile(np.linalg.norm(vel[i], axis=1), 99)) if vel.shape[1] else 0.0
                  for i in idx)
        rng = (0.0, top if top > 0 else 1.0)
        renderer = DrumRenderer(view, size)
        written = []
        try:
            for k, i in enumerate(idx):
                img = renderer.render(fr["position"][i], fr["orientation"][i],
                                      np.linalg.norm(vel[i], axis=1), float(fr["drum_angle"][i]),
                                      speed_range=rng, label=f"t = {fr['time'][i]:.3f} s")
                out = os.path.join(frames_dir, f"frame_{k:05d}.png")
                save_png(img, out)
                written.append(out)
                if progress is not None:
                    progress(k + 1, len(idx))
        finally:
            renderer.close()
    return written
