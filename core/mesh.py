"""Triangle-mesh walls: ``[[mesh]]`` files and ``[drum.baffles]``, read and checked once.

A mesh wall is a set of triangles in the scene frame (origin at the drum centre, axis
along y).  A wall that moves with the drum is stored at drum angle 0, in the drum's
turning frame; a lab wall is fixed.  Files are read with numpy-stl (ASCII or binary
STL); the baffles of ``[drum.baffles]`` are generated here as closed triangle meshes, so
that both go through the same contact code (core/contact/_triangle.pxd).

What the loader refuses, each with the file and the fault (:class:`MeshError`, which
core/scene.py turns into a SceneError on the ``file`` key): an unreadable or empty file,
a degenerate triangle (zero area, or two equal vertices), a duplicate triangle,
inconsistent normals on a closed mesh (a shared edge traversed the same way by both its
triangles), and a mesh that lies outside the drum (most often a file in mm read as m).
Open surfaces (a pan mouth, a baffle plate) are valid.

Edges and corners: a shared edge whose two triangles are coplanar (within
``FLAT_EDGE_DEG``) is no contact feature of its own, and a vertex all of whose
triangles are coplanar is none either: a particle there touches the face, which gives
the same contact.  This is the active-edge treatment of LIGGGHTS's mesh walls (Kloss et
al. 2012, Prog. Comput. Fluid Dyn. 12, 140).  Every other edge and vertex is owned by
one of its triangles (the first), so that a contact on it is counted once.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np

#: a shared edge between triangles whose normals differ by less than this is flat:
#: no contact of its own (the faces on either side give the contact)
FLAT_EDGE_DEG = 0.5

#: relative to the mesh's size: vertices closer than this are one vertex; a triangle
#: with an area below (this x size)^2 is degenerate
WELD_TOLERANCE = 1e-9

#: a drum-frame mesh may reach this far beyond the drum radius (relative) before it is
#: refused as outside the drum
OUTSIDE_TOLERANCE = 0.02


class MeshError(ValueError):
    """A mesh that cannot be used; the text names the file and the fault."""


@dataclass(frozen=True, eq=False)
class Triangles:
    """Welded triangles: ``vertices`` (V, 3) [m] and ``faces`` (T, 3) vertex indices,
    wound so that each face's normal (v1 - v0) x (v2 - v0) is its ``normals`` row.

    Compared by content (a Scene holding one stays comparable)."""

    vertices: np.ndarray
    faces: np.ndarray
    digest: str = field(default="", repr=False)

    def __post_init__(self):
        v = np.ascontiguousarray(self.vertices, dtype=np.float64)
        f = np.ascontiguousarray(self.faces, dtype=np.int64)
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)
        h = hashlib.sha256(v.tobytes()); h.update(f.tobytes())
        object.__setattr__(self, "digest", h.hexdigest())

    def __eq__(self, other):
        return isinstance(other, Triangles) and other.digest == self.digest

    def __hash__(self):
        return hash(self.digest)

    def __repr__(self):
        return f"Triangles({len(self.faces)} triangles, {len(self.vertices)} vertices)"

    @property
    def corners(self) -> np.ndarray:
        """(T, 3, 3): each triangle's three vertices."""
        return self.vertices[self.faces]

    @property
    def normals(self) -> np.ndarray:
        """(T, 3) unit face normals."""
        c = self.corners
        n = np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    @property
    def areas(self) -> np.ndarray:
        c = self.corners
        return 0.5 * np.linalg.norm(np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]), axis=1)

    def transformed(self, scale=1.0, rotation=None, offset=(0.0, 0.0, 0.0)) -> "Triangles":
        """x -> R (scale x) + offset."""
        v = self.vertices * float(scale)
        if rotation is not None:
            v = v @ np.asarray(rotation, dtype=np.float64).T
        return Triangles(v + np.asarray(offset, dtype=np.float64), self.faces)

    def joined(self, other: "Triangles") -> "Triangles":
        return Triangles(np.vstack([self.vertices, other.vertices]),
                         np.vstack([self.faces, other.faces + len(self.vertices)]))


def rotation_matrix(axis, angle_deg) -> np.ndarray:
    """Rodrigues: the rotation by angle_deg about axis (any length > 0)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    t = math.radians(angle_deg)
    k = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(t) * k + (1.0 - math.cos(t)) * (k @ k)


# ------------------------------------------------------------------ reading
def weld(corners: np.ndarray, size: float | None = None) -> Triangles:
    """(T, 3, 3) triangle corners, as STL stores them, to shared vertices: corners
    within WELD_TOLERANCE x the mesh's size are one vertex."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 3, 3)
    pts = corners.reshape(-1, 3)
    if size is None:
        size = float(np.max(np.ptp(pts, axis=0))) if len(pts) else 1.0
    q = np.round(pts / (WELD_TOLERANCE * max(size, 1e-300))).astype(np.int64)
    _, first, inverse = np.unique(q, axis=0, return_index=True, return_inverse=True)
    return Triangles(pts[first], inverse.reshape(-1, 3))


def read_stl(path: str) -> Triangles:
    """An STL file (ASCII or binary) through numpy-stl, welded; MeshError when it
    cannot be read or holds no triangles."""
    import os
    name = os.path.basename(path)
    if not os.path.isfile(path):
        raise MeshError(f"{name}: no such file")
    try:
        from stl import mesh as stl_mesh
        m = stl_mesh.Mesh.from_file(path)
    except Exception as e:   # numpy-stl raises bare AssertionError/ValueError on bad files
        reason = str(e).strip() or type(e).__name__
        raise MeshError(f"{name}: not a readable STL file ({reason})") from None
    corners = np.asarray(m.vectors, dtype=np.float64)
    if corners.size == 0:
        raise MeshError(f"{name}: the file holds no triangles")
    if not np.all(np.isfinite(corners)):
        raise MeshError(f"{name}: the file holds non-finite coordinates")
    return weld(corners)


def write_stl(path: str, tri: Triangles, name: str = "pancoat") -> None:
    """Binary STL of the triangles (numpy-stl), normals from the winding."""
    from stl import mesh as stl_mesh
    m = stl_mesh.Mesh(np.zeros(len(tri.faces), dtype=stl_mesh.Mesh.dtype), name=name)
    m.vectors[:] = tri.corners
    m.update_normals()
    m.save(path)


# ------------------------------------------------------------------ checks
def _edges(faces: np.ndarray):
    """Directed edges (T*3, 2), their undirected keys and owning triangle."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    tri = np.concatenate([np.arange(len(faces))] * 3)
    slot = np.repeat(np.arange(3), len(faces))
    key = np.sort(e, axis=1)
    return e, key, tri, slot


def check(tri: Triangles, name: str) -> None:
    """Refuse a degenerate or duplicate triangle and a closed mesh with inconsistent
    normals (MeshError naming the file and the first offending triangles)."""
    f = tri.faces
    size = float(np.max(np.ptp(tri.vertices, axis=0)))
    same = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])
    small = tri.areas <= (WELD_TOLERANCE * size) ** 2 * 1e3
    bad = np.flatnonzero(same | small)
    if len(bad):
        k = int(bad[0])
        what = "two of its vertices are the same point" if same[k] else "its area is zero (collinear vertices)"
        raise MeshError(f"{name}: triangle {k} is degenerate: {what}"
                        + (f" ({len(bad)} such triangles)" if len(bad) > 1 else ""))
    key = np.sort(f, axis=1)
    _, first, inverse, counts = np.unique(key, axis=0, return_index=True, return_inverse=True,
                                          return_counts=True)
    if np.any(counts > 1):
        dup = np.flatnonzero(counts[inverse.ravel()] > 1)
        a = int(dup[0])
        b = int(next(j for j in dup if j != a and np.array_equal(key[j], key[a])))
        raise MeshError(f"{name}: triangles {a} and {b} are duplicates (the same three vertices)")
    e, ekey, etri, _ = _edges(f)
    _, einv, ecount = np.unique(ekey, axis=0, return_inverse=True, return_counts=True)
    einv = einv.ravel()
    if np.any(ecount > 2):
        k = int(np.flatnonzero(ecount[einv] > 2)[0])
        raise MeshError(f"{name}: an edge of triangle {int(etri[k])} is shared by {int(ecount[einv[k]])} "
                        "triangles (a mesh edge joins at most two)")
    if np.all(ecount == 2):
        # closed: the two triangles of every edge traverse it in opposite directions
        order = np.argsort(einv, kind="stable")
        pairs = order.reshape(-1, 2)
        d0, d1 = e[pairs[:, 0]], e[pairs[:, 1]]
        same_way = np.all(d0 == d1, axis=1)
        if np.any(same_way):
            k = int(np.flatnonzero(same_way)[0])
            raise MeshError(f"{name}: inconsistent normals on a closed mesh: triangles "
                            f"{int(etri[pairs[k, 0]])} and {int(etri[pairs[k, 1]])} traverse their shared "
                            "edge the same way (one of them faces the other way)")


def check_in_drum(tri: Triangles, name: str, radius: float, width: float, replaces: bool) -> None:
    """A drum-frame mesh must lie inside the drum (r <= R, |y| <= W/2, to
    OUTSIDE_TOLERANCE); a mesh that replaces the drum must also reach near its wall."""
    v = tri.vertices
    r = float(np.max(np.hypot(v[:, 0], v[:, 2])))
    y = float(np.max(np.abs(v[:, 1])))
    hint = "; is scale right? (a file in mm needs scale = 0.001)"
    if r > radius * (1.0 + OUTSIDE_TOLERANCE):
        raise MeshError(f"{name}: lies outside the drum: it reaches {r:.4g} m from the axis, the drum's "
                        f"radius is {radius:.4g} m{hint}")
    if y > 0.5 * width * (1.0 + OUTSIDE_TOLERANCE):
        raise MeshError(f"{name}: lies outside the drum: it reaches y = {y:.4g} m, the drum spans "
                        f"+-{0.5 * width:.4g} m{hint}")
    if replaces and r < 0.5 * radius:
        raise MeshError(f"{name}: with drum.walls = \"mesh\" the pan's meshes bound the bed, but this one "
                        f"reaches only {r:.4g} m from the axis against drum.diameter/2 = {radius:.4g} m{hint}")


# ------------------------------------------------------------------ features
@dataclass(frozen=True)
class Features:
    """Which edges and vertices of each triangle are contact features of their own.

    ``edge`` (T, 3) bool, edge k from corner k to corner k+1; ``vertex`` (T, 3) bool.
    A feature is active on exactly one triangle (its owner) and only where the surface
    bends there by more than FLAT_EDGE_DEG."""

    edge: np.ndarray
    vertex: np.ndarray
    edge_convex: np.ndarray   # (T, 3): active and bent outwards (or an open boundary)


def features(tri: Triangles) -> Features:
    f = tri.faces
    T = len(f)
    n = tri.normals
    cos_flat = math.cos(math.radians(FLAT_EDGE_DEG))
    e, key, etri, slot = _edges(f)
    _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    edge = np.zeros((T, 3), bool)
    convex = np.zeros((T, 3), bool)
    order = np.argsort(inv, kind="stable")
    starts = np.concatenate([[0], np.cumsum(count)])
    flat_tri_at_vertex = np.ones(len(tri.vertices), bool)
    for g in range(len(count)):
        members = order[starts[g]:starts[g + 1]]
        t0, s0 = int(etri[members[0]]), int(slot[members[0]])
        if len(members) == 1:
            edge[t0, s0] = True          # an open boundary: always a feature
            convex[t0, s0] = True
            flat_tri_at_vertex[f[t0, s0]] = False
            flat_tri_at_vertex[f[t0, (s0 + 1) % 3]] = False
            continue
        t1 = int(etri[members[1]])
        if float(n[t0] @ n[t1]) < cos_flat:
            edge[t0, s0] = True
            # convex when the other triangle's far vertex lies behind t0's plane
            far = [v for v in f[t1] if v not in f[t0]]
            d = float(n[t0] @ (tri.vertices[far[0]] - tri.vertices[f[t0, s0]])) if far else 0.0
            convex[t0, s0] = d < 0.0
            flat_tri_at_vertex[f[t0, s0]] = False
            flat_tri_at_vertex[f[t0, (s0 + 1) % 3]] = False
    vertex = np.zeros((T, 3), bool)
    owned = np.zeros(len(tri.vertices), bool)
    for t in range(T):
        for k in range(3):
            v = f[t, k]
            if not flat_tri_at_vertex[v] and not owned[v]:
                vertex[t, k] = True
                owned[v] = True
    return Features(edge, vertex, convex)


# ------------------------------------------------------------------ baffles
def baffles(count: int, drum_radius: float, height: float, length: float, thickness: float,
            phase_deg: float = 0.0, axial_offset: float = 0.0, profile: str = "plate",
            angle_deg: float = 0.0) -> Triangles:
    """``count`` baffles evenly round the drum wall, in the drum frame (at angle 0).

    Each is a closed prism from just outside the wall (so no gap opens at the wall) to
    ``height`` inside it: a plate (box) of ``thickness`` or a triangle whose base of
    ``thickness`` lies on the wall, ``length`` along the axis, centred at
    ``axial_offset``, turned by ``angle_deg`` about its radial line (plough baffles).
    The first stands at ``phase_deg`` from +x towards +z."""
    out = None
    r_out = drum_radius * 1.002 + 1e-4 * height    # a little beyond the wall
    r_in = drum_radius - height
    h = 0.5 * thickness
    L = 0.5 * length
    if profile == "plate":
        # cross-section corners (radial, tangential), then extruded along the axis
        section = [(r_out, -h), (r_in, -h), (r_in, h), (r_out, h)]
    else:
        section = [(r_out, -h), (r_in, 0.0), (r_out, h)]
    m = len(section)
    base = []
    for y in (-L, L):
        for r, t in section:
            base.append((r, y, t))       # local frame: x radial, y axial, z tangential
    base = np.array(base)
    faces = []
    # sides: quads between the two end sections, wound outwards
    for k in range(m):
        a, b = k, (k + 1) % m
        faces += [(a, b, m + b), (a, m + b, m + a)]
    # end caps: a fan from the first corner
    for k in range(1, m - 1):
        faces.append((0, k + 1, k))
        faces.append((m, m + k, m + k + 1))
    faces = np.array(faces)
    # orient outwards: the volume from the signed tetrahedra must be positive
    c = base[faces]
    vol = np.einsum("ij,ij->i", c[:, 0], np.cross(c[:, 1], c[:, 2])).sum()
    if vol < 0:
        faces = faces[:, ::-1]
    mid_r = 0.5 * (r_out + r_in)
    for i in range(count):
        phi = math.radians(phase_deg) + 2.0 * math.pi * i / count
        # plough angle: turn about the radial line through the baffle's middle
        local = base - np.array([mid_r, 0.0, 0.0])
        local = local @ rotation_matrix((1.0, 0.0, 0.0), angle_deg).T
        local = local + np.array([mid_r, 0.0, 0.0])
        # radial x -> (cos phi, 0, sin phi); tangential z -> (-sin phi, 0, cos phi)
        radial = np.array([math.cos(phi), 0.0, math.sin(phi)])
        tang = np.array([-math.sin(phi), 0.0, math.cos(phi)])
        world = (local[:, :1] * radial + local[:, 1:2] * np.array([0.0, 1.0, 0.0])
                 + local[:, 2:3] * tang) + np.array([0.0, axial_offset, 0.0])
        t = Triangles(world, faces)
        out = t if out is None else out.joined(t)
    return out


def cylinder(radius: float, width: float, sides: int = 60) -> Triangles:
    """A closed ``sides``-gon drum of ``radius`` (vertex radius) and ``width`` about y,
    normals inwards (towards the bed): 2 x sides wall triangles and 2 x sides end-cap
    triangles from a centre vertex (240 triangles for 60 sides)."""
    phi = 2.0 * math.pi * np.arange(sides) / sides
    ring = np.stack([radius * np.cos(phi), np.zeros(sides), radius * np.sin(phi)], axis=1)
    lo = ring + np.array([0.0, -0.5 * width, 0.0])
    hi = ring + np.array([0.0, 0.5 * width, 0.0])
    v = np.vstack([lo, hi, [[0.0, -0.5 * width, 0.0]], [[0.0, 0.5 * width, 0.0]]])
    c_lo, c_hi = 2 * sides, 2 * sides + 1
    faces = []
    for k in range(sides):
        a, b = k, (k + 1) % sides
        faces += [(a, b, sides + b), (a, sides + b, sides + a)]
        faces += [(c_lo, b, a), (c_hi, sides + a, sides + b)]
    tri = Triangles(v, np.array(faces))
    # inward normals: the wall's point towards the axis
    n = tri.normals[0]
    mid = tri.corners[0].mean(axis=0)
    if float(n @ mid) > 0:
        tri = Triangles(v, np.array(faces)[:, ::-1])
    return tri


# ------------------------------------------------------------------ a scene's walls
@dataclass(frozen=True)
class MeshWall:
    """One mesh wall as the engine takes it: triangles in the scene frame (a wall that
    turns with the drum at drum angle 0), and its own friction and restitution (None =
    the material's wall values)."""

    label: str
    triangles: Triangles
    turns: bool
    friction: float | None = None
    restitution: float | None = None


def scene_meshes(scene) -> tuple:
    """The scene's mesh walls: each [[mesh]], then the baffles of [drum.baffles]."""
    out = [MeshWall(m.label, m.triangles, m.moves_with == "drum", m.friction, m.restitution)
           for m in scene.meshes]
    drum = scene.drum
    b = None if drum is None else drum.baffles
    if b is not None:
        tri = baffles(b.count, drum.radius, b.height, drum.width if b.length is None else b.length,
                      b.thickness, b.phase_deg, b.axial_offset, b.profile, b.angle_deg)
        out.append(MeshWall(f"{b.count} baffles", tri, True, b.friction, b.restitution))
    return tuple(out)


def engine_arrays(walls, reach: float) -> dict:
    """The engine's arrays for these MeshWalls (core/_mesh.pxi): every triangle's corners,
    normal, corner ids (shared within a mesh), contact features and mesh; and the uniform
    grid of each frame (0: turning with the drum, 1: the lab), cells of at least
    ``reach`` (a body's bounding radius plus the skin), each listing the triangles whose
    bounding box meets it."""
    tri_v, tri_n, tri_f, feat, tri_mesh = [], [], [], [], []
    base = 0
    for m, w in enumerate(walls):
        t = w.triangles
        fe = features(t)
        tri_v.append(t.corners.reshape(-1, 9))
        tri_n.append(t.normals)
        tri_f.append(t.faces + base)
        bits = (fe.edge.astype(np.uint8) << np.array([0, 1, 2], np.uint8)).sum(axis=1) + \
               (fe.vertex.astype(np.uint8) << np.array([3, 4, 5], np.uint8)).sum(axis=1)
        feat.append(bits.astype(np.uint8))
        tri_mesh.append(np.full(len(t.faces), m, np.int32))
        base += len(t.vertices)
    tri_v = np.vstack(tri_v); tri_n = np.vstack(tri_n); tri_f = np.vstack(tri_f).astype(np.int32)
    feat = np.concatenate(feat); tri_mesh = np.concatenate(tri_mesh)
    turns = np.array([w.turns for w in walls], bool)
    corners = tri_v.reshape(-1, 3, 3)
    grids, starts, lists, cell_base = [], [], [], 0
    for g, frame_turns in enumerate((True, False)):
        ids = np.flatnonzero(turns[tri_mesh] == frame_turns)
        if len(ids) == 0:
            grids.append(dict(ncell=0, base=cell_base, cell=1.0, lo=(0.0, 0.0, 0.0), dim=(1, 1, 1)))
            continue
        c = corners[ids]
        tlo, thi = c.min(axis=1), c.max(axis=1)
        lo = tlo.min(axis=0) - 1e-9
        hi = thi.max(axis=0) + 1e-9
        cs = max(float(reach), 1e-12)
        dim = np.maximum(((hi - lo) / cs).astype(np.int64) + 1, 1)
        while np.prod(dim.astype(float)) > 4e6:     # a huge, sparse scene: coarser cells
            cs *= 1.5
            dim = np.maximum(((hi - lo) / cs).astype(np.int64) + 1, 1)
        a = np.floor((tlo - lo) / cs).astype(np.int64)
        b = np.minimum(np.floor((thi - lo) / cs).astype(np.int64), dim - 1)
        cells, owners = [], []
        for k, t in enumerate(ids):
            xs = np.arange(a[k, 0], b[k, 0] + 1)
            ys = np.arange(a[k, 1], b[k, 1] + 1)
            zs = np.arange(a[k, 2], b[k, 2] + 1)
            Z, Y, X = np.meshgrid(zs, ys, xs, indexing="ij")
            e = ((Z * dim[1] + Y) * dim[0] + X).ravel()
            cells.append(e); owners.append(np.full(len(e), t))
        cells = np.concatenate(cells); owners = np.concatenate(owners)
        order = np.lexsort((owners, cells))
        ncell = int(np.prod(dim))
        counts = np.bincount(cells, minlength=ncell)
        starts.append(counts)
        lists.append(owners[order])
        grids.append(dict(ncell=ncell, base=cell_base, cell=cs, lo=tuple(lo), dim=tuple(int(x) for x in dim)))
        cell_base += ncell
    counts = np.concatenate(starts) if starts else np.zeros(0, np.int64)
    g_start = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    g_tri = (np.concatenate(lists) if lists else np.zeros(1)).astype(np.int32)
    pts = corners[turns[tri_mesh]].reshape(-1, 3)
    rmax = float(np.max(np.hypot(pts[:, 0], pts[:, 2]))) if len(pts) else 0.0
    return dict(tri_v=tri_v, tri_n=tri_n, tri_f=tri_f, tri_feat=feat, tri_mesh=tri_mesh,
                turns=[bool(x) for x in turns], grids=grids, g_start=g_start,
                g_tri=g_tri if len(g_tri) else np.zeros(1, np.int32), rmax=rmax,
                flat_cos=math.cos(math.radians(FLAT_EDGE_DEG)))


def point_triangle_distance(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Distance from points p (M, 3) to one triangle tri (3, 3): the closest point by
    its Voronoi regions (Ericson, Real-Time Collision Detection, 5.1.5), vectorised."""
    a, b, c = tri
    ab, ac = b - a, c - a
    ap = p - a
    d1, d2 = ap @ ab, ap @ ac
    bp = p - b
    d3, d4 = bp @ ab, bp @ ac
    cp = p - c
    d5, d6 = cp @ ab, cp @ ac
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    q = np.empty_like(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = np.where(denom != 0, vb / denom, 0.0)
        w = np.where(denom != 0, vc / denom, 0.0)
        q[:] = a + v[:, None] * ab + w[:, None] * ac          # inside the face
        # edges
        e_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = np.where(d1 - d3 != 0, d1 / (d1 - d3), 0.0)
        q[e_ab] = a + t[e_ab, None] * ab
        e_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = np.where(d2 - d6 != 0, d2 / (d2 - d6), 0.0)
        q[e_ac] = a + t[e_ac, None] * ac
        e_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
        t = np.where((d4 - d3) + (d5 - d6) != 0, (d4 - d3) / ((d4 - d3) + (d5 - d6)), 0.0)
        q[e_bc] = b + t[e_bc, None] * (c - b)
    # corners last: they take precedence
    q[(d1 <= 0) & (d2 <= 0)] = a
    q[(d3 >= 0) & (d4 <= d3)] = b
    q[(d6 >= 0) & (d5 <= d6)] = c
    return np.linalg.norm(p - q, axis=1)


def winding_number(p: np.ndarray, tri: Triangles) -> np.ndarray:
    """Generalised winding number of points p about the triangles (van Oosterom &
    Strackee's solid angle, summed / 4 pi): about +-1 inside a closed mesh, 0 outside."""
    total = np.zeros(len(p))
    for a, b, c in tri.corners:
        A, B, C = a - p, b - p, c - p
        la, lb, lc = (np.linalg.norm(X, axis=1) for X in (A, B, C))
        num = np.einsum("ij,ij->i", A, np.cross(B, C))
        den = (la * lb * lc + np.einsum("ij,ij->i", A, B) * lc + np.einsum("ij,ij->i", A, C) * lb
               + np.einsum("ij,ij->i", B, C) * la)
        total += 2.0 * np.arctan2(num, den)
    return total / (4.0 * math.pi)


def clear_sites(sites: np.ndarray, walls, clearance: float, pan_walls: bool) -> np.ndarray:
    """Which start sites keep ``clearance`` from every mesh triangle; with ``pan_walls``
    (drum.walls = "mesh") also only those inside the meshes that turn with the drum."""
    keep = np.ones(len(sites), bool)
    for w in walls:
        for tri in w.triangles.corners:
            lo, hi = tri.min(axis=0) - clearance, tri.max(axis=0) + clearance
            near = np.flatnonzero(keep & np.all((sites >= lo) & (sites <= hi), axis=1))
            if len(near):
                keep[near[point_triangle_distance(sites[near], tri) < clearance]] = False
    if pan_walls:
        pan = [w.triangles for w in walls if w.turns]
        wn = sum(np.abs(winding_number(sites, t)) for t in pan)
        keep &= wn > 0.5
    return keep
