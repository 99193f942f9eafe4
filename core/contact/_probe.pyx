# cython: language_level=3
"""Python-callable probes of the narrow-phase kernels (vectorised over poses).

Orientations are unit quaternions (w, x, y, z), body->world, shape (M, 4); positions
(M, 3).  Every function returns a dict of numpy arrays named after the Contact fields
(plus ``hit``).  The tests check the kernels through them; the engine cimports
the kernels from _tablet.pxd / _sphere.pxd / _capsule.pxd / _triangle.pxd directly.
"""
import numpy as np
cimport numpy as cnp

from libc.math cimport sqrt
from pancoat.core.contact._types cimport *
cimport pancoat.core.contact._tablet as tk
cimport pancoat.core.contact._sphere as sk
cimport pancoat.core.contact._capsule as ck
cimport pancoat.core.contact._triangle as tri
cimport pancoat.core._laws as lw

cnp.import_array()

FEATURES = {"top_cap": FEAT_TOP_CAP, "band": FEAT_BAND, "bottom_cap": FEAT_BOTTOM_CAP,
            "top_rim": FEAT_TOP_RIM, "bottom_rim": FEAT_BOTTOM_RIM,
            "sphere": FEAT_SPHERE, "plane": FEAT_PLANE, "drum": FEAT_DRUM,
            "capsule": FEAT_CAPSULE, "triangle": FEAT_TRIANGLE}
#: the triangle kernels' `where`: the face, edge k (v_k - v_(k+1)) or vertex k
TRIANGLE_PARTS = {"face": TRI_FACE, "edge0": TRI_EDGE0, "edge1": TRI_EDGE1,
                  "edge2": TRI_EDGE2, "vert0": TRI_VERT0, "vert1": TRI_VERT1,
                  "vert2": TRI_VERT2}
PAIRS = {"patch_patch": PAIR_PATCH_PATCH, "rim_patch": PAIR_RIM_PATCH,
         "rim_rim": PAIR_RIM_RIM}


def tablet_shape(edge_thickness, center_thickness, diameter):
    """TabletShape fields (SI in, SI out) for L1 = edge, L2 = centre thickness, L3 = diameter:
    ``TabletGeometry(L1, L2, L3).kernel_params()`` (core/shapes.py, which validates the
    dimensions and raises ShapeError, a ValueError, for an invalid tablet)."""
    from pancoat.core.shapes import TabletGeometry
    return TabletGeometry(float(edge_thickness), float(center_thickness),
                          float(diameter)).kernel_params()


cdef TabletShape _shape(object d) except *:
    cdef TabletShape s
    s.R1 = d["R1"]; s.R2 = d["R2"]; s.Z = d["Z"]; s.rim_radius = d["rim_radius"]
    s.half_edge = d["half_edge"]; s.half_center = d["half_center"]
    s.cos_beta = d["cos_beta"]; s.sin_alpha = d["sin_alpha"]
    s.bounding_radius = d["bounding_radius"]; s.flat = d["flat"]
    tk.tablet_shape_finish(&s)
    return s


def quat_to_matrix(q):
    """(M,4) unit quaternions (w,x,y,z) -> (M,9) row-major body->world matrices."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    R = np.empty((len(q), 9))
    R[:, 0] = 1 - 2 * (y * y + z * z); R[:, 1] = 2 * (x * y - w * z); R[:, 2] = 2 * (x * z + w * y)
    R[:, 3] = 2 * (x * y + w * z); R[:, 4] = 1 - 2 * (x * x + z * z); R[:, 5] = 2 * (y * z - w * x)
    R[:, 6] = 2 * (x * z - w * y); R[:, 7] = 2 * (y * z + w * x); R[:, 8] = 1 - 2 * (x * x + y * y)
    return R


def _vec(a, M):
    return np.array(np.broadcast_to(np.asarray(a, dtype=np.float64), (M, 3)), order="C")


def _out(M):
    return {"hit": np.zeros(M, bool), "depth": np.zeros(M), "normal": np.zeros((M, 3)),
            "point": np.zeros((M, 3)), "radius_a": np.zeros(M), "radius_b": np.zeros(M),
            "feature_a": np.zeros(M, np.int32), "feature_b": np.zeros(M, np.int32),
            "pair_class": np.zeros(M, np.int32)}


cdef void _store(dict o, Py_ssize_t i, Contact* c, bint hit,
                 double[:] depth, double[:, :] normal, double[:, :] point,
                 double[:] ra, double[:] rb, int[:] fa, int[:] fb, int[:] pc,
                 cnp.uint8_t[:] hv) noexcept:
    hv[i] = hit
    depth[i] = c.depth
    normal[i, 0] = c.normal[0]; normal[i, 1] = c.normal[1]; normal[i, 2] = c.normal[2]
    point[i, 0] = c.point[0]; point[i, 1] = c.point[1]; point[i, 2] = c.point[2]
    ra[i] = c.radius_a; rb[i] = c.radius_b
    fa[i] = c.feature_a; fb[i] = c.feature_b; pc[i] = c.pair_class


cdef class _Sink:
    """Typed views on an output dict (avoids re-acquiring buffers per row)."""
    cdef dict o
    cdef double[:] depth
    cdef double[:, :] normal
    cdef double[:, :] point
    cdef double[:] ra
    cdef double[:] rb
    cdef int[:] fa
    cdef int[:] fb
    cdef int[:] pc
    cdef cnp.uint8_t[:] hv

    def __init__(self, Py_ssize_t M):
        self.o = _out(M)
        self.depth = self.o["depth"]; self.normal = self.o["normal"]
        self.point = self.o["point"]; self.ra = self.o["radius_a"]
        self.rb = self.o["radius_b"]; self.fa = self.o["feature_a"]
        self.fb = self.o["feature_b"]; self.pc = self.o["pair_class"]
        self.hv = self.o["hit"].view(np.uint8)

    cdef inline void put(self, Py_ssize_t i, Contact* c, bint hit) noexcept:
        _store(self.o, i, c, hit, self.depth, self.normal, self.point, self.ra, self.rb,
               self.fa, self.fb, self.pc, self.hv)


cdef inline void _clear(Contact* c) noexcept nogil:
    c.depth = 0.0
    c.normal[0] = 0.0; c.normal[1] = 0.0; c.normal[2] = 0.0
    c.point[0] = 0.0; c.point[1] = 0.0; c.point[2] = 0.0
    c.radius_a = 0.0; c.radius_b = 0.0
    c.feature_a = -1; c.feature_b = -1; c.pair_class = -1


def _pose_pairs(xa, qa, xb, qb):
    """Positions (M,3) and rotation matrices (M,9) of the two bodies of M pose pairs."""
    Ra = quat_to_matrix(qa); Rb = quat_to_matrix(qb)
    M = Ra.shape[0]
    return _vec(xa, M), Ra, _vec(xb, M), Rb


def tablet_tablet(shape, xa, qa, xb, qb, hint=None, double reject_gap=0.0):
    """Tablet A vs tablet B for M poses.  hint: (M,3) warm-start normals (zeros = none);
    the returned dict has "hint" = the hints written back by the kernel.  reject_gap > 0
    uses tablet_tablet_ex (exact -gap for pairs closer than reject_gap; inf = always)."""
    cdef TabletShape s = _shape(shape)
    XA_, RA_, XB_, RB_ = _pose_pairs(xa, qa, xb, qb)
    cdef Py_ssize_t M = RA_.shape[0], i
    cdef double[:, ::1] XA = XA_
    cdef double[:, ::1] XB = XB_
    cdef double[:, ::1] RA = RA_
    cdef double[:, ::1] RB = RB_
    H = np.zeros((M, 3)) if hint is None else np.array(_vec(hint, M))
    cdef double[:, ::1] HV = H
    cdef _Sink out = _Sink(M)
    cdef Contact c
    cdef bint hit
    for i in range(M):
        _clear(&c)
        if reject_gap > 0.0:
            hit = tk.tablet_tablet_ex(&s, &XA[i, 0], &RA[i, 0], &XB[i, 0], &RB[i, 0],
                                   &HV[i, 0], &c, reject_gap)
        else:
            hit = tk.tablet_tablet(&s, &XA[i, 0], &RA[i, 0], &XB[i, 0], &RB[i, 0],
                                &HV[i, 0], &c)
        out.put(i, &c, hit)
    out.o["hint"] = H
    return out.o


def tablet_tablet_sequence(shape, xa, qa, xb, qb):
    """One pair of tablets along M successive poses through the engine's kernel,
    tablet_tablet_cached, carrying the hint and the certificate from pose to pose as the
    engine does.  Besides the contact fields, "how" (M,) says how each pose was answered:
    0 full search, 1 the stored certificate, 2 a certificate renewed at that pose."""
    cdef TabletShape s = _shape(shape)
    XA_, RA_, XB_, RB_ = _pose_pairs(xa, qa, xb, qb)
    cdef Py_ssize_t M = RA_.shape[0], i
    cdef double[:, ::1] XA = XA_
    cdef double[:, ::1] XB = XB_
    cdef double[:, ::1] RA = RA_
    cdef double[:, ::1] RB = RB_
    cdef double hint[3]
    cdef double cert[tk.TT_CACHE]
    cdef double plb[tk.TT_PIECE_ROW]
    cdef _Sink out = _Sink(M)
    cdef Contact c
    cdef bint hit
    how_a = np.zeros(M, np.int8)
    cdef signed char[::1] how = how_a
    hint[0] = 0.0; hint[1] = 0.0; hint[2] = 0.0
    for i in range(tk.TT_CACHE):
        cert[i] = 0.0
    for i in range(M):
        _clear(&c)
        hit = tk.tablet_tablet_cached(&s, &XA[i, 0], &RA[i, 0], &XB[i, 0], &RB[i, 0],
                                      hint, cert, plb, &c)
        how[i] = <int>cert[11]
        out.put(i, &c, hit)
    out.o["how"] = how_a
    return out.o


def tablet_plane(shape, x, q, p0, nw):
    """Tablet vs the plane through p0 with unit normal nw (into the free side)."""
    cdef TabletShape s = _shape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] RR = R
    cdef double[:, ::1] P0 = _vec(p0, M)
    cdef double[:, ::1] NW = _vec(nw, M)
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, tk.tablet_plane(&s, &X[i, 0], &RR[i, 0], &P0[i, 0], &NW[i, 0], &c))
    return out.o


def tablet_drum(shape, x, q, double drum_radius, double reject_gap=0.0):
    """Tablet inside the drum (cylinder about world y).  reject_gap: see tablet_drum_ex."""
    cdef TabletShape s = _shape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] RR = R
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, tk.tablet_drum_ex(&s, &X[i, 0], &RR[i, 0], drum_radius, &c, reject_gap))
    return out.o


def tablet_support(shape, x, q, n):
    """Farthest tablet point in world direction n: returns (points (M,3), features (M,))."""
    cdef TabletShape s = _shape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] RR = R
    cdef double[:, ::1] N = _vec(n, M)
    P = np.zeros((M, 3))
    F = np.zeros(M, np.int32)
    cdef double[:, ::1] PV = P
    cdef int[:] FV = F
    cdef int f
    for i in range(M):
        tk.tablet_support(&s, &X[i, 0], &RR[i, 0], &N[i, 0], &PV[i, 0], &f)
        FV[i] = f
    return P, F


def sphere_sphere(ra, xa, rb, xb):
    XA0 = np.asarray(xa, dtype=np.float64).reshape(-1, 3)
    cdef Py_ssize_t M = XA0.shape[0], i
    cdef double[:, ::1] XA = _vec(XA0, M)
    cdef double[:, ::1] XB = _vec(xb, M)
    cdef double[::1] RAd = np.array(np.broadcast_to(np.asarray(ra, float), (M,)))
    cdef double[::1] RBd = np.array(np.broadcast_to(np.asarray(rb, float), (M,)))
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, sk.sphere_sphere(RAd[i], &XA[i, 0], RBd[i], &XB[i, 0], &c))
    return out.o


def sphere_plane(r, x, p0, nw):
    X0 = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    cdef Py_ssize_t M = X0.shape[0], i
    cdef double[:, ::1] X = _vec(X0, M)
    cdef double[:, ::1] P0 = _vec(p0, M)
    cdef double[:, ::1] NW = _vec(nw, M)
    cdef double[::1] Rd = np.array(np.broadcast_to(np.asarray(r, float), (M,)))
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, sk.sphere_plane(Rd[i], &X[i, 0], &P0[i, 0], &NW[i, 0], &c))
    return out.o


def sphere_drum(r, x, double drum_radius):
    X0 = np.asarray(x, dtype=np.float64).reshape(-1, 3)
    cdef Py_ssize_t M = X0.shape[0], i
    cdef double[:, ::1] X = _vec(X0, M)
    cdef double[::1] Rd = np.array(np.broadcast_to(np.asarray(r, float), (M,)))
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, sk.sphere_drum(Rd[i], &X[i, 0], drum_radius, &c))
    return out.o


def cube_root_unit(x):
    """The tangential law's cube root (core/_laws.pxd) on an array, for its test."""
    cdef double[::1] v = np.ascontiguousarray(x, dtype=float)
    out = np.empty(v.shape[0])
    cdef double[::1] o = out
    cdef Py_ssize_t i
    for i in range(v.shape[0]):
        o[i] = lw.cube_root_unit(v[i])
    return out


def _tt_piece_bounds(shape, xa, qa, xb, qb):
    """Diagnostic: for each pose, the touching search's features, its piece value v_W
    (nan if none), the 25 piece lower bounds LB[fa, fb] (M, 5, 5) of the whole-region
    chords, and the certificate's exact rim bounds rim_lb (M, 5, 5; _tt_rim_ball_lb for
    a rim against a patch, _tt_rim_rim_lb for two rims, nothing stopping it early; nan
    where neither feature is a rim) with their drift constants rim_K (M, 5, 5, 2) for
    A's and B's axis."""
    cdef TabletShape s = _shape(shape)
    XA_, RA_, XB_, RB_ = _pose_pairs(xa, qa, xb, qb)
    cdef Py_ssize_t M = RA_.shape[0], i
    cdef double[:, ::1] XA = XA_
    cdef double[:, ::1] XB = XB_
    cdef double[:, ::1] RA = RA_
    cdef double[:, ::1] RB = RB_
    cdef double hint[3]
    cdef double a[3]
    cdef double b[3]
    cdef double d[3]
    cdef double n[3]
    cdef double pa[3]
    cdef double pb[3]
    cdef double K[2]
    cdef double v, rq, rp
    cdef int ia, ib, k
    cdef Contact c
    LB = np.full((M, 5, 5), np.nan); V = np.full(M, np.nan); F = np.zeros((M, 2), int); D = np.zeros(M)
    RLB = np.full((M, 5, 5), np.nan); RK = np.full((M, 5, 5, 2), np.nan)
    rp = tk._tt_chord(&s, &rq)
    for i in range(M):
        _clear(&c)
        hint[0] = 0.0; hint[1] = 0.0; hint[2] = 0.0
        tk.tablet_tablet(&s, &XA[i, 0], &RA[i, 0], &XB[i, 0], &RB[i, 0], hint, &c)
        D[i] = c.depth
        F[i, 0] = c.feature_a; F[i, 1] = c.feature_b
        for k in range(3):
            a[k] = RA[i, 3 * k + 2]; b[k] = RB[i, 3 * k + 2]; d[k] = XB[i, k] - XA[i, k]
        if tk._tt_piece_value(&s, c.feature_a, c.feature_b, d, a, b, &v, n, pa, pb):
            V[i] = v
        for ia in range(5):
            for ib in range(5):
                LB[i, ia, ib] = tk._tt_piece_lb(&s, ia, ib, d, a, b, rp, rq, 1e300)
                if ia > FEAT_BOTTOM_CAP and ib > FEAT_BOTTOM_CAP:
                    RLB[i, ia, ib] = tk._tt_rim_rim_lb(&s, ia, ib, d, a, b, -1e300, 1e300, K)
                elif ia > FEAT_BOTTOM_CAP or ib > FEAT_BOTTOM_CAP:
                    RLB[i, ia, ib] = tk._tt_rim_ball_lb(&s, ia, ib, d, a, b, K)
                else:
                    continue
                RK[i, ia, ib, 0] = K[0]; RK[i, ia, ib, 1] = K[1]
    return dict(features=F, depth=D, value=V, lb=LB, rim_lb=RLB, rim_K=RK)



# ------------------------------------------------------------------ capsules
def capsule_shape(diameter, length):
    """CapsuleShape fields (SI) for a capsule of this diameter and overall length
    (cap to cap, length >= diameter; length == diameter is a sphere)."""
    from pancoat.core.shapes import CapsuleGeometry
    return CapsuleGeometry(float(diameter), float(length)).kernel_params()


cdef CapsuleShape _cshape(object d) except *:
    cdef CapsuleShape s
    s.radius = d["radius"]; s.half_segment = d["half_segment"]
    s.bounding_radius = d["bounding_radius"]
    return s


def capsule_capsule(shape, xa, qa, xb, qb):
    """Capsule A vs capsule B (same shape) for M pose pairs."""
    cdef CapsuleShape s = _cshape(shape)
    XA_, RA_, XB_, RB_ = _pose_pairs(xa, qa, xb, qb)
    cdef Py_ssize_t M = RA_.shape[0], i
    cdef double[:, ::1] XA = XA_
    cdef double[:, ::1] XB = XB_
    cdef double[:, ::1] RA = RA_
    cdef double[:, ::1] RB = RB_
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, ck.capsule_capsule(&s, &XA[i, 0], &RA[i, 0], &XB[i, 0], &RB[i, 0], &c))
    return out.o


def capsule_sphere(shape, xa, qa, sphere_radius, xb):
    """Capsule A vs sphere B of radius sphere_radius (scalar or (M,))."""
    cdef CapsuleShape s = _cshape(shape)
    R = quat_to_matrix(qa)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] XA = _vec(xa, M)
    cdef double[:, ::1] RA = R
    cdef double[:, ::1] XB = _vec(xb, M)
    cdef double[::1] RBd = np.array(np.broadcast_to(np.asarray(sphere_radius, float), (M,)))
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, ck.capsule_sphere(&s, &XA[i, 0], &RA[i, 0], RBd[i], &XB[i, 0], &c))
    return out.o


def capsule_tablet(cshape, xa, qa, tshape, xb, qb):
    """Capsule A vs tablet B for M pose pairs."""
    cdef CapsuleShape s = _cshape(cshape)
    cdef TabletShape t = _shape(tshape)
    XA_, RA_, XB_, RB_ = _pose_pairs(xa, qa, xb, qb)
    cdef Py_ssize_t M = RA_.shape[0], i
    cdef double[:, ::1] XA = XA_
    cdef double[:, ::1] XB = XB_
    cdef double[:, ::1] RA = RA_
    cdef double[:, ::1] RB = RB_
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, ck.capsule_tablet(&s, &XA[i, 0], &RA[i, 0], &t, &XB[i, 0], &RB[i, 0],
                                         &c))
    return out.o


def capsule_plane(shape, x, q, p0, nw):
    """Capsule vs the plane through p0 with unit normal nw (into the free side)."""
    cdef CapsuleShape s = _cshape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] RR = R
    cdef double[:, ::1] P0 = _vec(p0, M)
    cdef double[:, ::1] NW = _vec(nw, M)
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, ck.capsule_plane(&s, &X[i, 0], &RR[i, 0], &P0[i, 0], &NW[i, 0], &c))
    return out.o


def capsule_drum(shape, x, q, double drum_radius):
    """Capsule inside the drum (cylinder of radius drum_radius about world y)."""
    cdef CapsuleShape s = _cshape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = R.shape[0], i
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] RR = R
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, ck.capsule_drum(&s, &X[i, 0], &RR[i, 0], drum_radius, &c))
    return out.o


# ------------------------------------------------------------------ mesh triangles
def _triangles(v0, v1, v2, M):
    """Vertex arrays (M,3) and the unit normals unit((v1 - v0) x (v2 - v0)), (M,3)."""
    V0 = _vec(v0, M); V1 = _vec(v1, M); V2 = _vec(v2, M)
    cdef double[:, ::1] a = V0
    cdef double[:, ::1] b = V1
    cdef double[:, ::1] c = V2
    N_ = np.zeros((M, 3))
    cdef double[:, ::1] N = N_
    cdef double e0[3]
    cdef double e1[3]
    cdef double q
    cdef Py_ssize_t i
    cdef int k
    for i in range(M):
        for k in range(3):
            e0[k] = b[i, k] - a[i, k]
            e1[k] = c[i, k] - a[i, k]
        N[i, 0] = e0[1] * e1[2] - e0[2] * e1[1]
        N[i, 1] = e0[2] * e1[0] - e0[0] * e1[2]
        N[i, 2] = e0[0] * e1[1] - e0[1] * e1[0]
        q = sqrt(N[i, 0] * N[i, 0] + N[i, 1] * N[i, 1] + N[i, 2] * N[i, 2])
        if q > 0.0:
            N[i, 0] /= q; N[i, 1] /= q; N[i, 2] /= q
    return V0, V1, V2, N_


def _rows(*arrays):
    """M = the largest leading length among (M,3)-or-(3,) inputs."""
    return max(np.asarray(a, dtype=np.float64).reshape(-1, 3).shape[0] for a in arrays)


def sphere_triangle(r, x, v0, v1, v2, apart=False):
    """Sphere (radius r, scalar or (M,)) against the two-sided triangle v0 v1 v2 (each
    (M,3) or (3,)); the normal is unit((v1 - v0) x (v2 - v0)).  Besides the contact
    fields, "where" (M,) int32: TRIANGLE_PARTS (-1: rejected before classifying)."""
    cdef Py_ssize_t M = _rows(x, v0, v1, v2), i
    cdef double[:, ::1] X = _vec(x, M)
    V0_, V1_, V2_, N_ = _triangles(v0, v1, v2, M)
    cdef double[:, ::1] A = V0_
    cdef double[:, ::1] B = V1_
    cdef double[:, ::1] C = V2_
    cdef double[:, ::1] N = N_
    cdef double[::1] Rd = np.array(np.broadcast_to(np.asarray(r, float), (M,)))
    W = np.zeros(M, np.int32)
    cdef int[:] WV = W
    cdef int w
    cdef bint ap = bool(apart)
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, tri.sphere_triangle(Rd[i], &X[i, 0], &A[i, 0], &B[i, 0], &C[i, 0],
                                           &N[i, 0], &c, &w, ap))
        WV[i] = w
    out.o["where"] = W
    return out.o


def tablet_triangle(shape, x, q, v0, v1, v2, apart=False):
    """Tablet (shape dict of tablet_shape, centres x (M,3), quaternions q (M,4)) against
    the two-sided triangle v0 v1 v2 (each (M,3) or (3,)); the normal is
    unit((v1 - v0) x (v2 - v0)).  Besides the contact fields, "where" (M,) int32:
    TRIANGLE_PARTS (-1: rejected before classifying)."""
    cdef TabletShape s = _shape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = max(R.shape[0], _rows(x, v0, v1, v2)), i
    if R.shape[0] != M:
        R = np.array(np.broadcast_to(R, (M, 9)), order="C")
    cdef double[:, ::1] RR = R
    cdef double[:, ::1] X = _vec(x, M)
    V0_, V1_, V2_, N_ = _triangles(v0, v1, v2, M)
    cdef double[:, ::1] A = V0_
    cdef double[:, ::1] B = V1_
    cdef double[:, ::1] C = V2_
    cdef double[:, ::1] N = N_
    W = np.zeros(M, np.int32)
    cdef int[:] WV = W
    cdef int w
    cdef bint ap = bool(apart)
    cdef _Sink out = _Sink(M)
    cdef Contact c
    for i in range(M):
        _clear(&c)
        out.put(i, &c, tri.tablet_triangle(&s, &X[i, 0], &RR[i, 0], &A[i, 0], &B[i, 0],
                                           &C[i, 0], &N[i, 0], &c, &w, ap))
        WV[i] = w
    out.o["where"] = W
    return out.o


def tablet_sdf(shape, x, q, points):
    """Signed distance (negative inside) of world points (M,3) to the tablet at x, q
    (one pose or M), and the nearest surface points: returns (sdf (M,), surf (M,3))."""
    cdef TabletShape s = _shape(shape)
    R = quat_to_matrix(q)
    cdef Py_ssize_t M = max(R.shape[0], _rows(x, points)), i
    if R.shape[0] != M:
        R = np.array(np.broadcast_to(R, (M, 9)), order="C")
    cdef double[:, ::1] RR = R
    cdef double[:, ::1] X = _vec(x, M)
    cdef double[:, ::1] Q = _vec(points, M)
    D = np.zeros(M)
    S = np.zeros((M, 3))
    cdef double[::1] DV = D
    cdef double[:, ::1] SV = S
    for i in range(M):
        DV[i] = tri.tablet_sdf(&s, &X[i, 0], &RR[i, 0], &Q[i, 0], &SV[i, 0])
    return D, S
