# Narrow-phase kernels of a particle (sphere or tablet) against one triangle of a mesh
# wall, with the Contact conventions of _tablet.pxd and _sphere.pxd: normal from the
# particle (A) into the wall (B), depth > 0 = overlap, point = midway between the two
# surface points, radius_a = the particle feature's curvature radius, radius_b = 1e300
# for a face contact and 0 for an edge or vertex contact (sharp).
#
# Triangles are two-sided: the side is the one the particle centre is on, sign of
# (x - v0).nrm, with nrm the triangle's unit normal; n_side = that side's normal.
#
# The contact is the deepest point of the closed triangle inside the particle,
# depth = -min over q in the triangle of sdf(q) (sdf = the particle's signed distance,
# negative inside; convex since the particle is), split by closest feature as in the
# particle-triangle contact of DEM mesh walls (Kloss et al. 2012, Prog. Comput. Fluid
# Dyn. 12, 140, the mesh walls of LIGGGHTS; Su, Gu & Xu 2011, Chem. Eng. Sci. 66, 6069):
#   FACE    the particle's support point p in -n_side projects into the closed triangle:
#           the face acts as its plane, depth = how far p lies beyond it, the same
#           expressions as sphere_plane / tablet_plane (a flat mesh wall gives what a
#           plane wall gives).  For p on a cap or the band this is -min sdf over the
#           plane for shallow overlaps: the plane's deepest point lies on the normal
#           through p, as deep as p is beyond the plane, while p's own patch is the
#           nearest surface.  For p on a rim the support depth (tablet_plane's) exceeds
#           the plane's deepest sdf point, by up to 1/cos(theta/2) - 1 for a rim whose
#           band and cap normals are theta apart (7 % for the 3.2/5.1/8 mm tablet).
#   EDGE /  otherwise the minimiser of the convex sdf over the triangle lies on its
#   VERTEX  boundary: sdf is minimised along each edge segment (closed form for the
#           sphere; for the tablet a bracketing root search of the directional
#           derivative, which is monotone because sdf is convex), the least of the three
#           taken; a minimiser at a segment end is the vertex.  normal = the particle's
#           outward normal at its surface point s nearest to q* (unit(s - q*) when q* is
#           inside, unit(q* - s) when outside: both are the gradient of sdf at q*), and
#           depth = -sdf(q*).  Inside, the minimiser is often a kink of sdf, equidistant
#           from two of the balls (an edge cutting into a rim): there the normal is the
#           subgradient perpendicular to the edge, the gradient of the edge's least sdf
#           with respect to moving the edge (_tr_seg_min).
# Each kernel takes `apart`: 0 returns at once when the particle does not reach the
# triangle (c.depth then holds an upper bound <= 0 of -gap, exact when the triangle's
# plane is already out of reach; `where` = -1 if returned before classifying), 1 fills
# the whole contact also then, with depth = -gap exactly.
#
# Face/edge ties: a point exactly on an edge belongs to the faces of both triangles
# sharing it (the edge test is computed from the edge's endpoints in a fixed order, so the
# two triangles get the same number, of opposite sign), and there the face contact and
# the neighbour's edge contact coincide for a sphere and for a tablet touching with a cap
# or its band.  A tablet touching with a rim is sharp there: the support depth of the
# face exceeds the sdf depth of the edge (the plane point above the rim lies nearer the
# band or cap than the rim), so a mesh should take the face contact where a triangle
# reports one.
from libc.math cimport sqrt, fabs
from pancoat.core.contact._types cimport *
from pancoat.core.contact._sphere cimport sphere_plane
from pancoat.core.contact._tablet cimport (_tb_dot, _tb_unit, _tb_h, _tb_feat,
                                           _tb_feat_radius, _tb_offset, _tb_pair_class)


# ---------------------------------------------------------------- triangle helpers
cdef inline double _tr_edge_fn(const double* a, const double* b, const double* p,
                               const double* n) noexcept nogil:
    """((b - a) x (p - a)).n, computed from the lexicographically smaller endpoint (the
    sign flipped when that is b), so both triangles of a shared edge get the same value
    up to sign and no point falls between their faces."""
    cdef const double* o = a
    cdef const double* e = b
    cdef double sg = 1.0, d0, d1, d2, w0, w1, w2
    if (b[0] < a[0] or (b[0] == a[0] and (b[1] < a[1] or (b[1] == a[1] and b[2] < a[2])))):
        o = b
        e = a
        sg = -1.0
    d0 = e[0] - o[0]; d1 = e[1] - o[1]; d2 = e[2] - o[2]
    w0 = p[0] - o[0]; w1 = p[1] - o[1]; w2 = p[2] - o[2]
    return sg * ((d1 * w2 - d2 * w1) * n[0] + (d2 * w0 - d0 * w2) * n[1]
                 + (d0 * w1 - d1 * w0) * n[2])


cdef inline bint _tr_inside(const double* v0, const double* v1, const double* v2,
                            const double* nrm, const double* p) noexcept nogil:
    """The projection of p along nrm lies in the closed triangle (edge functions all of
    the triangle's orientation sign, zero included).  A degenerate triangle has no
    inside (its edges carry any contact)."""
    cdef double o, e0, e1, e2
    o = (((v1[1] - v0[1]) * (v2[2] - v0[2]) - (v1[2] - v0[2]) * (v2[1] - v0[1])) * nrm[0]
         + ((v1[2] - v0[2]) * (v2[0] - v0[0]) - (v1[0] - v0[0]) * (v2[2] - v0[2])) * nrm[1]
         + ((v1[0] - v0[0]) * (v2[1] - v0[1]) - (v1[1] - v0[1]) * (v2[0] - v0[0])) * nrm[2])
    e0 = _tr_edge_fn(v0, v1, p, nrm)
    e1 = _tr_edge_fn(v1, v2, p, nrm)
    e2 = _tr_edge_fn(v2, v0, p, nrm)
    if o > 0.0:
        return e0 >= 0.0 and e1 >= 0.0 and e2 >= 0.0
    if o < 0.0:
        return e0 <= 0.0 and e1 <= 0.0 and e2 <= 0.0
    return 0


cdef inline const double* _tr_vert(const double* v0, const double* v1, const double* v2,
                                   int k) noexcept nogil:
    if k == 0:
        return v0
    if k == 1:
        return v1
    return v2


# tolerance (in the segment parameter t in [0, 1]) of the edge minimiser, and how near a
# segment end it must be to be reported as the vertex
cdef inline double _tr_t_tol() noexcept nogil:
    return 1e-13


cdef inline double _tr_end_tol() noexcept nogil:
    return 1e-12


cdef inline int _tr_where(int k, double t) noexcept nogil:
    """TRI_* of the minimiser at parameter t of edge k (v_k -> v_(k+1))."""
    if t <= _tr_end_tol():
        return TRI_VERT0 + k
    if t >= 1.0 - _tr_end_tol():
        return TRI_VERT0 + (k + 1) % 3
    return TRI_EDGE0 + k


# ---------------------------------------------------------------- sphere - triangle
cdef inline bint sphere_triangle(double r, const double* x, const double* v0,
                                 const double* v1, const double* v2, const double* nrm,
                                 Contact* c, int* where, bint apart=0) noexcept nogil:
    """Sphere (radius r, centre x) against the two-sided triangle v0 v1 v2 of unit
    normal nrm.  where = TRI_FACE / TRI_EDGE* / TRI_VERT*."""
    cdef double nw[3]
    cdef double q[3]
    cdef double qb[3]
    cdef double d[3]
    cdef double sg, h, depth, t, tb, dd, w0, w1, w2, e0, e1, e2, dist2, best
    cdef const double* a
    cdef const double* b
    cdef int k, kb
    cdef bint touching
    h = nrm[0] * (x[0] - v0[0]) + nrm[1] * (x[1] - v0[1]) + nrm[2] * (x[2] - v0[2])
    sg = 1.0 if h >= 0.0 else -1.0
    nw[0] = sg * nrm[0]; nw[1] = sg * nrm[1]; nw[2] = sg * nrm[2]
    # the plane: sphere_plane through p0 = v0 (so a flat mesh gives what a plane gives)
    touching = sphere_plane(r, x, v0, nw, c, apart)
    if c.depth <= 0.0 and not apart:
        where[0] = -1
        return 0
    if _tr_inside(v0, v1, v2, nrm, x):       # the support point x - r nw projects as x
        c.feature_b = FEAT_TRIANGLE
        where[0] = TRI_FACE
        return touching
    # boundary: the nearest point of each edge segment to the centre (sdf = |q - x| - r)
    best = 1e300
    kb = 0
    tb = 0.0
    qb[0] = 0.0; qb[1] = 0.0; qb[2] = 0.0
    for k in range(3):
        a = _tr_vert(v0, v1, v2, k)
        b = _tr_vert(v0, v1, v2, (k + 1) % 3)
        d[0] = b[0] - a[0]; d[1] = b[1] - a[1]; d[2] = b[2] - a[2]
        w0 = x[0] - a[0]; w1 = x[1] - a[1]; w2 = x[2] - a[2]
        dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        t = (w0 * d[0] + w1 * d[1] + w2 * d[2]) / dd if dd > 0.0 else 0.0
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        e0 = a[0] + t * d[0] - x[0]
        e1 = a[1] + t * d[1] - x[1]
        e2 = a[2] + t * d[2] - x[2]
        dist2 = e0 * e0 + e1 * e1 + e2 * e2
        if dist2 < best:
            best = dist2
            kb = k
            tb = t
            qb[0] = e0; qb[1] = e1; qb[2] = e2       # q* - x
    h = sqrt(best)
    depth = r - h
    c.depth = depth
    where[0] = _tr_where(kb, tb)
    if depth <= 0.0 and not apart:
        return 0
    a = _tr_vert(v0, v1, v2, kb)
    b = _tr_vert(v0, v1, v2, (kb + 1) % 3)
    for k in range(3):
        q[k] = a[k] + tb * (b[k] - a[k])
    if h > 0.0:
        for k in range(3):
            c.normal[k] = qb[k] / h
    else:                                    # centre on the edge: the face's normal
        for k in range(3):
            c.normal[k] = -nw[k]
    for k in range(3):
        c.point[k] = q[k] + 0.5 * depth * c.normal[k]
    c.radius_a = r
    c.radius_b = 0.0
    c.feature_a = FEAT_SPHERE
    c.feature_b = FEAT_TRIANGLE
    c.pair_class = PAIR_PATCH_PATCH
    return depth > 0.0


# ---------------------------------------------------------------- tablet signed distance
cdef inline double _tr_body_sdf(const TabletShape* s, const double* q, double* sp,
                                double* np) noexcept nogil:
    """Exact signed distance of the body-frame point q to the tablet (negative inside),
    its nearest surface point sp and the outward normal np there (the gradient of sdf
    at q), all in the body frame.

    The tablet is the intersection of the band ball (centre 0, R1) and the cap balls
    (centres -+Z on the axis, R2; flat: the slab |z| <= half_edge).  It is a solid of
    revolution, so everything is solved in q's meridian half-plane (rho, z).
    Inside: the distance to the complement of an intersection is the least distance to
    the complement of one of its sets, R_i - |q - c_i|, and that ball's radial point is
    on the surface.  Outside: the nearest point is on a patch (the radial projection
    onto a ball q is outside of, valid where it lies on the patch: z beyond the rim for
    a cap, between the rims for the band) or on a rim circle (the corner (r, +-he) of
    the meridian section); the least of the valid candidates is the distance."""
    cdef double rho = sqrt(q[0] * q[0] + q[1] * q[1])
    cdef double z = q[2]
    cdef double ex = 1.0, ey = 0.0
    cdef double he = s.half_edge
    cdef double r = s.rim_radius
    cdef double best, e, L, dz, zc, zp, dr, s_rho, s_z, n_rho, n_z, eb, ec1, ec2
    cdef double Lb, L1, L2
    cdef int i
    if rho > 0.0:
        ex = q[0] / rho
        ey = q[1] / rho
    Lb = sqrt(rho * rho + z * z)
    eb = Lb - s.R1
    if s.flat:
        ec1 = z - he
        ec2 = -z - he
        L1 = 1.0; L2 = 1.0
    else:
        L1 = sqrt(rho * rho + (z + s.Z) * (z + s.Z))     # top cap ball, centre -Z
        L2 = sqrt(rho * rho + (z - s.Z) * (z - s.Z))     # bottom cap ball, centre +Z
        ec1 = L1 - s.R2
        ec2 = L2 - s.R2
    if eb <= 0.0 and ec1 <= 0.0 and ec2 <= 0.0:
        # inside: the ball (or face plane) whose surface is nearest
        if eb >= ec1 and eb >= ec2:
            best = eb
            if Lb > 0.0:
                n_rho = rho / Lb; n_z = z / Lb
            else:
                n_rho = 0.0; n_z = 1.0
            s_rho = s.R1 * n_rho; s_z = s.R1 * n_z
        else:
            if ec1 >= ec2:
                best = ec1; zc = -s.Z; L = L1; n_z = 1.0
            else:
                best = ec2; zc = s.Z; L = L2; n_z = -1.0
            if s.flat:
                n_rho = 0.0
                s_rho = rho; s_z = n_z * he
            else:
                if L > 0.0:
                    n_rho = rho / L; n_z = (z - zc) / L
                else:
                    n_rho = 0.0
                s_rho = s.R2 * n_rho; s_z = zc + s.R2 * n_z
    else:
        best = 1e300
        s_rho = r; s_z = he; n_rho = 1.0; n_z = 0.0
        # band patch, |z| <= he on the band ball
        if eb > 0.0:
            zp = s.R1 * z / Lb
            if fabs(zp) <= he:
                best = eb
                n_rho = rho / Lb; n_z = z / Lb
                s_rho = s.R1 * n_rho; s_z = zp
        # caps: z >= he (top), z <= -he (bottom)
        for i in range(2):
            e = ec1 if i == 0 else ec2
            if not (e > 0.0 and e < best):
                continue
            if s.flat:
                if rho <= r:
                    best = e
                    n_rho = 0.0; n_z = 1.0 if i == 0 else -1.0
                    s_rho = rho; s_z = n_z * he
                continue
            zc = -s.Z if i == 0 else s.Z
            L = L1 if i == 0 else L2
            dz = z - zc
            zp = zc + s.R2 * dz / L
            if (zp >= he) if i == 0 else (zp <= -he):
                best = e
                n_rho = rho / L; n_z = dz / L
                s_rho = s.R2 * n_rho; s_z = zp
        # rims: the corners (r, +-he) of the meridian section
        for i in range(2):
            zc = he if i == 0 else -he
            dr = rho - r
            dz = z - zc
            e = sqrt(dr * dr + dz * dz)
            if e < best:
                best = e
                s_rho = r; s_z = zc
                if e > 0.0:
                    n_rho = dr / e; n_z = dz / e
                else:
                    # on the rim itself: the mean of the band's and the cap's normals there
                    n_rho = r / s.R1 + (0.0 if s.flat else r / s.R2)
                    n_z = zc / s.R1 + ((1.0 if i == 0 else -1.0) if s.flat
                                       else (zc + (s.Z if i == 0 else -s.Z)) / s.R2)
                    L = sqrt(n_rho * n_rho + n_z * n_z)
                    n_rho /= L; n_z /= L
    sp[0] = s_rho * ex; sp[1] = s_rho * ey; sp[2] = s_z
    np[0] = n_rho * ex; np[1] = n_rho * ey; np[2] = n_z
    return best


cdef inline void _tr_to_body(const double* x, const double* R, const double* w,
                             double* b) noexcept nogil:
    """b = R^T (w - x)."""
    cdef double d0 = w[0] - x[0], d1 = w[1] - x[1], d2 = w[2] - x[2]
    b[0] = R[0] * d0 + R[3] * d1 + R[6] * d2
    b[1] = R[1] * d0 + R[4] * d1 + R[7] * d2
    b[2] = R[2] * d0 + R[5] * d1 + R[8] * d2


cdef inline void _tr_rot(const double* R, const double* b, double* w) noexcept nogil:
    """w = R b."""
    w[0] = R[0] * b[0] + R[1] * b[1] + R[2] * b[2]
    w[1] = R[3] * b[0] + R[4] * b[1] + R[5] * b[2]
    w[2] = R[6] * b[0] + R[7] * b[1] + R[8] * b[2]


cdef inline double tablet_sdf_n(const TabletShape* s, const double* x, const double* R,
                                const double* q, double* surf, double* normal) noexcept nogil:
    """tablet_sdf, also returning the outward unit normal at surf (world)."""
    cdef double qb[3]
    cdef double sb[3]
    cdef double nb[3]
    cdef double d
    _tr_to_body(x, R, q, qb)
    d = _tr_body_sdf(s, qb, sb, nb)
    _tr_rot(R, sb, surf)
    surf[0] += x[0]; surf[1] += x[1]; surf[2] += x[2]
    _tr_rot(R, nb, normal)
    return d


cdef inline double tablet_sdf(const TabletShape* s, const double* x, const double* R,
                              const double* q, double* surf) noexcept nogil:
    """Signed distance of the world point q to the surface of the tablet at x, R
    (negative inside) and the nearest surface point surf (world); exact (_tr_body_sdf)."""
    cdef double nw[3]
    return tablet_sdf_n(s, x, R, q, surf, nw)


# ---------------------------------------------------------------- tablet - triangle
cdef inline double _tr_seg_g(const TabletShape* s, const double* A, const double* D,
                             double t, double* f, double* np) noexcept nogil:
    """Directional derivative D.n at A + t D (body frame), n = np = the gradient of sdf
    there (a subgradient at a kink); f = sdf."""
    cdef double q[3]
    cdef double sp[3]
    q[0] = A[0] + t * D[0]; q[1] = A[1] + t * D[1]; q[2] = A[2] + t * D[2]
    f[0] = _tr_body_sdf(s, q, sp, np)
    return D[0] * np[0] + D[1] * np[1] + D[2] * np[2]


cdef inline double _tr_seg_min(const TabletShape* s, const double* A, const double* D,
                               double* f, double* nb) noexcept nogil:
    """Minimiser t in [0, 1] of sdf(A + t D) (body frame); f = sdf there and nb the
    normal of the contact (below).  sdf is convex along the segment, so its derivative
    g(t) = D.n(A + t D) is nondecreasing (n a subgradient where sdf has a kink): t = 0
    if g(0) >= 0, t = 1 if g(1) <= 0, else the sign change of g, found by Brent's
    bracketing zero finder (Brent 1973, ch. 4: secant and inverse quadratic steps,
    bisection whenever they do not shrink the bracket fast enough) to _tr_t_tol.
    Inside the tablet the minimiser is often a kink of sdf, a point equidistant from two
    of the balls (an edge cutting into a rim); there the normal is the subgradient
    perpendicular to the edge, lam n_b + (1 - lam) n_c from the two ends b, c of the
    final bracket with lam g_b + (1 - lam) g_c = 0: the gradient of the edge's least sdf
    with respect to moving the edge (where sdf is smooth, the gradient at t itself)."""
    cdef double a = 0.0, b = 1.0, cc, d, e, fa, fb, fc, tol1, xm, p, qq, rr, ss, fv, lam
    cdef double nc[3]
    cdef double eps = 2.220446049250313e-16
    cdef int it
    fa = _tr_seg_g(s, A, D, 0.0, f, nb)
    if fa >= 0.0:
        return 0.0
    fb = _tr_seg_g(s, A, D, 1.0, f, nb)
    if fb <= 0.0:
        return 1.0
    cc = a; fc = fa
    d = b - a; e = d
    for it in range(200):
        if (fb > 0.0 and fc > 0.0) or (fb < 0.0 and fc < 0.0):
            cc = a; fc = fa
            d = b - a; e = d
        if fabs(fc) < fabs(fb):
            a = b; b = cc; cc = a
            fa = fb; fb = fc; fc = fa
        tol1 = 2.0 * eps * fabs(b) + 0.5 * _tr_t_tol()
        xm = 0.5 * (cc - b)
        if fabs(xm) <= tol1 or fb == 0.0:
            break
        if fabs(e) >= tol1 and fabs(fa) > fabs(fb):
            ss = fb / fa
            if a == cc:
                p = 2.0 * xm * ss
                qq = 1.0 - ss
            else:
                qq = fa / fc
                rr = fb / fc
                p = ss * (2.0 * xm * qq * (qq - rr) - (b - a) * (rr - 1.0))
                qq = (qq - 1.0) * (rr - 1.0) * (ss - 1.0)
            if p > 0.0:
                qq = -qq
            else:
                p = -p
            if 2.0 * p < 3.0 * xm * qq - fabs(tol1 * qq) and 2.0 * p < fabs(e * qq):
                e = d
                d = p / qq
            else:
                d = xm; e = d
        else:
            d = xm; e = d
        a = b; fa = fb
        if fabs(d) > tol1:
            b += d
        else:
            b += tol1 if xm > 0.0 else -tol1
        fb = _tr_seg_g(s, A, D, b, &fv, nb)
    # b is the nearer end of the bracket [b, cc] (|g(b)| <= |g(cc)|)
    fb = _tr_seg_g(s, A, D, b, f, nb)
    if fb != 0.0:
        fc = _tr_seg_g(s, A, D, cc, &fv, nc)
        if (fb < 0.0) != (fc < 0.0):
            lam = fc / (fc - fb)
            nb[0] = lam * nb[0] + (1.0 - lam) * nc[0]
            nb[1] = lam * nb[1] + (1.0 - lam) * nc[1]
            nb[2] = lam * nb[2] + (1.0 - lam) * nc[2]
            _tb_unit(nb)
    return b


cdef inline bint tablet_triangle(const TabletShape* s, const double* x, const double* R,
                                 const double* v0, const double* v1, const double* v2,
                                 const double* nrm, Contact* c, int* where,
                                 bint apart=0, int edges=TRI_ALL_EDGES) noexcept nogil:
    """Tablet (centre x, body->world R) against the two-sided triangle v0 v1 v2 of unit
    normal nrm.  where = TRI_FACE / TRI_EDGE* / TRI_VERT*.

    ``edges`` lets a mesh wall search less: bit k (k = 0, 1, 2) searches edge k of the
    boundary (a vertex is found as an end of a searched edge), and TRI_SKIP_FACE skips
    the face test (the caller found the face does not hold the support point).  With no
    edge bit, a plane reached outside the face returns 0 with where = TRI_BOUNDARY:
    the caller decides which edges matter (core/_mesh.pxi)."""
    cdef double a[3]
    cdef double nw[3]
    cdef double n[3]
    cdef double p[3]
    cdef double P[3]
    cdef double ub[3]
    cdef double ub1[3]
    cdef double D[3]
    cdef double qb[3]
    cdef double sb[3]
    cdef double nb[3]
    cdef double nbest[3]
    cdef double sg, ca, depth, t, tb, dd, f, best, bound, lb, thr
    cdef int fe, k, kb, i
    cdef const double* va
    cdef const double* vb
    a[0] = R[2]; a[1] = R[5]; a[2] = R[8]
    sg = nrm[0] * (x[0] - v0[0]) + nrm[1] * (x[1] - v0[1]) + nrm[2] * (x[2] - v0[2])
    sg = 1.0 if sg >= 0.0 else -1.0
    nw[0] = sg * nrm[0]; nw[1] = sg * nrm[1]; nw[2] = sg * nrm[2]
    # the plane: tablet_plane's expressions with p0 = v0 (the same bits)
    n[0] = -nw[0]; n[1] = -nw[1]; n[2] = -nw[2]
    ca = _tb_dot(n, a)
    depth = (_tb_h(s, ca) - (nw[0] * (x[0] - v0[0]) + nw[1] * (x[1] - v0[1])
                             + nw[2] * (x[2] - v0[2])))
    c.depth = depth
    if depth <= 0.0 and not apart:
        where[0] = -1
        return 0
    fe = _tb_feat(s, ca)
    _tb_offset(s, a, n, ca, fe, p)     # flat face parallel to the plane: its centre
    P[0] = x[0] + p[0]; P[1] = x[1] + p[1]; P[2] = x[2] + p[2]
    if not (edges & TRI_SKIP_FACE) and _tr_inside(v0, v1, v2, nrm, P):
        c.normal[0] = n[0]; c.normal[1] = n[1]; c.normal[2] = n[2]
        c.point[0] = x[0] + p[0] + 0.5 * depth * nw[0]
        c.point[1] = x[1] + p[1] + 0.5 * depth * nw[1]
        c.point[2] = x[2] + p[2] + 0.5 * depth * nw[2]
        c.feature_a = fe
        c.feature_b = FEAT_TRIANGLE
        c.pair_class = _tb_pair_class(fe, FEAT_PLANE)
        c.radius_a = _tb_feat_radius(s, fe)
        c.radius_b = 1e300
        where[0] = TRI_FACE
        return depth > 0.0
    # boundary: minimise sdf along each edge, in the body frame.  An edge farther from
    # the centre than bounding_radius lies outside the tablet (sdf >= that distance -
    # bounding_radius): skipped when this bound cannot beat the least sdf so far, or,
    # without `apart`, when it cannot be an overlap.
    if not (edges & TRI_ALL_EDGES):
        where[0] = TRI_BOUNDARY
        return 0
    best = 1e300                        # least sdf of the edges searched
    nbest[0] = 0.0; nbest[1] = 0.0; nbest[2] = 1.0
    thr = 1e300 if apart else 0.0       # skip an edge whose bound is >= thr
    bound = 1e300                       # least bound of the edges skipped
    kb = -1
    tb = 0.0
    _tr_to_body(x, R, v0, ub)
    for k in range(3):
        vb = _tr_vert(v0, v1, v2, (k + 1) % 3)
        _tr_to_body(x, R, vb, ub1)
        D[0] = ub1[0] - ub[0]; D[1] = ub1[1] - ub[1]; D[2] = ub1[2] - ub[2]
        dd = D[0] * D[0] + D[1] * D[1] + D[2] * D[2]
        t = -(ub[0] * D[0] + ub[1] * D[1] + ub[2] * D[2]) / dd if dd > 0.0 else 0.0
        t = 0.0 if t < 0.0 else (1.0 if t > 1.0 else t)
        for i in range(3):
            qb[i] = ub[i] + t * D[i]
        lb = sqrt(qb[0] * qb[0] + qb[1] * qb[1] + qb[2] * qb[2]) - s.bounding_radius
        if not (edges >> k) & 1:
            pass
        elif lb >= thr:
            if lb < bound:
                bound = lb
        else:
            if dd > 0.0:
                t = _tr_seg_min(s, ub, D, &f, nb)
            else:
                t = 0.0
                f = _tr_body_sdf(s, ub, sb, nb)
            if f < best:
                best = f
                kb = k
                tb = t
                nbest[0] = nb[0]; nbest[1] = nb[1]; nbest[2] = nb[2]
                if f < thr:
                    thr = f
        ub[0] = ub1[0]; ub[1] = ub1[1]; ub[2] = ub1[2]
    if kb < 0 or best > bound:
        # (only without `apart`, or with edges left out) no edge searched overlaps and a
        # skipped one may be nearer: its bound, >= 0, bounds -gap from above
        c.depth = -bound
        where[0] = -1
        return 0
    depth = -best
    c.depth = depth
    where[0] = _tr_where(kb, tb)
    if depth <= 0.0 and not apart:
        return 0
    va = _tr_vert(v0, v1, v2, kb)
    vb = _tr_vert(v0, v1, v2, (kb + 1) % 3)
    _tr_rot(R, nbest, n)
    fe = _tb_feat(s, nbest[2])
    c.normal[0] = n[0]; c.normal[1] = n[1]; c.normal[2] = n[2]
    # q* (world) + depth/2 along n: midway between q* and s = q* - sdf n
    for i in range(3):
        c.point[i] = va[i] + tb * (vb[i] - va[i]) + 0.5 * depth * n[i]
    c.feature_a = fe
    c.feature_b = FEAT_TRIANGLE
    c.pair_class = _tb_pair_class(fe, FEAT_PLANE)
    c.radius_a = _tb_feat_radius(s, fe)
    c.radius_b = 0.0
    return depth > 0.0
