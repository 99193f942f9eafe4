# Narrow-phase kernels for spheres (same Contact conventions as _tablet.pxd):
# normal from A into B (into the wall), depth > 0 = overlap, point = midpoint of the two
# surface points, radius = sphere radius, 1e300 plane, -R_drum drum wall.
# Each kernel takes `apart`: 0 returns at once when the surfaces do not touch (depth set,
# the rest not), 1 fills the whole contact also then, with depth = -gap (the liquid
# bridges read the gap's geometry from the same formulas).
from libc.math cimport sqrt
from pancoat.core.contact._types cimport *


cdef inline bint sphere_sphere(double ra, const double* xa, double rb, const double* xb,
                               Contact* c, bint apart=0) noexcept nogil:
    cdef double d0 = xb[0] - xa[0]
    cdef double d1 = xb[1] - xa[1]
    cdef double d2 = xb[2] - xa[2]
    cdef double q = sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    cdef double depth = ra + rb - q
    cdef double iq, t
    c.depth = depth
    if depth <= 0.0 and not apart:
        return 0
    if q > 0.0:
        iq = 1.0 / q
        d0 *= iq; d1 *= iq; d2 *= iq
    else:
        d0 = 0.0; d1 = 0.0; d2 = 1.0
    t = ra - 0.5 * depth
    c.normal[0] = d0; c.normal[1] = d1; c.normal[2] = d2
    c.point[0] = xa[0] + t * d0
    c.point[1] = xa[1] + t * d1
    c.point[2] = xa[2] + t * d2
    c.radius_a = ra
    c.radius_b = rb
    c.feature_a = FEAT_SPHERE
    c.feature_b = FEAT_SPHERE
    c.pair_class = PAIR_PATCH_PATCH
    return depth > 0.0


cdef inline bint sphere_plane(double r, const double* x, const double* p0, const double* nw,
                              Contact* c, bint apart=0) noexcept nogil:
    """Plane through p0 with unit normal nw into the free side; normal = -nw."""
    cdef double h = (nw[0] * (x[0] - p0[0]) + nw[1] * (x[1] - p0[1])
                     + nw[2] * (x[2] - p0[2]))
    cdef double depth = r - h
    cdef double t
    c.depth = depth
    if depth <= 0.0 and not apart:
        return 0
    t = r - 0.5 * depth
    c.normal[0] = -nw[0]; c.normal[1] = -nw[1]; c.normal[2] = -nw[2]
    c.point[0] = x[0] - t * nw[0]
    c.point[1] = x[1] - t * nw[1]
    c.point[2] = x[2] - t * nw[2]
    c.radius_a = r
    c.radius_b = 1e300
    c.feature_a = FEAT_SPHERE
    c.feature_b = FEAT_PLANE
    c.pair_class = PAIR_PATCH_PATCH
    return depth > 0.0


cdef inline bint sphere_drum(double r, const double* x, double drum_radius,
                             Contact* c, bint apart=0) noexcept nogil:
    """Inside of the cylinder of radius drum_radius about the world y axis."""
    cdef double q = sqrt(x[0] * x[0] + x[2] * x[2])
    cdef double depth = q + r - drum_radius
    cdef double u0, u2, t
    c.depth = depth
    if depth <= 0.0 and not apart:
        return 0
    if q > 0.0:
        u0 = x[0] / q
        u2 = x[2] / q
    else:
        u0 = 1.0
        u2 = 0.0
    t = r - 0.5 * depth
    c.normal[0] = u0; c.normal[1] = 0.0; c.normal[2] = u2
    c.point[0] = x[0] + t * u0
    c.point[1] = x[1]
    c.point[2] = x[2] + t * u2
    c.radius_a = r
    c.radius_b = -drum_radius
    c.feature_a = FEAT_SPHERE
    c.feature_b = FEAT_DRUM
    c.pair_class = PAIR_PATCH_PATCH
    return depth > 0.0
