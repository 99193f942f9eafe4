# Narrow-phase kernels for capsules (spherocylinders), same Contact conventions as
# _tablet.pxd and _sphere.pxd: normal from A (the capsule) into B (into the wall),
# depth > 0 = overlap, point = midpoint of the two surface points, radius_a = r.
#
# A capsule is the segment S = {x + t a : |t| <= l} (a = body z in world, R[2], R[5], R[8])
# dilated by the ball of radius r, so every signed distance is  dist(S, B) - r  and every
# kernel reduces to closest points of the segment.  Each kernel returns touching
# (depth > 0) and always fills every Contact field: when apart, depth = -gap exactly (the
# liquid-bridge model reads the gap).
#
# Line contacts (a capsule lying on a plane, on a flat tablet face, in the drum or beside
# a parallel capsule): the segment's deepest point is not unique, so the contact point is
# the depth-weighted mean  (d0 p0 + d1 p1) / (d0 + d1)  of the contact points at the two
# ends of the contact line when both ends penetrate (the middle when they are equally
# deep, a restoring torque when tilted; at the single penetrating end otherwise).  Depth
# and normal are always those of the deepest point.
from libc.math cimport sqrt, fabs
from pancoat.core.contact._types cimport *
from pancoat.core.contact._tablet cimport _tb_pair_class, _tb_feat_radius


# ---------------------------------------------------------------- helpers
cdef inline double _cp_clamp(double v, double lo, double hi) noexcept nogil:
    return lo if v < lo else (hi if v > hi else v)


cdef inline void _cp_perp(const double* a, double* n) noexcept nogil:
    """A unit vector perpendicular to the unit vector a (deterministic: a x e_k with e_k
    the world axis least aligned with a)."""
    cdef double ax = fabs(a[0]), ay = fabs(a[1]), az = fabs(a[2]), q
    if ax <= ay and ax <= az:          # e_x
        n[0] = 0.0; n[1] = a[2]; n[2] = -a[1]
    elif ay <= az:                     # e_y
        n[0] = -a[2]; n[1] = 0.0; n[2] = a[0]
    else:                              # e_z
        n[0] = a[1]; n[1] = -a[0]; n[2] = 0.0
    q = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    n[0] /= q; n[1] /= q; n[2] /= q


cdef inline void _cp_fill(Contact* c, double depth, const double* n, const double* p,
                          double ra, double rb, int fb) noexcept nogil:
    c.depth = depth
    c.normal[0] = n[0]; c.normal[1] = n[1]; c.normal[2] = n[2]
    c.point[0] = p[0]; c.point[1] = p[1]; c.point[2] = p[2]
    c.radius_a = ra
    c.radius_b = rb
    c.feature_a = FEAT_CAPSULE
    c.feature_b = fb
    c.pair_class = _tb_pair_class(FEAT_CAPSULE, fb)


cdef inline double _cp_dir(const double* xa, const double* a, double s, const double* pb,
                          double* n) noexcept nogil:
    """Distance from pa = xa + s a to pb; n = unit(pb - pa) (left untouched when 0)."""
    cdef double v0 = pb[0] - xa[0] - s * a[0]
    cdef double v1 = pb[1] - xa[1] - s * a[1]
    cdef double v2 = pb[2] - xa[2] - s * a[2]
    cdef double q = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if q > 0.0:
        n[0] = v0 / q; n[1] = v1 / q; n[2] = v2 / q
    return q


cdef inline double _cp_end(const double* xa, const double* a, double sa, const double* xb,
                          const double* b, double tb, double r, const double* n0,
                          double* p) noexcept nogil:
    """Depth 2r - |pb - pa| of the pair pa = xa + sa a, pb = xb + tb b (two capsules of
    radius r) and, when it is > 0, its contact point into p (midway between the
    surfaces along unit(pb - pa), or along n0 when the two coincide)."""
    cdef double pbk[3]
    cdef double m[3]
    cdef double d
    cdef int k
    for k in range(3):
        pbk[k] = xb[k] + tb * b[k]
        m[k] = n0[k]
    d = 2.0 * r - _cp_dir(xa, a, sa, pbk, m)
    if d > 0.0:
        for k in range(3):
            p[k] = xa[k] + sa * a[k] + (r - 0.5 * d) * m[k]
    return d


# ---------------------------------------------------------------- capsule - capsule
cdef inline bint capsule_capsule(const CapsuleShape* s, const double* xa, const double* Ra,
                                 const double* xb, const double* Rb,
                                 Contact* c) noexcept nogil:
    """Two capsules of the same shape.  Depth and normal from the closest points of the
    two axis segments (Ericson, Real-Time Collision Detection §5.1.9, in centred
    parameters s, t in [-l, l]).  Contact point: let [lo, hi] be the overlap of B's
    projection onto A's axis; when it is not empty and the pairs (A at s, B nearest to
    it) at both its ends s = lo, hi penetrate (capsules side by side, parallel or
    nearly), the point is the depth-weighted mean of those two pairs' contact points:
    the overlap's middle when parallel, moving continuously toward the deeper end as
    they tilt; otherwise the midpoint of the exact closest points.
    Zero distance (crossing or coincident axes): normal unit(a x b), or when parallel a
    fixed perpendicular of a (_cp_perp); depth = 2r."""
    cdef double l = s.half_segment, r = s.radius
    cdef double a[3]
    cdef double b[3]
    cdef double d[3]
    cdef double n[3]
    cdef double m[3]
    cdef double p[3]
    cdef double pb[3]
    cdef double p0[3]
    cdef double e, da, db, den, sa, tb, q, depth, lo, hi, ae
    cdef double d0, d1, w
    cdef int k
    a[0] = Ra[2]; a[1] = Ra[5]; a[2] = Ra[8]
    b[0] = Rb[2]; b[1] = Rb[5]; b[2] = Rb[8]
    d[0] = xb[0] - xa[0]; d[1] = xb[1] - xa[1]; d[2] = xb[2] - xa[2]
    e = a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
    da = d[0] * a[0] + d[1] * a[1] + d[2] * a[2]
    db = d[0] * b[0] + d[1] * b[1] + d[2] * b[2]
    # minimise |d + t b - s a|^2 over the square: stationary point of the lines, then
    # clamp s, solve t, clamp t and re-solve s (Ericson's order)
    den = 1.0 - e * e
    if l > 0.0 and den > 1e-14:
        sa = _cp_clamp((da - e * db) / den, -l, l)
    else:
        sa = 0.0
    tb = sa * e - db
    if tb < -l:
        tb = -l
        sa = _cp_clamp(da - l * e, -l, l)
    elif tb > l:
        tb = l
        sa = _cp_clamp(da + l * e, -l, l)
    for k in range(3):
        pb[k] = xb[k] + tb * b[k]
    n[0] = 0.0; n[1] = 0.0; n[2] = 0.0
    q = _cp_dir(xa, a, sa, pb, n)
    if q == 0.0:
        m[0] = a[1] * b[2] - a[2] * b[1]
        m[1] = a[2] * b[0] - a[0] * b[2]
        m[2] = a[0] * b[1] - a[1] * b[0]
        w = sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
        if w > 1e-9:
            n[0] = m[0] / w; n[1] = m[1] / w; n[2] = m[2] / w
        else:
            _cp_perp(a, n)
    depth = 2.0 * r - q
    for k in range(3):
        p[k] = xa[k] + sa * a[k] + (r - 0.5 * depth) * n[k]
    # line contact: overlap [lo, hi] of B's projection onto A's axis, both ends deep
    ae = l * fabs(e)
    lo = da - ae if da - ae > -l else -l
    hi = da + ae if da + ae < l else l
    if depth > 0.0 and hi > lo:
        d0 = _cp_end(xa, a, lo, xb, b, _cp_clamp(lo * e - db, -l, l), r, n, p0)
        if d0 > 0.0:
            d1 = _cp_end(xa, a, hi, xb, b, _cp_clamp(hi * e - db, -l, l), r, n, pb)
            if d1 > 0.0:
                w = 1.0 / (d0 + d1)
                for k in range(3):
                    p[k] = (d0 * p0[k] + d1 * pb[k]) * w
    _cp_fill(c, depth, n, p, r, r, FEAT_CAPSULE)
    return depth > 0.0


# ---------------------------------------------------------------- capsule - sphere
cdef inline bint capsule_sphere(const CapsuleShape* s, const double* xa, const double* Ra,
                                double rb, const double* xb, Contact* c) noexcept nogil:
    """Capsule A vs sphere B (radius rb): nearest point of the axis segment to xb."""
    cdef double l = s.half_segment, r = s.radius
    cdef double a[3]
    cdef double n[3]
    cdef double p[3]
    cdef double t, q, depth
    cdef int k
    a[0] = Ra[2]; a[1] = Ra[5]; a[2] = Ra[8]
    t = _cp_clamp((xb[0] - xa[0]) * a[0] + (xb[1] - xa[1]) * a[1] + (xb[2] - xa[2]) * a[2],
                  -l, l)
    n[0] = 0.0; n[1] = 0.0; n[2] = 0.0
    q = _cp_dir(xa, a, t, xb, n)
    if q == 0.0:
        _cp_perp(a, n)
    depth = r + rb - q
    for k in range(3):
        p[k] = xa[k] + t * a[k] + (r - 0.5 * depth) * n[k]
    _cp_fill(c, depth, n, p, r, rb, FEAT_SPHERE)
    return depth > 0.0


# ---------------------------------------------------------------- capsule - walls
cdef inline bint capsule_plane(const CapsuleShape* s, const double* x, const double* R,
                               const double* p0, const double* nw,
                               Contact* c) noexcept nogil:
    """Plane through p0 with unit normal nw into the free side; normal = -nw.
    depth = r - min over the two segment ends of their height; line-contact point rule
    (depth-weighted mean of the two ends' contact points when both penetrate)."""
    cdef double l = s.half_segment, r = s.radius
    cdef double n[3]
    cdef double p[3]
    cdef double h, ha, d0, d1, depth, t, w, u0, u1, off
    cdef int k
    h = nw[0] * (x[0] - p0[0]) + nw[1] * (x[1] - p0[1]) + nw[2] * (x[2] - p0[2])
    ha = l * (nw[0] * R[2] + nw[1] * R[5] + nw[2] * R[8])
    d0 = r - (h - ha)              # end x - l a
    d1 = r - (h + ha)              # end x + l a
    n[0] = -nw[0]; n[1] = -nw[1]; n[2] = -nw[2]
    if d0 > 0.0 and d1 > 0.0:
        w = 1.0 / (d0 + d1)
        u0 = d0 * w; u1 = d1 * w
        t = l * (u1 - u0)
        # each end's point is end_i - (r - d_i/2) nw: the weighted mean of the offsets
        off = r - 0.5 * (u0 * d0 + u1 * d1)
    else:
        t = -l if d0 >= d1 else l
        off = r - 0.5 * (d0 if d0 >= d1 else d1)
    for k in range(3):
        p[k] = x[k] + t * R[3 * k + 2] - off * nw[k]
    depth = d0 if d0 >= d1 else d1
    _cp_fill(c, depth, n, p, r, 1e300, FEAT_PLANE)
    return depth > 0.0


cdef inline bint capsule_drum(const CapsuleShape* s, const double* x, const double* R,
                              double drum_radius, Contact* c) noexcept nogil:
    """Inside the cylinder of radius drum_radius about the world y axis.  The distance
    from the axis is convex along the segment, so the deepest point is at an end:
    depth = rho_end + r - R_drum, normal = (x, 0, z)/rho there; line-contact point rule."""
    cdef double l = s.half_segment, r = s.radius
    cdef double e0[3]
    cdef double e1[3]
    cdef double u0[3]
    cdef double u1[3]
    cdef double p[3]
    cdef double rho0, rho1, d0, d1, w
    cdef int k
    for k in range(3):
        e0[k] = x[k] - l * R[3 * k + 2]
        e1[k] = x[k] + l * R[3 * k + 2]
    rho0 = sqrt(e0[0] * e0[0] + e0[2] * e0[2])
    rho1 = sqrt(e1[0] * e1[0] + e1[2] * e1[2])
    u0[1] = 0.0; u1[1] = 0.0
    if rho0 > 0.0:
        u0[0] = e0[0] / rho0; u0[2] = e0[2] / rho0
    else:
        u0[0] = 1.0; u0[2] = 0.0
    if rho1 > 0.0:
        u1[0] = e1[0] / rho1; u1[2] = e1[2] / rho1
    else:
        u1[0] = 1.0; u1[2] = 0.0
    d0 = rho0 + r - drum_radius
    d1 = rho1 + r - drum_radius
    if d0 > 0.0 and d1 > 0.0:
        w = 1.0 / (d0 + d1)
        for k in range(3):
            p[k] = (d0 * (e0[k] + (r - 0.5 * d0) * u0[k])
                    + d1 * (e1[k] + (r - 0.5 * d1) * u1[k])) * w
    elif d0 >= d1:
        for k in range(3):
            p[k] = e0[k] + (r - 0.5 * d0) * u0[k]
    else:
        for k in range(3):
            p[k] = e1[k] + (r - 0.5 * d1) * u1[k]
    if d0 >= d1:
        _cp_fill(c, d0, u0, p, r, -drum_radius, FEAT_DRUM)
        return d0 > 0.0
    _cp_fill(c, d1, u1, p, r, -drum_radius, FEAT_DRUM)
    return d1 > 0.0


# ---------------------------------------------------------------- capsule - tablet
cdef inline double _cp_tablet_sdf(const TabletShape* t, const double* p, double* g,
                                  int* feat) noexcept nogil:
    """Signed distance of the body-frame point p to the tablet (docs/physics.md §1-2:
    band sphere R1 about 0 cut by the cap spheres R2 about (0,0,-+Z), or by the planes
    z = +-half_edge when flat); g = its outward unit gradient (the direction from the
    nearest surface point to p), feat = the FEAT_* carrying that surface point.
    Outside: the nearest of the candidates (projection onto each sphere piece kept if it
    lies on that piece, nearest points of the two rim circles).  Inside: the distance to
    the complement of an intersection is the smallest of the distances to the
    complements of its pieces, so sdf = max over pieces of (|p - c_i| - R_i)."""
    cdef double he = t.half_edge, rr = t.rim_radius
    cdef double rho = sqrt(p[0] * p[0] + p[1] * p[1])
    cdef double o[3]
    cdef double ux, uy, qb, qt, qd, best, v, sg, zc, w, dz, dr
    cdef bint inside
    cdef int f, i
    if rho > 0.0:
        ux = p[0] / rho; uy = p[1] / rho
    else:
        ux = 1.0; uy = 0.0
    qb = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2])
    if t.flat:
        qt = p[2] - he                     # top plane value
        qd = -p[2] - he                    # bottom plane value
    else:
        qt = sqrt(rho * rho + (p[2] + t.Z) * (p[2] + t.Z)) - t.R2   # top cap sphere (0,0,-Z)
        qd = sqrt(rho * rho + (p[2] - t.Z) * (p[2] - t.Z)) - t.R2   # bottom cap sphere
    inside = qb <= t.R1 and qt <= 0.0 and qd <= 0.0
    if inside:
        best = qb - t.R1; f = FEAT_BAND
        if qb > 0.0:
            g[0] = p[0] / qb; g[1] = p[1] / qb; g[2] = p[2] / qb
        else:
            g[0] = ux; g[1] = uy; g[2] = 0.0
        for i in range(2):
            v = qt if i == 0 else qd
            sg = 1.0 if i == 0 else -1.0
            if v > best:
                best = v
                f = FEAT_TOP_CAP if i == 0 else FEAT_BOTTOM_CAP
                if t.flat:
                    g[0] = 0.0; g[1] = 0.0; g[2] = sg
                else:
                    zc = p[2] + sg * t.Z
                    w = v + t.R2
                    if w > 0.0:
                        g[0] = p[0] / w; g[1] = p[1] / w; g[2] = zc / w
                    else:
                        g[0] = 0.0; g[1] = 0.0; g[2] = sg
        feat[0] = f
        return best
    # outside: every candidate is a point of the tablet's surface, so the nearest one by
    # its true distance is the nearest surface point; the rims first
    # (the nearer rim is the one on p's side of the mid-plane; a lens's two coincide)
    dr = rho - rr
    dz = fabs(p[2]) - he
    best = sqrt(dr * dr + dz * dz)
    f = FEAT_TOP_RIM if p[2] >= 0.0 else FEAT_BOTTOM_RIM
    # band sphere: R1 p/|p| with |z| <= half_edge
    if qb > 0.0 and fabs(t.R1 * p[2] / qb) <= he and fabs(qb - t.R1) < best:
        best = fabs(qb - t.R1); f = FEAT_BAND
    # caps: the projection lies at height >= half_edge (inside the rim circle)
    for i in range(2):
        sg = 1.0 if i == 0 else -1.0
        v = qt if i == 0 else qd
        if t.flat:
            if rho <= rr and fabs(v) < best:
                best = fabs(v); f = FEAT_TOP_CAP if i == 0 else FEAT_BOTTOM_CAP
        else:
            zc = sg * p[2] + t.Z            # height above the cap sphere's centre (mirrored)
            w = v + t.R2
            if w > 0.0 and t.R2 * zc / w - t.Z >= he and fabs(v) < best:
                best = fabs(v); f = FEAT_TOP_CAP if i == 0 else FEAT_BOTTOM_CAP
    # gradient = unit(p - nearest point); o = the feature's outward normal there (used
    # only when p lies on the surface)
    if f == FEAT_TOP_RIM or f == FEAT_BOTTOM_RIM:
        sg = 1.0 if f == FEAT_TOP_RIM else -1.0
        g[0] = p[0] - rr * ux; g[1] = p[1] - rr * uy; g[2] = p[2] - sg * he
        o[0] = ux; o[1] = uy; o[2] = 0.0
    elif f == FEAT_BAND:
        w = t.R1 / qb
        g[0] = p[0] * (1.0 - w); g[1] = p[1] * (1.0 - w); g[2] = p[2] * (1.0 - w)
        o[0] = p[0] / qb; o[1] = p[1] / qb; o[2] = p[2] / qb
    else:
        sg = 1.0 if f == FEAT_TOP_CAP else -1.0
        if t.flat:
            g[0] = 0.0; g[1] = 0.0; g[2] = p[2] - sg * he
            o[0] = 0.0; o[1] = 0.0; o[2] = sg
        else:
            zc = p[2] + sg * t.Z            # p - centre, centre = (0, 0, -sg Z)
            w = sqrt(rho * rho + zc * zc)
            o[0] = p[0] / w; o[1] = p[1] / w; o[2] = zc / w
            w = w - t.R2
            g[0] = w * o[0]; g[1] = w * o[1]; g[2] = w * o[2]
    w = sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2])
    if w > 0.0:
        g[0] /= w; g[1] /= w; g[2] /= w
    else:
        g[0] = o[0]; g[1] = o[1]; g[2] = o[2]
    feat[0] = f
    return best


cdef inline bint capsule_tablet(const CapsuleShape* s, const double* xa, const double* Ra,
                                const TabletShape* t, const double* xb, const double* Rb,
                                Contact* c) noexcept nogil:
    """Capsule A vs tablet B.  signed distance = min over the axis segment of the
    tablet's signed distance function (convex along the segment: golden-section search
    to 1e-12 of the segment) minus r; normal = -gradient of the tablet's SDF at the
    segment's minimiser (from the capsule into the tablet), feature_b = the tablet
    feature carrying the nearest surface point.  Exact while the axis segment stays
    outside the tablet; if it enters (depth > r), depth = r - (most negative SDF along
    the segment), a lower bound of the penetration, and the normal of the nearest face.
    When both segment ends penetrate, the point follows the line-contact rule (a capsule
    lying on a flat face gets its force at the middle, not at an arbitrary point of the
    flat stretch where the SDF is constant)."""
    cdef double l = s.half_segment, r = s.radius
    cdef double p0[3]
    cdef double ab[3]
    cdef double v[3]
    cdef double q[3]
    cdef double g[3]
    cdef double n[3]
    cdef double p[3]
    cdef double lp[3]
    cdef double lo, hi, x1, x2, f1, f2, tt, sd, depth, w
    cdef double gr = 0.6180339887498949
    cdef int f, fe, i, k
    lp[0] = 0.0; lp[1] = 0.0; lp[2] = 0.0
    # segment in the tablet's body frame: R^T (xa - xb) + t R^T a
    for k in range(3):
        v[k] = xa[k] - xb[k]
    for k in range(3):
        p0[k] = Rb[k] * v[0] + Rb[3 + k] * v[1] + Rb[6 + k] * v[2]
        ab[k] = Rb[k] * Ra[2] + Rb[3 + k] * Ra[5] + Rb[6 + k] * Ra[8]
    lo = -l; hi = l
    x1 = hi - gr * (hi - lo); x2 = lo + gr * (hi - lo)
    for k in range(3):
        q[k] = p0[k] + x1 * ab[k]
    f1 = _cp_tablet_sdf(t, q, g, &f)
    for k in range(3):
        q[k] = p0[k] + x2 * ab[k]
    f2 = _cp_tablet_sdf(t, q, g, &f)
    i = 0
    while hi - lo > 1e-12 * l and i < 80:
        if f1 <= f2:
            hi = x2; x2 = x1; f2 = f1
            x1 = hi - gr * (hi - lo)
            for k in range(3):
                q[k] = p0[k] + x1 * ab[k]
            f1 = _cp_tablet_sdf(t, q, g, &f)
        else:
            lo = x1; x1 = x2; f1 = f2
            x2 = lo + gr * (hi - lo)
            for k in range(3):
                q[k] = p0[k] + x2 * ab[k]
            f2 = _cp_tablet_sdf(t, q, g, &f)
        i += 1
    tt = 0.5 * (lo + hi)
    # the ends are candidates too (the bracket never evaluates them exactly)
    for k in range(3):
        q[k] = p0[k] + tt * ab[k]
    sd = _cp_tablet_sdf(t, q, g, &f)
    for k in range(3):
        q[k] = p0[k] - l * ab[k]
    f1 = _cp_tablet_sdf(t, q, g, &f)
    for k in range(3):
        q[k] = p0[k] + l * ab[k]
    f2 = _cp_tablet_sdf(t, q, g, &f)
    if f1 < sd and f1 <= f2:
        tt = -l
    elif f2 < sd:
        tt = l
    for k in range(3):
        q[k] = p0[k] + tt * ab[k]
    sd = _cp_tablet_sdf(t, q, g, &f)
    # back to the world frame: n = -R g
    for k in range(3):
        n[k] = -(Rb[3 * k] * g[0] + Rb[3 * k + 1] * g[1] + Rb[3 * k + 2] * g[2])
    depth = r - sd
    for k in range(3):
        p[k] = xa[k] + tt * Ra[3 * k + 2] + 0.5 * (r + sd) * n[k]
    if r - f1 > 0.0 and r - f2 > 0.0 and l > 0.0:
        # line contact (a capsule lying on a flat face): the depth-weighted mean of the
        # two ends' contact points end_i + (r + sdf_i)/2 n_i, weights r - sdf_i
        w = 1.0 / ((r - f1) + (r - f2))
        for i in range(2):
            tt = -l if i == 0 else l
            sd = f1 if i == 0 else f2
            for k in range(3):
                q[k] = p0[k] + tt * ab[k]
            _cp_tablet_sdf(t, q, g, &fe)
            for k in range(3):
                v[k] = -(Rb[3 * k] * g[0] + Rb[3 * k + 1] * g[1] + Rb[3 * k + 2] * g[2])
                lp[k] += (r - sd) * w * (xa[k] + tt * Ra[3 * k + 2] + 0.5 * (r + sd) * v[k])
        p[0] = lp[0]; p[1] = lp[1]; p[2] = lp[2]
    _cp_fill(c, depth, n, p, r, _tb_feat_radius(t, f), f)
    return depth > 0.0
