# cython: language_level=3
"""Ray casting for the spray: the first surface each ray meets (particle, drum, floor).

A ray is ``o + t d`` (world frame, ``d`` normalised here, ``t`` in metres).  Each call of
:meth:`RayTracer.trace` sorts the particles' bounding balls into a uniform cell grid
(counting sort into buffers kept between calls) and walks every ray through it with the
3D DDA of Amanatides & Woo (1987, "A fast voxel traversal algorithm for ray tracing",
Eurographics '87), testing the particles listed in each visited cell: bounding ball
first, then the exact shape.  The walk stops at the first cell whose exit lies beyond
the nearest hit found, walls included (their hits are analytic and known before the
walk).  Each ray is independent, so the results do not depend on the thread count.

Exact shapes, body frame (symmetry axis z; the shapes of core/shapes.py):

* bi-convex tablet = band ball (centre 0, radius R1) ∩ upper-cap ball (centre (0,0,-Z),
  radius R2) ∩ lower-cap ball (centre (0,0,+Z)).  The chord of an intersection of convex
  sets is the intersection of their chords: entry = max of the three entries, exit = min
  of the exits, a hit iff entry <= exit and exit > 0; the surface entered is the ball
  whose entry is the largest.  A flat tablet replaces the cap balls by the slab
  |z| <= L1/2.
* sphere: one ball; capsule (convex): the union of the two end balls (0,0,+-l) and the
  finite cylinder rho <= r, |z| <= l, whose first hit is the smallest entry of the three.

Ray-ball roots use the cancellation-free pair t = q, c/q with q = -b - sign(b) sqrt(disc)
(Press et al., Numerical Recipes 3rd ed., Eq. 5.6.4) and the discriminant from the
perpendicular distance of the centre to the line rather than b^2 - c.

Target codes (``target`` output): particle index >= 0, or :data:`DRUM_WALL` (-1, the
cylinder x^2 + z^2 = R^2), :data:`END_WALL` (-2, the discs y = +-W/2), :data:`FLOOR`
(-3), :data:`MISSED` (-4).  Regions: 0 upper cap, 1 lower cap, 2 band (tablets);
0 for spheres; 0 upper hemisphere, 1 lower hemisphere, 2 cylinder (capsules).
"""
import numpy as np
cimport numpy as cnp

from libc.math cimport sqrt, floor, ceil, fabs, cbrt, INFINITY, NAN
from cython.parallel cimport prange, threadid

cnp.import_array()

cdef extern from *:
    """
    #ifdef _OPENMP
    #include <omp.h>
    static int pancoat_spray_openmp(void) { return 1; }
    #else
    static int pancoat_spray_openmp(void) { return 0; }
    #endif
    /* relative inflation of the bounding ball in the reject test (round-off of the band
       points, which lie on it) and, larger, of the balls sorted into the grid (round-off
       of the walk's cell boundaries: a hit point a few ulps outside its cell) */
    #define SPRAY_BOUND_MARGIN 1e-9
    #define SPRAY_GRID_MARGIN 1e-6
    /* cells per particle at most: a sparse cloud gets larger cells, not more of them */
    #define SPRAY_CELLS_PER_PARTICLE 8
    """
    int pancoat_spray_openmp() noexcept nogil
    double BOUND_MARGIN "SPRAY_BOUND_MARGIN"
    double GRID_MARGIN "SPRAY_GRID_MARGIN"
    int CELLS_PER_PARTICLE "SPRAY_CELLS_PER_PARTICLE"

#: target codes of :meth:`RayTracer.trace` for rays that hit no particle
DRUM_WALL = -1
END_WALL = -2
FLOOR = -3
MISSED = -4
#: region codes
UPPER_CAP = 0
LOWER_CAP = 1
BAND = 2
#: True when the module was compiled with OpenMP (``threads`` > 1 then runs in parallel)
OPENMP = bool(pancoat_spray_openmp())

cdef enum:
    KIND_SPHERE = 0
    KIND_TABLET = 1
    KIND_CAPSULE = 2

cdef enum:
    T_DRUM = -1
    T_END = -2
    T_FLOOR = -3
    T_MISSED = -4

cdef struct Shape:
    int kind
    int flat            # tablet with flat faces: caps are the slab |z| <= half_edge
    double radius       # sphere, capsule
    double half_segment # capsule l
    double R1, R2, Z, half_edge
    double bounding_radius

cdef struct Grid:
    double lo[3]
    double hi[3]        # lo + cells * h
    double h
    int cells[3]
    const int* start    # (ncells + 1) offsets into items
    const int* items    # particle indices per cell


# ---------------------------------------------------------------------------------
# exact intersections (body frame, |d| = 1)

cdef inline bint ball_chord(const double* o, const double* d, double cz, double r,
                            double* t_in, double* t_out) noexcept nogil:
    """Chord [t_in, t_out] of the ray with the ball centre (0,0,cz), radius r; False if
    the line misses it."""
    cdef double mx = o[0], my = o[1], mz = o[2] - cz
    cdef double b = mx * d[0] + my * d[1] + mz * d[2]
    cdef double px = mx - b * d[0], py = my - b * d[1], pz = mz - b * d[2]
    cdef double disc = r * r - (px * px + py * py + pz * pz)
    if disc < 0.0:
        return False
    cdef double h = sqrt(disc)
    cdef double m = sqrt(mx * mx + my * my + mz * mz)
    cdef double c = (m - r) * (m + r)          # product of the roots, |m|^2 - r^2
    cdef double q
    if b > 0.0:
        q = -b - h                               # the lower root, no cancellation
        t_in[0] = q
        t_out[0] = c / q
    else:
        q = -b + h                               # the upper root
        t_out[0] = q
        t_in[0] = c / q if q != 0.0 else 0.0
    return True


cdef inline bint cylinder_chord(const double* o, const double* d, double r,
                                double* t_in, double* t_out) noexcept nogil:
    """Chord of the ray with the infinite cylinder x^2 + y^2 <= r^2 (axis z)."""
    cdef double a = d[0] * d[0] + d[1] * d[1]
    cdef double rho2
    if a == 0.0:
        rho2 = o[0] * o[0] + o[1] * o[1]
        if rho2 > r * r:
            return False
        t_in[0] = -INFINITY
        t_out[0] = INFINITY
        return True
    # in the plane: unit direction e = d_xy / s, ray parameter u = s t
    cdef double s = sqrt(a)
    cdef double ex = d[0] / s, ey = d[1] / s
    cdef double b = o[0] * ex + o[1] * ey
    cdef double px = o[0] - b * ex, py = o[1] - b * ey
    cdef double disc = r * r - (px * px + py * py)
    if disc < 0.0:
        return False
    cdef double h = sqrt(disc)
    cdef double m = sqrt(o[0] * o[0] + o[1] * o[1])
    cdef double c = (m - r) * (m + r)
    cdef double q, u_in, u_out
    if b > 0.0:
        q = -b - h
        u_in = q
        u_out = c / q
    else:
        q = -b + h
        u_out = q
        u_in = c / q if q != 0.0 else 0.0
    t_in[0] = u_in / s
    t_out[0] = u_out / s
    return True


cdef inline bint slab_chord(const double* o, const double* d, double a,
                            double* t_in, double* t_out, int* entered) noexcept nogil:
    """Chord of the ray with the slab |z| <= a; ``entered`` = 0 through z = +a (coming
    down), 1 through z = -a."""
    cdef double t1, t2
    if d[2] == 0.0:
        if fabs(o[2]) > a:
            return False
        t_in[0] = -INFINITY
        t_out[0] = INFINITY
        entered[0] = 0 if o[2] >= 0.0 else 1
        return True
    t1 = (a - o[2]) / d[2]
    t2 = (-a - o[2]) / d[2]
    if d[2] < 0.0:
        t_in[0] = t1; t_out[0] = t2; entered[0] = 0
    else:
        t_in[0] = t2; t_out[0] = t1; entered[0] = 1
    return True


cdef inline int tablet_hit(const Shape* s, const double* o, const double* d,
                           double* t) noexcept nogil:
    """First hit of the ray with the tablet: its region (0/1/2) and t, or -1.  An origin
    inside the tablet is a hit at t = 0 (region of the last surface the line entered)."""
    cdef double entry, exit_, a_in, a_out
    cdef int region, side
    if not ball_chord(o, d, 0.0, s.R1, &entry, &exit_):
        return -1
    region = 2
    if s.flat:
        if not slab_chord(o, d, s.half_edge, &a_in, &a_out, &side):
            return -1
        if a_in > entry:
            entry = a_in; region = side
        if a_out < exit_:
            exit_ = a_out
    else:
        if not ball_chord(o, d, -s.Z, s.R2, &a_in, &a_out):     # upper cap ball
            return -1
        if a_in > entry:
            entry = a_in; region = 0
        if a_out < exit_:
            exit_ = a_out
        if not ball_chord(o, d, s.Z, s.R2, &a_in, &a_out):      # lower cap ball
            return -1
        if a_in > entry:
            entry = a_in; region = 1
        if a_out < exit_:
            exit_ = a_out
    if entry > exit_ or exit_ <= 0.0:
        return -1
    t[0] = entry if entry > 0.0 else 0.0
    return region


cdef inline int capsule_hit(const Shape* s, const double* o, const double* d,
                            double* t) noexcept nogil:
    """First hit with the capsule (union of the end balls and the finite cylinder): region
    by the hit point's z (0: z > l, 1: z < -l, 2: the cylinder), or -1."""
    cdef double best = INFINITY, ti, to, ci, co, zi, zo, z
    cdef bint inside = False
    cdef int side
    cdef double l = s.half_segment
    if ball_chord(o, d, l, s.radius, &ti, &to) and to > 0.0:
        if ti <= 0.0:
            inside = True
        elif ti < best:
            best = ti
    if ball_chord(o, d, -l, s.radius, &ti, &to) and to > 0.0:
        if ti <= 0.0:
            inside = True
        elif ti < best:
            best = ti
    if l > 0.0 and cylinder_chord(o, d, s.radius, &ci, &co) and slab_chord(o, d, l, &zi, &zo, &side):
        ti = ci if ci > zi else zi
        to = co if co < zo else zo
        if ti <= to and to > 0.0:
            if ti <= 0.0:
                inside = True
            elif ti < best:
                best = ti
    if inside:
        t[0] = 0.0
    elif best == INFINITY:
        return -1
    else:
        t[0] = best
    z = o[2] + t[0] * d[2]
    if z > l:
        return 0
    if z < -l:
        return 1
    return 2


cdef inline int shape_hit(const Shape* s, const double* o, const double* d, double* t) noexcept nogil:
    cdef double ti, to
    if s.kind == KIND_TABLET:
        return tablet_hit(s, o, d, t)
    if s.kind == KIND_CAPSULE:
        return capsule_hit(s, o, d, t)
    if not ball_chord(o, d, 0.0, s.radius, &ti, &to) or to <= 0.0:
        return -1
    t[0] = ti if ti > 0.0 else 0.0
    return 0


cdef inline int particle_hit(const Shape* s, const double* x, const double* qt,
                             const double* o, const double* d, double t_best,
                             double* t_hit, double* body_point) noexcept nogil:
    """Region of the first hit of the world ray with the particle at x, orientation qt
    (w, x, y, z; body -> world), if nearer than t_best; else -1.  The exact test runs in
    the body frame from the bounding-ball entry, so a distant origin costs no accuracy."""
    cdef double mx = x[0] - o[0], my = x[1] - o[1], mz = x[2] - o[2]   # centre - origin
    cdef double b = mx * d[0] + my * d[1] + mz * d[2]
    cdef double px = mx - b * d[0], py = my - b * d[1], pz = mz - b * d[2]
    cdef double rb = s.bounding_radius * (1.0 + BOUND_MARGIN)
    cdef double disc = rb * rb - (px * px + py * py + pz * pz)
    if disc < 0.0:
        return -1
    cdef double h = sqrt(disc)
    if b + h < 0.0 or b - h >= t_best:        # ball behind the origin, or beyond the best hit
        return -1
    cdef double t0 = b - h if b - h > 0.0 else 0.0
    # body frame: R^T (o + t0 d - x), R^T d, with R of the (normalised) quaternion
    cdef double w = qt[0], qx = qt[1], qy = qt[2], qz = qt[3]
    cdef double s2 = 2.0 / (w * w + qx * qx + qy * qy + qz * qz)
    cdef double r00 = 1.0 - s2 * (qy * qy + qz * qz), r01 = s2 * (qx * qy - w * qz), r02 = s2 * (qx * qz + w * qy)
    cdef double r10 = s2 * (qx * qy + w * qz), r11 = 1.0 - s2 * (qx * qx + qz * qz), r12 = s2 * (qy * qz - w * qx)
    cdef double r20 = s2 * (qx * qz - w * qy), r21 = s2 * (qy * qz + w * qx), r22 = 1.0 - s2 * (qx * qx + qy * qy)
    cdef double vx = t0 * d[0] - mx, vy = t0 * d[1] - my, vz = t0 * d[2] - mz
    cdef double ob[3]
    cdef double db[3]
    ob[0] = r00 * vx + r10 * vy + r20 * vz
    ob[1] = r01 * vx + r11 * vy + r21 * vz
    ob[2] = r02 * vx + r12 * vy + r22 * vz
    db[0] = r00 * d[0] + r10 * d[1] + r20 * d[2]
    db[1] = r01 * d[0] + r11 * d[1] + r21 * d[2]
    db[2] = r02 * d[0] + r12 * d[1] + r22 * d[2]
    cdef double tb
    cdef int region = shape_hit(s, ob, db, &tb)
    if region < 0 or t0 + tb >= t_best:
        return -1
    t_hit[0] = t0 + tb
    body_point[0] = ob[0] + tb * db[0]
    body_point[1] = ob[1] + tb * db[1]
    body_point[2] = ob[2] + tb * db[2]
    return region


# ---------------------------------------------------------------------------------
# walls

cdef inline int wall_hit(double R, double W, bint has_floor, const double* fp, const double* fn,
                         const double* o, const double* d, double* t_hit) noexcept nogil:
    """Nearest t > 0 on the drum's cylinder (|y| <= W/2), its end discs (x^2 + z^2 <= R^2)
    and the floor plane: the target code, or T_MISSED (t_hit = inf)."""
    cdef double best = INFINITY, a, s, ex, ez, b, px, pz, disc, hh, m, c, q, u1, u2, t, y, yw
    cdef int target = T_MISSED, k
    if R > 0.0:
        a = d[0] * d[0] + d[2] * d[2]
        if a > 0.0:
            s = sqrt(a)
            ex = d[0] / s; ez = d[2] / s
            b = o[0] * ex + o[2] * ez
            px = o[0] - b * ex; pz = o[2] - b * ez
            disc = R * R - (px * px + pz * pz)
            if disc >= 0.0:
                hh = sqrt(disc)
                m = sqrt(o[0] * o[0] + o[2] * o[2])
                c = (m - R) * (m + R)
                if b > 0.0:
                    q = -b - hh; u1 = q; u2 = c / q
                else:
                    q = -b + hh; u2 = q; u1 = c / q if q != 0.0 else 0.0
                for k in range(2):
                    t = (u1 if k == 0 else u2) / s
                    if t > 0.0 and t < best:
                        y = o[1] + t * d[1]
                        if fabs(y) <= 0.5 * W:
                            best = t; target = T_DRUM
                            break
        if d[1] != 0.0:
            for k in range(2):
                yw = 0.5 * W if k == 0 else -0.5 * W
                t = (yw - o[1]) / d[1]
                if t > 0.0 and t < best:
                    px = o[0] + t * d[0]; pz = o[2] + t * d[2]
                    if px * px + pz * pz <= R * R:
                        best = t; target = T_END
    if has_floor:
        a = d[0] * fn[0] + d[1] * fn[1] + d[2] * fn[2]
        if a != 0.0:
            t = ((fp[0] - o[0]) * fn[0] + (fp[1] - o[1]) * fn[1] + (fp[2] - o[2]) * fn[2]) / a
            if t > 0.0 and t < best:
                best = t; target = T_FLOOR
    t_hit[0] = best
    return target


# ---------------------------------------------------------------------------------
# grid walk

cdef inline int clampi(double v, int n) noexcept nogil:
    if v < 0.0:
        return 0
    if v >= n:
        return n - 1
    return <int>v


cdef int trace_one(const Shape* s, const Grid* g, const double* pos, const double* quat,
                   long long* mailbox, long long stamp,
                   double R, double W, bint has_floor, const double* fp, const double* fn,
                   const double* o, const double* d_in,
                   double* t_out, double* point, signed char* region_out) noexcept nogil:
    cdef double d[3]
    cdef double nrm = sqrt(d_in[0] * d_in[0] + d_in[1] * d_in[1] + d_in[2] * d_in[2])
    d[0] = d_in[0] / nrm; d[1] = d_in[1] / nrm; d[2] = d_in[2] / nrm
    cdef double best
    cdef int target = wall_hit(R, W, has_floor, fp, fn, o, d, &best)
    cdef int region = -1, r, a, e, p, axis
    cdef double t_enter = 0.0, t_exit = INFINITY, t1, t2, tc, cell_exit
    cdef double bp[3]
    cdef int idx[3]
    cdef int step[3]
    cdef double tmax[3]
    cdef int c
    if g.cells[0] > 0:
        # clip to the grid box (slabs)
        for a in range(3):
            if d[a] == 0.0:
                if o[a] < g.lo[a] or o[a] > g.hi[a]:
                    t_exit = -1.0
                    break
            else:
                t1 = (g.lo[a] - o[a]) / d[a]
                t2 = (g.hi[a] - o[a]) / d[a]
                if t1 > t2:
                    t1, t2 = t2, t1
                if t1 > t_enter:
                    t_enter = t1
                if t2 < t_exit:
                    t_exit = t2
        if t_enter <= t_exit and t_enter < best:
            for a in range(3):
                idx[a] = clampi(floor((o[a] + t_enter * d[a] - g.lo[a]) / g.h), g.cells[a])
                if d[a] > 0.0:
                    step[a] = 1
                    tmax[a] = (g.lo[a] + (idx[a] + 1) * g.h - o[a]) / d[a]
                elif d[a] < 0.0:
                    step[a] = -1
                    tmax[a] = (g.lo[a] + idx[a] * g.h - o[a]) / d[a]
                else:
                    step[a] = 0
                    tmax[a] = INFINITY
            while True:
                c = (idx[0] * g.cells[1] + idx[1]) * g.cells[2] + idx[2]
                for e in range(g.start[c], g.start[c + 1]):
                    p = g.items[e]
                    if mailbox[p] == stamp:         # listed in an earlier cell of this ray
                        continue
                    mailbox[p] = stamp
                    r = particle_hit(s, pos + 3 * p, quat + 4 * p, o, d, best, &tc, bp)
                    if r >= 0:
                        best = tc; target = p; region = r
                        point[0] = bp[0]; point[1] = bp[1]; point[2] = bp[2]
                axis = 0
                if tmax[1] < tmax[axis]:
                    axis = 1
                if tmax[2] < tmax[axis]:
                    axis = 2
                cell_exit = tmax[axis]
                if best <= cell_exit or cell_exit > t_exit:
                    break
                idx[axis] += step[axis]
                if idx[axis] < 0 or idx[axis] >= g.cells[axis]:
                    break
                # from the index, so that the boundaries do not drift along the walk
                if step[axis] > 0:
                    tmax[axis] = (g.lo[axis] + (idx[axis] + 1) * g.h - o[axis]) / d[axis]
                else:
                    tmax[axis] = (g.lo[axis] + idx[axis] * g.h - o[axis]) / d[axis]
    t_out[0] = best
    region_out[0] = region
    if target < 0:
        if target == T_MISSED:
            point[0] = NAN; point[1] = NAN; point[2] = NAN
        else:
            point[0] = o[0] + best * d[0]; point[1] = o[1] + best * d[1]; point[2] = o[2] + best * d[2]
    return target


# ---------------------------------------------------------------------------------
# Python side

cdef Shape make_shape(dict shape) except *:
    cdef Shape s
    kind = shape["kind"]
    s.kind = -1; s.flat = 0; s.radius = 0.0; s.half_segment = 0.0
    s.R1 = 0.0; s.R2 = 0.0; s.Z = 0.0; s.half_edge = 0.0
    if kind == "sphere":
        s.kind = KIND_SPHERE
        s.radius = float(shape["radius"])
        s.bounding_radius = float(shape.get("bounding_radius", s.radius))
    elif kind == "tablet":
        s.kind = KIND_TABLET
        s.R1 = float(shape["R1"]); s.half_edge = float(shape["half_edge"])
        s.flat = int(bool(shape["flat"]))
        if not s.flat:
            s.R2 = float(shape["R2"]); s.Z = float(shape["Z"])
        s.bounding_radius = float(shape.get("bounding_radius",
                                            max(s.R1, float(shape.get("half_center", 0.0)))))
    elif kind == "capsule":
        s.kind = KIND_CAPSULE
        s.radius = float(shape["radius"]); s.half_segment = float(shape["half_segment"])
        s.bounding_radius = float(shape.get("bounding_radius", s.radius + s.half_segment))
    else:
        raise ValueError(f"shape kind {kind!r}: allowed are 'sphere', 'tablet', 'capsule'")
    if not s.bounding_radius > 0.0:
        raise ValueError(f"shape {shape!r}: bounding_radius must be > 0")
    return s


def kernel_shape(geometry):
    """The ``shape`` dict of :class:`RayTracer` for a core/shapes.py ParticleShape.

    A multi-sphere tablet (core/multisphere.py ClumpShape) is traced as its exact tablet.
    """
    if getattr(geometry, "name", None) == "multisphere":
        geometry = geometry.tablet
    params = dict(geometry.kernel_params())
    params["kind"] = geometry.name
    params["bounding_radius"] = float(geometry.bounding_radius)
    return params


def intersect_one(dict shape, x, q, o, d):
    """First hit of one ray ``o + t d`` with one particle at ``x`` (3,), orientation
    ``q`` (w, x, y, z): ``(t, body_point (3,), region)`` or None.  For tests."""
    cdef Shape s = make_shape(shape)
    cdef double xb[3]
    cdef double qb[4]
    cdef double ob[3]
    cdef double db[3]
    cdef double bp[3]
    cdef double t, nrm
    cdef int i, r
    for i in range(3):
        xb[i] = float(x[i]); ob[i] = float(o[i]); db[i] = float(d[i])
    for i in range(4):
        qb[i] = float(q[i])
    nrm = sqrt(db[0] * db[0] + db[1] * db[1] + db[2] * db[2])
    for i in range(3):
        db[i] /= nrm
    r = particle_hit(&s, xb, qb, ob, db, INFINITY, &t, bp)
    if r < 0:
        return None
    return t, np.array([bp[0], bp[1], bp[2]]), r


cdef class RayTracer:
    """First hits of rays with N identical particles and the scene's walls.

    Parameters
    ----------
    n : int
        Number of particles (the arrays passed to :meth:`trace` have n rows).
    shape : dict
        ``{"kind": "sphere", "radius"}``, ``{"kind": "tablet", "R1", "R2", "Z",
        "half_edge", "rim_radius", "half_center", "flat"}`` or ``{"kind": "capsule",
        "radius", "half_segment"}`` [m], each with ``"bounding_radius"`` (computed when
        absent); :func:`kernel_shape` makes it from a ParticleShape.
    drum_radius, drum_width : float [m]
        The drum (cylinder x^2 + z^2 = R^2 closed by the discs y = +-W/2); radius 0: none.
    floor : (point (3,), normal (3,)) or None
        A plane [m]; any ray crossing it at t > 0 ends there.
    threads : int
        OpenMP threads of :meth:`trace` (1 without OpenMP); the results do not depend on it.
    """
    cdef Shape shape
    cdef public int n
    cdef public int threads
    cdef double drum_radius, drum_width
    cdef bint has_floor
    cdef double floor_point[3]
    cdef double floor_normal[3]
    cdef int max_cells
    cdef int[::1] cell_start
    cdef int[::1] cell_items
    cdef long long[:, ::1] mailbox
    cdef long long stamp
    cdef Grid grid
    cdef public tuple grid_shape       # cells per axis of the last call's grid
    cdef public double cell_size       # [m]
    cdef public long n_entries         # particle listings in the last call's grid

    def __init__(self, int n, dict shape, double drum_radius, double drum_width, floor=None,
                 int threads=1):
        if n < 0:
            raise ValueError("n must be >= 0")
        self.shape = make_shape(shape)
        self.n = n
        self.drum_radius = drum_radius
        self.drum_width = drum_width
        if drum_radius > 0.0 and not drum_width > 0.0:
            raise ValueError("a drum needs drum_width > 0")
        self.has_floor = floor is not None
        if floor is not None:
            p, nv = np.asarray(floor[0], float), np.asarray(floor[1], float)
            nv = nv / np.linalg.norm(nv)
            for i in range(3):
                self.floor_point[i] = p[i]; self.floor_normal[i] = nv[i]
        self.max_cells = max(CELLS_PER_PARTICLE * n, 64)
        self.cell_start = np.zeros(self.max_cells + 1, dtype=np.intc)
        self.cell_items = np.zeros(max(8 * n, 8), dtype=np.intc)
        self.stamp = 0
        self.grid.cells[0] = 0
        self.grid_shape = (0, 0, 0)
        self.cell_size = 0.0
        self.n_entries = 0
        self.set_threads(threads)

    def set_threads(self, int threads):
        """Use ``threads`` OpenMP threads (ignored without OpenMP)."""
        self.threads = max(1, threads) if OPENMP else 1
        self.mailbox = np.full((self.threads, max(self.n, 1)), -1, dtype=np.int64)

    cdef void build_grid(self, const double[:, ::1] position) except *:
        """Counting sort of the bounding balls (inflated by GRID_MARGIN) into a uniform
        grid over their box, cell edge 2 rb (larger if that would exceed max_cells)."""
        cdef int n = self.n, i, a, c, ix, iy, iz
        cdef int lo_i[3]
        cdef int hi_i[3]
        cdef double rb = self.shape.bounding_radius * (1.0 + GRID_MARGIN)
        cdef double lo[3]
        cdef double hi[3]
        cdef double h = 2.0 * self.shape.bounding_radius, ext
        cdef long long ncells, total
        cdef int* start
        cdef int* items
        if n == 0:
            self.grid.cells[0] = 0
            self.grid_shape = (0, 0, 0)
            self.n_entries = 0
            return
        with nogil:
            for a in range(3):
                lo[a] = INFINITY; hi[a] = -INFINITY
            for i in range(n):
                for a in range(3):
                    if position[i, a] < lo[a]:
                        lo[a] = position[i, a]
                    if position[i, a] > hi[a]:
                        hi[a] = position[i, a]
            for a in range(3):
                lo[a] -= rb; hi[a] += rb
            while True:
                ncells = 1
                for a in range(3):
                    self.grid.cells[a] = max(1, <int>ceil((hi[a] - lo[a]) / h))
                    ncells *= self.grid.cells[a]
                if ncells <= self.max_cells:
                    break
                h *= 1.0001 * cbrt(<double>ncells / self.max_cells)
            for a in range(3):
                self.grid.lo[a] = lo[a]
                self.grid.hi[a] = lo[a] + self.grid.cells[a] * h
            self.grid.h = h
            start = &self.cell_start[0]
            for c in range(<int>ncells + 1):
                start[c] = 0
            # count per cell (start[c] ends as the end offset of cell c after the prefix sum)
            total = 0
            for i in range(n):
                for a in range(3):
                    lo_i[a] = clampi(floor((position[i, a] - rb - lo[a]) / h), self.grid.cells[a])
                    hi_i[a] = clampi(floor((position[i, a] + rb - lo[a]) / h), self.grid.cells[a])
                for ix in range(lo_i[0], hi_i[0] + 1):
                    for iy in range(lo_i[1], hi_i[1] + 1):
                        for iz in range(lo_i[2], hi_i[2] + 1):
                            start[(ix * self.grid.cells[1] + iy) * self.grid.cells[2] + iz] += 1
                total += (hi_i[0] - lo_i[0] + 1) * (hi_i[1] - lo_i[1] + 1) * (hi_i[2] - lo_i[2] + 1)
            for c in range(1, <int>ncells):
                start[c] += start[c - 1]
            start[ncells] = <int>total
        if total > self.cell_items.shape[0]:
            self.cell_items = np.zeros(int(total * 1.25) + 8, dtype=np.intc)
        with nogil:
            start = &self.cell_start[0]
            items = &self.cell_items[0]
            for i in range(n):
                for a in range(3):
                    lo_i[a] = clampi(floor((position[i, a] - rb - lo[a]) / h), self.grid.cells[a])
                    hi_i[a] = clampi(floor((position[i, a] + rb - lo[a]) / h), self.grid.cells[a])
                for ix in range(lo_i[0], hi_i[0] + 1):
                    for iy in range(lo_i[1], hi_i[1] + 1):
                        for iz in range(lo_i[2], hi_i[2] + 1):
                            c = (ix * self.grid.cells[1] + iy) * self.grid.cells[2] + iz
                            start[c] -= 1
                            items[start[c]] = i
        self.grid.start = &self.cell_start[0]
        self.grid.items = &self.cell_items[0]
        self.grid_shape = (self.grid.cells[0], self.grid.cells[1], self.grid.cells[2])
        self.cell_size = h
        self.n_entries = total

    def trace(self, const double[:, ::1] position, const double[:, ::1] orientation,
              const double[:, ::1] origin, const double[:, ::1] direction,
              int[::1] target, double[::1] t_hit, double[:, ::1] body_point,
              signed char[::1] region):
        """First hit of each of K rays ``origin[k] + t direction[k]``.

        Parameters
        ----------
        position : (n, 3) float [m];  orientation : (n, 4) float, (w, x, y, z) body -> world
        origin, direction : (K, 3) float [m], world frame (directions normalised here)

        Outputs (filled)
        ----------------
        target : (K,) intc
            Particle index >= 0, or DRUM_WALL -1, END_WALL -2, FLOOR -3, MISSED -4.
        t_hit : (K,) float [m]
            Distance to the hit (0 for an origin inside a particle; inf when missed).
        body_point : (K, 3) float [m]
            Particle hits: the hit point in the particle's body frame, R(q)^T (p - x).
            Wall and floor hits: the world hit point.  Missed: NaN.
        region : (K,) int8
            Particle hits: 0 upper cap, 1 lower cap, 2 band (sphere 0; capsule 0 upper
            hemisphere, 1 lower, 2 cylinder); -1 otherwise.
        """
        cdef Py_ssize_t K = origin.shape[0], k
        if position.shape[0] != self.n or position.shape[1] != 3:
            raise ValueError(f"position must be ({self.n}, 3)")
        if orientation.shape[0] != self.n or orientation.shape[1] != 4:
            raise ValueError(f"orientation must be ({self.n}, 4)")
        if origin.shape[1] != 3 or direction.shape[0] != K or direction.shape[1] != 3:
            raise ValueError("origin and direction must both be (K, 3)")
        if target.shape[0] != K or t_hit.shape[0] != K or region.shape[0] != K \
                or body_point.shape[0] != K or body_point.shape[1] != 3:
            raise ValueError("target, t_hit, region must be (K,) and body_point (K, 3)")
        if K == 0:
            return
        self.build_grid(position)
        if self.mailbox.shape[1] < max(self.n, 1) or self.mailbox.shape[0] < self.threads:
            self.set_threads(self.threads)
        cdef const double* pos = &position[0, 0] if self.n > 0 else NULL
        cdef const double* quat = &orientation[0, 0] if self.n > 0 else NULL
        cdef long long* mb = &self.mailbox[0, 0]
        cdef Py_ssize_t mb_stride = self.mailbox.shape[1]
        cdef long long stamp0 = self.stamp
        cdef int nthreads = self.threads
        cdef Shape* s = &self.shape
        cdef Grid* g = &self.grid
        cdef double R = self.drum_radius, W = self.drum_width
        cdef bint has_floor = self.has_floor
        cdef double* fp = self.floor_point
        cdef double* fn = self.floor_normal
        self.stamp += K
        for k in prange(K, nogil=True, num_threads=nthreads, schedule="dynamic", chunksize=64):
            target[k] = trace_one(s, g, pos, quat, mb + threadid() * mb_stride, stamp0 + k,
                                  R, W, has_floor, fp, fn, &origin[k, 0], &direction[k, 0],
                                  &t_hit[k], &body_point[k, 0], &region[k])
