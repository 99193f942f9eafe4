# Exact narrow-phase kernels for bi-convex tablets (docs/physics.md §1-2).
#
# Everything is `cdef inline ... noexcept nogil` in this .pxd so the engine inlines it.
#
# Conventions: orientation = body->world rotation matrix R, row-major (world = x + R body);
# the tablet's symmetry axis is body z, i.e. the world axis a = (R[2], R[5], R[8]).
#
# Method (separating-axis / support-function view).  For unit n,
#     f(n) = h_A(n) + h_B(-n) - n.(x_B - x_A)
# is >= the signed distance (penetration depth > 0, -gap < 0) and its minimum over the
# sphere IS the signed distance.  The support value of a tablet depends on n only through
# c = n.a, so one f evaluation costs three dot products and at most two square roots.
# f is C1 for curved tablets (support point unique and continuous), so the global minimum
# is a stationary point of the smooth piece of one feature pair (A-feature, B-feature),
# extended to the whole sphere.  The candidates are those stationary points:
#   patch-patch (9):  n = unit(c_B - c_A) of the two sphere centres; value in closed form
#                     R_A + R_B - |c_B - c_A| (an upper bound of f(n): each ball contains
#                     the tablet)
#   rim-patch (6+6):  nearest point P of the rim circle to the patch's sphere centre c,
#                     n = unit(c - P) (A rim) or unit(P - c) (B rim), value R - |c - P| in
#                     closed form, taken only if n is in the rim's region of directions
#                     (there the circle's support IS the tablet's); the branches with
#                     value > patch radius (sphere centre projecting inside the rim,
#                     farthest point) are added only if the best value so far exceeds R1
#   rim-rim (4):      critical pairs of the distance between the two circles (sampled 1D
#                     reduction + 2D Newton), n = +-t_A x t_B, f evaluated; skipped when a
#                     closed-form lower bound of f over the two rims' regions (each rim
#                     replaced by a ball below its support there) reaches the best value,
#                     or when a lower bound of the circle-circle distance exceeds
#                     |P_A - P_B| at the best normal so far (which bounds both the depth
#                     and, if separated, the gap)
#   flat faces:       n = +-a, +-b, f evaluated (plus the centre line and the caller's hint).
# Every candidate value is >= f at its normal >= the true minimum, and the candidate of
# the minimiser's own feature pair equals it (_tt_search explains why skipping the
# others is sound), so the result is the global minimum whatever the hint.  The hint
# (previous step's normal) is evaluated first: its value prunes everything else.
from libc.math cimport sqrt, fabs, sin, asin
from pancoat.core.contact._types cimport *


# ---------------------------------------------------------------- small vector helpers
cdef inline double _tb_dot(const double* u, const double* v) noexcept nogil:
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


cdef inline void _tb_cross(const double* u, const double* v, double* w) noexcept nogil:
    w[0] = u[1] * v[2] - u[2] * v[1]
    w[1] = u[2] * v[0] - u[0] * v[2]
    w[2] = u[0] * v[1] - u[1] * v[0]


cdef inline double _tb_unit(double* v) noexcept nogil:
    """Normalise v in place; returns the old norm (v untouched when it is 0)."""
    cdef double q = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    cdef double iq
    if q > 0.0:
        iq = 1.0 / q
        v[0] *= iq
        v[1] *= iq
        v[2] *= iq
    return q


# ---------------------------------------------------------------- support function
# A flat face is taken as "the support" only when |n.a| >= 1 - _FACE_TOL (its support
# value differs from the rim formula by < 1.5e-6 * rim_radius there).
cdef inline double _tb_face_tol() noexcept nogil:
    return 1e-12


cdef inline double _tb_h(const TabletShape* s, double c) noexcept nogil:
    """Support value (relative to the centre) for a unit direction with n.axis = c.
    Written as selects (no unpredictable branches): rim formula g in the rim region,
    min(R1, R2 - Z|c|) in the band and cap regions (band: R1, cap: R2 - Z|c|)."""
    cdef double ac = fabs(c)
    cdef double q = 1.0 - c * c
    cdef double cb = 2.0 if s.flat else s.cos_beta
    cdef double g, m
    q = q if q > 0.0 else 0.0
    g = s.rim_radius * sqrt(q) + s.half_edge * ac
    m = s.R2 - s.Z * ac
    m = s.R1 if ac <= s.sin_alpha else m
    return m if (ac <= s.sin_alpha or ac >= cb) else g


cdef inline int _tb_feat(const TabletShape* s, double c) noexcept nogil:
    """FEAT_* that carries the support point in a direction with n.axis = c."""
    cdef double cb = s.cos_beta
    if s.flat:
        cb = 1.0 - _tb_face_tol()
    if c >= cb:
        return FEAT_TOP_CAP
    if c <= -cb:
        return FEAT_BOTTOM_CAP
    if fabs(c) <= s.sin_alpha:
        return FEAT_BAND
    if c > 0.0:
        return FEAT_TOP_RIM
    return FEAT_BOTTOM_RIM


cdef inline double _tb_feat_radius(const TabletShape* s, int f) noexcept nogil:
    """Contact.radius_* of tablet feature f: R1, R2 (1e300 flat) or 0 for a rim."""
    return s.feat_radius[f]


cdef inline void _tb_offset(const TabletShape* s, const double* a, const double* n,
                            double c, int f, double* p) noexcept nogil:
    """Support point minus centre (world) for unit n, c = n.a, feature f = _tb_feat(c).
    For a flat face it returns the face centre (callers may move it on the face)."""
    cdef double m[3]
    cdef double q, sg
    if f == FEAT_BAND:
        p[0] = s.R1 * n[0]; p[1] = s.R1 * n[1]; p[2] = s.R1 * n[2]
        return
    if f == FEAT_TOP_CAP or f == FEAT_BOTTOM_CAP:
        sg = 1.0 if f == FEAT_TOP_CAP else -1.0
        if s.flat:
            p[0] = sg * s.half_edge * a[0]
            p[1] = sg * s.half_edge * a[1]
            p[2] = sg * s.half_edge * a[2]
        else:
            p[0] = s.R2 * n[0] - sg * s.Z * a[0]
            p[1] = s.R2 * n[1] - sg * s.Z * a[1]
            p[2] = s.R2 * n[2] - sg * s.Z * a[2]
        return
    sg = 1.0 if f == FEAT_TOP_RIM else -1.0
    m[0] = n[0] - c * a[0]
    m[1] = n[1] - c * a[1]
    m[2] = n[2] - c * a[2]
    q = _tb_unit(m)
    if q == 0.0:
        m[0] = 0.0; m[1] = 0.0; m[2] = 0.0
    p[0] = s.rim_radius * m[0] + sg * s.half_edge * a[0]
    p[1] = s.rim_radius * m[1] + sg * s.half_edge * a[1]
    p[2] = s.rim_radius * m[2] + sg * s.half_edge * a[2]


cdef inline void _tb_clip_to_face(const TabletShape* s, const double* fc, const double* a,
                                  const double* q, double* p) noexcept nogil:
    """p = the point q projected onto the face plane (centre fc, normal a), clipped to
    the face disc."""
    cdef double v[3]
    cdef double t, l
    v[0] = q[0] - fc[0]; v[1] = q[1] - fc[1]; v[2] = q[2] - fc[2]
    t = _tb_dot(v, a)
    v[0] -= t * a[0]; v[1] -= t * a[1]; v[2] -= t * a[2]
    l = sqrt(_tb_dot(v, v))
    if l > s.rim_radius:
        t = s.rim_radius / l
        v[0] *= t; v[1] *= t; v[2] *= t
    p[0] = fc[0] + v[0]; p[1] = fc[1] + v[1]; p[2] = fc[2] + v[2]


cdef inline void tablet_support(const TabletShape* s, const double* x, const double* R,
                                const double* n, double* p, int* feature) noexcept nogil:
    """Farthest body point p (world) in the world direction n (need not be unit).
    A flat face exactly facing n returns its centre."""
    cdef double a[3]
    cdef double u[3]
    cdef double c
    cdef int f
    a[0] = R[2]; a[1] = R[5]; a[2] = R[8]
    u[0] = n[0]; u[1] = n[1]; u[2] = n[2]
    _tb_unit(u)
    c = _tb_dot(u, a)
    f = _tb_feat(s, c)
    _tb_offset(s, a, u, c, f, p)
    p[0] += x[0]; p[1] += x[1]; p[2] += x[2]
    feature[0] = f


cdef inline int _tb_pair_class(int fa, int fb) noexcept nogil:
    # PAIR_PATCH_PATCH, PAIR_RIM_PATCH, PAIR_RIM_RIM: the rims are the features 3 and 4
    # (counted without a branch: the feature pair changes from one pair to the next)
    return (<unsigned int>(fa - FEAT_TOP_RIM) <= 1) + (<unsigned int>(fb - FEAT_TOP_RIM) <= 1)


# ---------------------------------------------------------------- tablet - tablet
cdef struct _TT:
    double a[3]        # axis of A
    double b[3]        # axis of B
    double d[3]        # x_B - x_A
    double best        # smallest f found
    double nb[3]       # its direction
    double exit_below  # stop as soon as some f < exit_below (separation proven)
    int nevals
    bint closed_exit   # the early exit came from a closed-form value (not f itself)
    bint pts_valid     # pa, pb, fa, fb are _tt_points at nb (cleared when nb changes)
    double pa[3]
    double pb[3]
    int fa, fb


cdef inline bint _tt_eval_u(const TabletShape* s, _TT* t, double n0, double n1,
                            double n2) noexcept nogil:
    """Evaluate f at the unit direction (n0,n1,n2); keep the best.
    Returns 1 when f < exit_below (caller stops)."""
    cdef double f = (_tb_h(s, n0 * t.a[0] + n1 * t.a[1] + n2 * t.a[2])
                     + _tb_h(s, -(n0 * t.b[0] + n1 * t.b[1] + n2 * t.b[2]))
                     - (n0 * t.d[0] + n1 * t.d[1] + n2 * t.d[2]))
    t.nevals += 1
    if f < t.best:
        t.best = f
        t.nb[0] = n0; t.nb[1] = n1; t.nb[2] = n2
        t.pts_valid = 0
    return f < t.exit_below


cdef inline bint _tt_eval(const TabletShape* s, _TT* t, double n0, double n1,
                          double n2) noexcept nogil:
    """_tt_eval_u for a direction of any length > 0 (zero: ignored)."""
    cdef double q = n0 * n0 + n1 * n1 + n2 * n2
    if not (q > 1e-200):
        return 0
    q = 1.0 / sqrt(q)
    return _tt_eval_u(s, t, n0 * q, n1 * q, n2 * q)


cdef inline bint _tt_take(_TT* t, double v, double n0, double n1, double n2) noexcept nogil:
    """Record the closed-form value v = F(n) of a feature pair at its stationary direction
    n (unit), where F >= f at n (see _tt_search); returns 1 when v < exit_below (and
    flags it: the caller then reports f(n) itself, <= v)."""
    if v < t.best:
        t.best = v
        t.nb[0] = n0; t.nb[1] = n1; t.nb[2] = n2
        t.pts_valid = 0
    t.closed_exit = v < t.exit_below
    return t.closed_exit


cdef inline bint _tt_rim_patch(const TabletShape* s, _TT* t, const double* cr,
                               const double* ax, const double* e1, const double* cp,
                               double Rp, double side, bint rim_is_a,
                               bint deep) noexcept nogil:
    """Stationary directions of (rim circle centre cr, axis ax) x (sphere cp, Rp), in
    closed form.  side = +1 / -1 for the top / bottom rim (0: the single rim of a lens).
    rim_is_a: the rim belongs to A (n = m), else to B (n = -m), where m is the direction
    seen from the rim's body.  deep: the branches whose value exceeds Rp (only needed
    when best > Rp) instead of the near branch.
    With P a critical point of the distance from cp to the circle, m = +-unit(cp - P) is
    stationary when P is the circle's support point in m; then F(m) = Rp -+ |cp - P|
    (near branch: P nearest and cp outside the rim cylinder, m = unit(cp - P); deep
    branches: m = unit(P - cp)).  F uses the circle's support, which is <= the tablet's
    and equal to it exactly in the rim region, so a candidate is taken only if m.ax is
    in that region, side * m.ax in [sin_alpha, cos_beta] (see _tt_search)."""
    cdef double w[3]
    cdef double m[3]
    cdef double wa, rho2, rho, L, k, q
    cdef double r = s.rim_radius
    cdef double chi = 1.0 if s.flat else s.cos_beta
    cdef double sn = 1.0 if rim_is_a else -1.0
    cdef int br
    w[0] = cp[0] - cr[0]; w[1] = cp[1] - cr[1]; w[2] = cp[2] - cr[2]
    wa = _tb_dot(w, ax)
    # every branch has cp - P = +-(wa ax + k u) with P - cr perpendicular to ax, so
    # m.ax = +-wa / L, L = |cp - P|: the region test needs no normalisation, and its sign
    # part (side * m.ax >= sin_alpha >= 0) rejects half of the pieces at once
    if side != 0.0 and (side * wa < 0.0) != deep:
        return 0
    w[0] -= wa * ax[0]; w[1] -= wa * ax[1]; w[2] -= wa * ax[2]    # w_perp = rho u
    rho2 = _tb_dot(w, w)
    if not deep:
        # near branch: P = cr + r u, m = unit(cp - P), k = rho - r, F = Rp - L (also the
        # least value of the piece: nothing to do unless it beats the best).  Without
        # square roots: L > E = Rp - best >= 0  <=>  X = wa^2 + rho^2 + r^2 - E^2 > 2 r rho
        if not (rho2 > r * r):
            return 0
        k = Rp - t.best
        q = wa * wa + rho2 + r * r - k * k
        if k >= 0.0 and (q <= 0.0 or q * q <= 4.0 * r * r * rho2):
            return 0
        rho = sqrt(rho2)
        k = rho - r
        L = sqrt(wa * wa + k * k)
        if not (Rp - L < t.best):
            return 0
        q = fabs(wa) if side == 0.0 else side * wa
        if not (q >= s.sin_alpha * L and q <= chi * L):
            return 0
        q = sn / L
        k = k / rho
        return _tt_take(t, Rp - L, q * (wa * ax[0] + k * w[0]), q * (wa * ax[1] + k * w[1]),
                        q * (wa * ax[2] + k * w[2]))
    # deep branches, m = unit(P - cp), F = Rp + L: near point P = cr + r u (if rho <= r)
    # and far point P = cr - r u; P - cp = k u - wa ax.  When cp is on the rim axis every
    # rim point is stationary (same value and m.ax): take u = e1.
    rho = sqrt(rho2) if rho2 > 0.0 else 0.0
    if rho <= 1e-12 * r:
        rho = 0.0
        w[0] = e1[0]; w[1] = e1[1]; w[2] = e1[2]
    q = fabs(wa) if side == 0.0 else -side * wa
    for br in range(2):
        if br == 0 and rho > r:
            continue
        k = (r - rho) if br == 0 else -(r + rho)
        L = sqrt(wa * wa + k * k)
        if not (Rp + L < t.best and q >= s.sin_alpha * L and q <= chi * L):
            continue
        if rho > 0.0:
            k = k / rho                              # w = rho u
        m[0] = sn * (k * w[0] - wa * ax[0]) / L
        m[1] = sn * (k * w[1] - wa * ax[1]) / L
        m[2] = sn * (k * w[2] - wa * ax[2]) / L
        if _tt_take(t, Rp + L, m[0], m[1], m[2]):
            return 1
    return 0


cdef inline void _rr_turn(double* u, double* t, const double* axis, double d) noexcept nogil:
    """Turn the circle's radial unit u by angle d about its axis (|d| <= 0.5 rad: cos and
    sin by series, then renormalised) and refresh the tangent t = axis x u."""
    cdef double tmp[3]
    cdef double co = 1.0 - 0.5 * d * d * (1.0 - d * d / 12.0)
    cdef double si = d * (1.0 - d * d / 6.0 * (1.0 - d * d / 20.0))
    tmp[0] = co * u[0] + si * t[0]
    tmp[1] = co * u[1] + si * t[1]
    tmp[2] = co * u[2] + si * t[2]
    _tb_unit(tmp)
    u[0] = tmp[0]; u[1] = tmp[1]; u[2] = tmp[2]
    _tb_cross(axis, u, t)


cdef inline void _tt_rr_newton(double r, const double* c1, const double* a,
                               const double* c2, const double* b, const double* f1,
                               double* uA, double* uB, double* tA, double* tB) noexcept nogil:
    """2D Newton on the critical-pair conditions (P_A-P_B).t_A = (P_A-P_B).t_B = 0 of two
    circles of radius r, from uA (uB = nearest point of circle B to P_A).  In/out: unit
    radial vectors uA, uB; out: tangents tA = a x uA, tB = b x uB."""
    cdef double w[3]
    cdef double D[3]
    cdef double wb, F1, F2, J11, J12, J21, J22, det, dth, dph, ctab, l
    cdef int it
    w[0] = c1[0] + r * uA[0] - c2[0]
    w[1] = c1[1] + r * uA[1] - c2[1]
    w[2] = c1[2] + r * uA[2] - c2[2]
    wb = _tb_dot(w, b)
    uB[0] = w[0] - wb * b[0]; uB[1] = w[1] - wb * b[1]; uB[2] = w[2] - wb * b[2]
    if _tb_unit(uB) <= 1e-300:
        uB[0] = f1[0]; uB[1] = f1[1]; uB[2] = f1[2]
    _tb_cross(a, uA, tA)
    _tb_cross(b, uB, tB)
    for it in range(12):
        D[0] = c1[0] + r * uA[0] - c2[0] - r * uB[0]
        D[1] = c1[1] + r * uA[1] - c2[1] - r * uB[1]
        D[2] = c1[2] + r * uA[2] - c2[2] - r * uB[2]
        F1 = _tb_dot(D, tA)
        F2 = _tb_dot(D, tB)
        ctab = r * _tb_dot(tA, tB)
        J11 = r - _tb_dot(D, uA)
        J12 = -ctab
        J21 = ctab
        J22 = -r - _tb_dot(D, uB)
        det = J11 * J22 - J12 * J21
        if fabs(det) <= 1e-14 * r * r:
            break
        dth = (-F1 * J22 + J12 * F2) / det
        dph = (-J11 * F2 + J21 * F1) / det
        if dth > 0.5: dth = 0.5
        elif dth < -0.5: dth = -0.5
        if dph > 0.5: dph = 0.5
        elif dph < -0.5: dph = -0.5
        _rr_turn(uA, tA, a, dth)
        _rr_turn(uB, tB, b, dph)
        if fabs(dth) + fabs(dph) < 1e-10:
            break


cdef inline double _circle_sphere_lb(double D2, double w, double r) noexcept nogil:
    """Lower bound of the distance from a circle of radius r to the sphere of radius r
    about the other circle's centre, D2 = squared centre distance, w = its component
    along this circle's axis: |P - c|^2 = D2 + r^2 + 2 r w.u with |w.u| <= |w_perp|."""
    cdef double q = D2 - w * w
    cdef double lo, hi
    q = sqrt(q) if q > 0.0 else 0.0
    lo = sqrt(D2 + r * r - 2.0 * r * q) - r
    hi = r - sqrt(D2 + r * r + 2.0 * r * q)
    return lo if lo > hi else hi


cdef inline double _tt_circle_lb(double r, const double* c1, const double* a,
                                 const double* c2, const double* b) noexcept nogil:
    """Lower bound of the distance between two circles of radius r (centres c1, c2,
    unit normals a, b): each circle lies on the sphere of radius r about its centre and
    in its plane."""
    cdef double w[3]
    cdef double D2, wa, wb, lo, lb, sab, ab, t
    w[0] = c1[0] - c2[0]; w[1] = c1[1] - c2[1]; w[2] = c1[2] - c2[2]
    D2 = _tb_dot(w, w)
    wa = _tb_dot(w, a)
    wb = _tb_dot(w, b)
    ab = _tb_dot(a, b)
    sab = 1.0 - ab * ab
    sab = sqrt(sab) if sab > 0.0 else 0.0
    lb = fabs(wb) - r * sab          # circle A vs plane of B
    t = fabs(wa) - r * sab           # circle B vs plane of A
    if t > lb:
        lb = t
    # each circle vs the other's sphere(centre, r)
    lo = _circle_sphere_lb(D2, wa, r)
    if lo > lb: lb = lo
    lo = _circle_sphere_lb(D2, wb, r)
    if lo > lb: lb = lo
    return lb


cdef struct _RR:
    double r, WW, We1, We2, Wb, e1b, e2b, Wt1, Wt2, bt1, bt2


cdef inline double _rr_dg(const _RR* q, double co, double si) noexcept nogil:
    """(P_A - P_B).t_A at P_A(cos, sin), P_B = nearest point of circle B."""
    cdef double ww = q.WW + co * q.We1 + si * q.We2
    cdef double wb = q.Wb + co * q.e1b + si * q.e2b
    cdef double p = ww - wb * wb
    cdef double wt = -si * q.Wt1 + co * q.Wt2
    if not (p > 0.0):
        return 0.0
    return wt - (q.r / sqrt(p)) * (wt - wb * (-si * q.bt1 + co * q.bt2))


cdef inline double _rr_g(const _RR* q, double co, double si) noexcept nogil:
    """dist(P_A(cos, sin), circle B)."""
    cdef double ww = q.WW + co * q.We1 + si * q.We2
    cdef double wb = q.Wb + co * q.e1b + si * q.e2b
    cdef double p = ww - wb * wb
    p = sqrt(p) if p > 0.0 else 0.0
    p = ww - 2.0 * q.r * p + q.r * q.r
    return sqrt(p) if p > 0.0 else 0.0


cdef inline bint _tt_rim_rim(const TabletShape* s, _TT* t, const double* c1,
                             const double* a, const double* e1, const double* e2,
                             const double* c2, const double* b, const double* f1,
                             double U) noexcept nogil:
    """Critical pairs of the distance between rim circle (c1, a) of A and (c2, b) of B:
    the 1D reduction g(theta) = dist(P_A(theta), circle B) sampled at 16 angles, then
    branch and bound (below) down to the sign changes of dg/dtheta, each polished by a
    2D Newton; candidates n = +-tA x tB."""
    cdef double r = s.rim_radius
    cdef double W[3]
    cdef double g[16]
    cdef double Wt1, Wt2, bt1, bt2
    cdef double cs[16]
    cdef double sn[16]
    cdef double uA[3]
    cdef double uB[3]
    cdef double tA[3]
    cdef double tB[3]
    cdef double nc[3]
    cdef double WW, We1, We2, Wb, e1b, e2b, co, si, tmp, ww, wb, q, lc, D0, D1, D2
    cdef int k, km, i, nst, it, side, kmin, npass
    cdef _RR rq
    cdef double l0, l1, f0, f1v, lam, fm, lcs
    cdef double scs[9]
    cdef double ssn[9]
    cdef double sdg[9]
    cdef double sg[9]
    cdef int j, nj
    cdef double CD = 0.9238795325112867    # cos(2 pi / 16)
    cdef double SD = 0.3826834323650898
    W[0] = c1[0] - c2[0]; W[1] = c1[1] - c2[1]; W[2] = c1[2] - c2[2]
    Wt1 = _tb_dot(W, e1)
    Wt2 = _tb_dot(W, e2)
    bt1 = _tb_dot(b, e1)
    bt2 = _tb_dot(b, e2)
    WW = _tb_dot(W, W) + r * r
    We1 = 2.0 * r * _tb_dot(W, e1)
    We2 = 2.0 * r * _tb_dot(W, e2)
    Wb = _tb_dot(W, b)
    e1b = r * _tb_dot(e1, b)
    e2b = r * _tb_dot(e2, b)
    co = 1.0
    si = 0.0
    for k in range(16):
        cs[k] = co
        sn[k] = si
        ww = WW + co * We1 + si * We2          # |P_A - c2|^2
        wb = Wb + co * e1b + si * e2b          # (P_A - c2).b
        q = ww - wb * wb
        q = sqrt(q) if q > 0.0 else 0.0
        q = ww - 2.0 * r * q + r * r           # dist(P_A, circle B)^2
        g[k] = sqrt(q) if q > 0.0 else 0.0
        tmp = co * CD - si * SD
        si = si * CD + co * SD
        co = tmp
    # dist(P_A(theta), circle B) is r-Lipschitz in theta, so on [theta_k, theta_k+1] it
    # is >= (g_k + g_k+1 - r dtheta)/2; a critical pair that matters has |P_A-P_B| <= U
    # Branch and bound over theta.  An interval [k, k+1] of the 16-sample grid is kept
    # only if it can come within U (Lipschitz bound); a kept interval is re-sampled at 9
    # points along its chord (sub-step <= 1.02 dtheta/8) and, again where the Lipschitz
    # bound allows, every sign change of dg (a critical point of g = a near-near critical
    # pair: minima for shallow overlaps and gaps, saddles of the distance for deep
    # rim-rim overlaps) is located by Illinois regula falsi, and every local minimum of
    # |dg| without a sign change (a near-double root) gets a Newton start; each result is
    # polished by the 2D Newton and gives the candidates n = +-tA x tB.
    rq.r = r; rq.WW = WW; rq.We1 = We1; rq.We2 = We2; rq.Wb = Wb; rq.e1b = e1b
    rq.e2b = e2b; rq.Wt1 = Wt1; rq.Wt2 = Wt2; rq.bt1 = bt1; rq.bt2 = bt2
    lc = 2.0 * U + r * 0.39269908169872414   # 2U + r dtheta
    lcs = 2.0 * U + r * 0.39269908169872414 * 0.1275
    npass = 0
    kmin = 0
    for k in range(16):
        if g[k] < g[kmin]:
            kmin = k
    for i in range(17):
        if i < 16:
            k = i
            km = (k + 1) & 15
            if g[k] + g[km] > lc:
                continue
            npass += 1
            for j in range(9):
                lam = 0.125 * j
                co = (1.0 - lam) * cs[k] + lam * cs[km]
                si = (1.0 - lam) * sn[k] + lam * sn[km]
                tmp = 1.0 / sqrt(co * co + si * si)
                co *= tmp; si *= tmp
                scs[j] = co; ssn[j] = si
                sdg[j] = _rr_dg(&rq, co, si)
                sg[j] = _rr_g(&rq, co, si)
            nj = 8
        else:
            # nothing kept although the pair may come close (flat g of coaxial circles):
            # one Newton run from the lowest sample
            if npass > 0 or not (g[kmin] <= U + 0.5 * r * 0.39269908169872414):
                break
            k = kmin
            km = k
            scs[0] = cs[k]; ssn[0] = sn[k]
            nj = 0
        for j in range(nj + 1):
            if nj == 0:
                co = scs[0]; si = ssn[0]
            elif j < nj:
                if sg[j] + sg[j + 1] > lcs:
                    continue
                if not ((sdg[j] < 0.0) != (sdg[j + 1] < 0.0) or sdg[j] == 0.0):
                    # no sign change: Newton start only at a local minimum of |dg|
                    if j == 0 or fabs(sdg[j]) > fabs(sdg[j + 1]) or fabs(sdg[j]) > fabs(sdg[j - 1]):
                        continue
                    if (sdg[j] < 0.0) != (sdg[j - 1] < 0.0):
                        continue
                    co = scs[j]; si = ssn[j]
                else:
                    # Illinois on the chord parameter between sub-samples j and j+1
                    l0 = 0.125 * j; l1 = l0 + 0.125; f0 = sdg[j]; f1v = sdg[j + 1]
                    side = 0
                    co = scs[j]; si = ssn[j]
                    for it in range(40):
                        if f0 == f1v:
                            lam = 0.5 * (l0 + l1)
                        else:
                            lam = l0 - f0 * (l1 - l0) / (f1v - f0)
                        if not (lam > l0 and lam < l1):
                            lam = 0.5 * (l0 + l1)
                        co = (1.0 - lam) * cs[k] + lam * cs[km]
                        si = (1.0 - lam) * sn[k] + lam * sn[km]
                        tmp = 1.0 / sqrt(co * co + si * si)
                        co *= tmp; si *= tmp
                        fm = _rr_dg(&rq, co, si)
                        if (fm < 0.0) == (f0 < 0.0):
                            l0 = lam; f0 = fm
                            if side == -1:
                                f1v *= 0.5
                            side = -1
                        else:
                            l1 = lam; f1v = fm
                            if side == 1:
                                f0 *= 0.5
                            side = 1
                        if l1 - l0 < 1e-13 or fm == 0.0:
                            break
            else:
                continue
            uA[0] = co * e1[0] + si * e2[0]
            uA[1] = co * e1[1] + si * e2[1]
            uA[2] = co * e1[2] + si * e2[2]
            _tt_rr_newton(r, c1, a, c2, b, f1, uA, uB, tA, tB)
            _tb_cross(tA, tB, nc)
            if _tb_unit(nc) < 1e-9:          # parallel tangents: chord between the points
                nc[0] = c2[0] + r * uB[0] - c1[0] - r * uA[0]
                nc[1] = c2[1] + r * uB[1] - c1[1] - r * uA[1]
                nc[2] = c2[2] + r * uB[2] - c1[2] - r * uA[2]
            if _tt_eval(s, t, nc[0], nc[1], nc[2]):
                return 1
            if _tt_eval(s, t, -nc[0], -nc[1], -nc[2]):
                return 1
    return 0


cdef inline void _tt_points(const TabletShape* s, const double* xa, const double* a,
                            const double* xb, const double* b, const double* n,
                            double* PA, double* PB, int* fa, int* fb) noexcept nogil:
    """Support points of A in n and of B in -n (world); a flat face's point is placed
    under the other body's point (clipped to the face)."""
    cdef double m[3]
    cdef double fc[3]
    cdef double fcb[3]
    cdef double q[3]
    cdef double ca = _tb_dot(n, a)
    cdef double cb = -_tb_dot(n, b)
    cdef double sg
    cdef bint face_a, face_b
    m[0] = -n[0]; m[1] = -n[1]; m[2] = -n[2]
    fa[0] = _tb_feat(s, ca)
    fb[0] = _tb_feat(s, cb)
    _tb_offset(s, a, n, ca, fa[0], PA)
    _tb_offset(s, b, m, cb, fb[0], PB)
    PA[0] += xa[0]; PA[1] += xa[1]; PA[2] += xa[2]
    PB[0] += xb[0]; PB[1] += xb[1]; PB[2] += xb[2]
    if s.flat:
        face_a = fa[0] == FEAT_TOP_CAP or fa[0] == FEAT_BOTTOM_CAP
        face_b = fb[0] == FEAT_TOP_CAP or fb[0] == FEAT_BOTTOM_CAP
        if face_a and face_b:
            # parallel faces: centre of the two face centres, on each face, clipped
            q[0] = 0.5 * (PA[0] + PB[0]); q[1] = 0.5 * (PA[1] + PB[1])
            q[2] = 0.5 * (PA[2] + PB[2])
            fc[0] = PA[0]; fc[1] = PA[1]; fc[2] = PA[2]
            fcb[0] = PB[0]; fcb[1] = PB[1]; fcb[2] = PB[2]
            _tb_clip_to_face(s, fc, a, q, PA)
            _tb_clip_to_face(s, fcb, b, PA, PB)
            _tb_clip_to_face(s, fc, a, PB, PA)
        elif face_a:
            fc[0] = PA[0]; fc[1] = PA[1]; fc[2] = PA[2]
            _tb_clip_to_face(s, fc, a, PB, PA)
        elif face_b:
            fc[0] = PB[0]; fc[1] = PB[1]; fc[2] = PB[2]
            _tb_clip_to_face(s, fc, b, PA, PB)


cdef inline bint _tt_rr_excluded(const _TT* t, double rp2, double rq, double he, double dd,
                                 double da, double db, double ab, double si,
                                 double sj) noexcept nogil:
    """1 when the rim-rim bound 2 r p - |G| (see _tt_search, step 5) is >= best;
    rp2 = 2 r p, rq = r q, rims at si he a (A) and d + sj he b (B), so
    G = c (si a - sj b) - d with c = r q + he, and |G|^2 follows from the invariants."""
    cdef double c = rq + he
    cdef double g2 = c * c * (2.0 - 2.0 * si * sj * ab) + dd - 2.0 * c * (si * da - sj * db)
    cdef double e = rp2 - t.best
    return e >= 0.0 and g2 <= e * e * (1.0 - 1e-12)


cdef inline bint _tt_rim_patch_may(const TabletShape* s, const _TT* t, double wa, double ww,
                                   double Rp, double side) noexcept nogil:
    """The near-branch rejections of _tt_rim_patch that need only wa = w.ax and
    ww = |w|^2 (w = patch centre - rim centre), from the pose invariants; 0 means that
    piece cannot give a candidate, 1 means _tt_rim_patch must look (slack 1e-12 keeps it
    conservative against the rounding of the expanded squares)."""
    cdef double r = s.rim_radius, k, q
    cdef double rho2 = ww - wa * wa
    if side != 0.0 and side * wa < -1e-12 * r:
        return 0
    if not (rho2 > r * r * (1.0 - 1e-12)):
        return 0
    k = Rp - t.best
    q = ww + r * r - k * k
    if k >= 0.0 and (q <= -1e-12 * r * r or q * q <= 4.0 * r * r * rho2 * (1.0 - 1e-12)):
        return 0
    return 1


cdef inline bint _tt_search(const TabletShape* s, _TT* t, const double* xa,
                            const double* Ra, const double* xb, const double* Rb,
                            const double* n_hint) noexcept nogil:
    """Minimise f over the candidate set; returns 1 as soon as f < exit_below."""
    cdef double PA[3]
    cdef double PB[3]
    cdef double ca[3]
    cdef double cb[3]
    cdef double ea1[3]
    cdef double ea2[3]
    cdef double eb1[3]
    cdef double cpa[3]
    cdef double cpb[3]
    cdef double D[3]
    cdef double sgi, sgj, Rpj, U, lb, side, q, dd, da, db, ab
    cdef int i, j, fa, fb, nrim, npatch_lo, npatch_hi, live
    cdef double r = s.rim_radius
    cdef double he = s.half_edge
    cdef bint deep
    # Closed forms instead of evaluations.  For a feature pair (FA, FB) let F(n) be f with
    # h_A, h_B replaced by the supports of the features' own sets (cap / band ball, rim
    # circle).  The tablet lies in each of its balls and contains its rims, so
    # h_ball >= h_tablet everywhere and h_circle <= h_tablet, each with equality exactly
    # in the feature's region of directions (docs/physics.md §2).  Soundness: at a stationary
    # direction n of F whose rim features (if any) have n in their regions, F(n) >= f(n)
    # >= min f, so its closed-form value is an upper bound needing no support evaluation.
    # Completeness: per body the difference |h_feature - h_tablet| >= 0 vanishes on the
    # feature's closed region, so where h_tablet is differentiable (everywhere for curved
    # tablets; away from n = +-a, +-b for flat faces, which are evaluated) the gradients
    # agree there; the global minimiser n* (grad f = 0) is thus a stationary point of F
    # for the pair whose closed region pair holds it.  Taking a patch feature whenever n*
    # is on (or within rounding of) a patch region, that pair's candidate passes the rim
    # tests and its value is min f (its normal may differ only by a tie: f <= F = min f
    # there).  Rim-rim candidates are evaluated (f).
    # 1. warm start and centre line: one or two evaluations reject separated pairs
    if _tt_eval(s, t, n_hint[0], n_hint[1], n_hint[2]):
        return 1
    if _tt_eval(s, t, t.d[0], t.d[1], t.d[2]):
        return 1
    # 2. flat faces: f has kinks at the face normals (not stationary points): evaluate
    if s.flat:
        if _tt_eval(s, t, t.a[0], t.a[1], t.a[2]): return 1
        if _tt_eval(s, t, -t.a[0], -t.a[1], -t.a[2]): return 1
        if _tt_eval(s, t, t.b[0], t.b[1], t.b[2]): return 1
        if _tt_eval(s, t, -t.b[0], -t.b[1], -t.b[2]): return 1
    # Every screening test below needs only the four invariants of the relative pose of
    # two bodies of revolution, |d|^2, d.a, d.b and a.b: a feature centre of A is x_A + u a
    # and one of B is x_B + v b, so centre differences are d + v b - u a and their
    # squared lengths and axial components are polynomials in these.  Only the pieces that
    # survive build vectors.  (Expanded squares lose ~1e-16 of the largest term; a test
    # that flips on that margin changes the result by as little.)
    dd = _tb_dot(t.d, t.d)
    da = _tb_dot(t.d, t.a)
    db = _tb_dot(t.d, t.b)
    ab = _tb_dot(t.a, t.b)
    # 3. patch-patch: sphere centres relative to x_A.  index 0 top cap, 1 band, 2 bottom;
    #    F(n) = R_i + R_j - n.(c_B - c_A), minimum R_i + R_j - |c_B - c_A| at unit(c_B - c_A)
    npatch_lo = 1 if s.flat else 0
    npatch_hi = 2 if s.flat else 3
    for i in range(npatch_lo, npatch_hi):
        sgi = <double>(i - 1) * s.Z          # top cap centre at -Z a, bottom at +Z a
        for j in range(npatch_lo, npatch_hi):
            sgj = <double>(j - 1) * s.Z
            # skip (no square root) unless R_i + R_j - |D| < best, D = d + sgj b - sgi a
            lb = (s.R1 if i == 1 else s.R2) + (s.R1 if j == 1 else s.R2)
            if lb > t.best:
                U = (dd + sgi * sgi + sgj * sgj + 2.0 * (sgj * db - sgi * da - sgi * sgj * ab))
                if U * (1.0 - 1e-12) <= (lb - t.best) * (lb - t.best):
                    continue
            D[0] = t.d[0] + sgj * t.b[0] - sgi * t.a[0]
            D[1] = t.d[1] + sgj * t.b[1] - sgi * t.a[1]
            D[2] = t.d[2] + sgj * t.b[2] - sgi * t.a[2]
            U = _tb_dot(D, D)
            if (lb > t.best and U <= (lb - t.best) * (lb - t.best)) or U == 0.0:
                continue
            U = sqrt(U)
            if _tt_take(t, lb - U, D[0] / U, D[1] / U, D[2] / U):
                return 1
    # 4. rim-patch and patch-rim
    ea1[0] = Ra[0]; ea1[1] = Ra[3]; ea1[2] = Ra[6]
    ea2[0] = Ra[1]; ea2[1] = Ra[4]; ea2[2] = Ra[7]
    eb1[0] = Rb[0]; eb1[1] = Rb[3]; eb1[2] = Rb[6]
    nrim = 1 if he == 0.0 else 2
    deep = 0
    while True:
        for i in range(nrim):
            sgi = he if i == 0 else -he
            side = 0.0 if he == 0.0 else (1.0 if i == 0 else -1.0)
            ca[0] = sgi * t.a[0]; ca[1] = sgi * t.a[1]; ca[2] = sgi * t.a[2]
            cb[0] = t.d[0] + sgi * t.b[0]; cb[1] = t.d[1] + sgi * t.b[1]
            cb[2] = t.d[2] + sgi * t.b[2]
            for j in range(npatch_lo, npatch_hi):
                sgj = <double>(j - 1) * s.Z
                Rpj = s.R1 if j == 1 else s.R2
                if deep and not (t.best > Rpj):
                    continue
                # rim i of A against patch j of B: w = c_patch - c_rim = d + sgj b - sgi a
                if deep or _tt_rim_patch_may(s, t, da + sgj * ab - sgi,
                                             dd + sgj * sgj + sgi * sgi
                                             + 2.0 * (sgj * db - sgi * da - sgi * sgj * ab),
                                             Rpj, side):
                    cpb[0] = t.d[0] + sgj * t.b[0]; cpb[1] = t.d[1] + sgj * t.b[1]
                    cpb[2] = t.d[2] + sgj * t.b[2]
                    if _tt_rim_patch(s, t, ca, t.a, ea1, cpb, Rpj, side, 1, deep):
                        return 1
                # patch j of A against rim i of B: w = -(d + sgj a + sgi b)
                if deep or _tt_rim_patch_may(s, t, -(db + sgj * ab + sgi),
                                             dd + sgj * sgj + sgi * sgi
                                             + 2.0 * (sgj * da + sgi * db + sgj * sgi * ab),
                                             Rpj, side):
                    cpa[0] = -sgj * t.a[0]; cpa[1] = -sgj * t.a[1]; cpa[2] = -sgj * t.a[2]
                    if _tt_rim_patch(s, t, cb, t.b, eb1, cpa, Rpj, side, 0, deep):
                        return 1
        if deep or not (t.best > s.R1):
            break
        deep = 1
    # 5. rim-rim.  First a bound in closed form: in rim i's region (side_i n.a = c in
    #    [sin_alpha, chi]) its support is r sqrt(1 - c^2) + n.c_i, and sqrt(1 - c^2) is
    #    concave, so it is >= its chord p + q c through (sin_alpha, cos_alpha) and
    #    (chi, sin_beta) (cos_alpha = r/R1, sin_beta = r/R2).  Hence, over the region
    #    pair, f >= 2 r p + n.G >= 2 r p - |G|,  G = r q (side_i a - side_j b) - Δ_ij,
    #    Δ_ij = rim centre of B - rim centre of A (each rim acts as a ball of radius r p
    #    on its axis); the pair is skipped when that is >= best.  A lens' single rim
    #    has both sides, so it is skipped only if all four side pairs are.
    #    (A rim region narrower than 1e-6 in c gets no bound: q would be ill-conditioned.)
    q = (1.0 if s.flat else s.cos_beta) - s.sin_alpha
    if q > 1e-6:
        q = ((0.0 if s.flat else r / s.R2) - r / s.R1) / q
        lb = 2.0 * r * (r / s.R1 - q * s.sin_alpha)   # 2 r p
    else:
        q = 0.0
        lb = -1e300                                   # excludes nothing
    q = r * q                                         # r q
    live = 0
    for i in range(nrim):
        for j in range(nrim):
            if he == 0.0:
                if (_tt_rr_excluded(t, lb, q, he, dd, da, db, ab, 1.0, 1.0)
                        and _tt_rr_excluded(t, lb, q, he, dd, da, db, ab, 1.0, -1.0)
                        and _tt_rr_excluded(t, lb, q, he, dd, da, db, ab, -1.0, 1.0)
                        and _tt_rr_excluded(t, lb, q, he, dd, da, db, ab, -1.0, -1.0)):
                    continue
            elif _tt_rr_excluded(t, lb, q, he, dd, da, db, ab,
                                 1.0 if i == 0 else -1.0, 1.0 if j == 0 else -1.0):
                continue
            live |= 1 << (2 * i + j)
    if live == 0:
        return 0
    #    Then gated by U = |P_A - P_B| at the best normal so far: U >= depth when
    #    overlapping and U >= gap when separated, and a rim-rim stationary value is
    #    +-|P_A - P_B| >= +-(circle-circle distance)
    _tt_points(s, xa, t.a, xb, t.b, t.nb, t.pa, t.pb, &t.fa, &t.fb)
    t.pts_valid = 1                 # the caller reuses them unless rim-rim moves nb
    D[0] = t.pa[0] - t.pb[0]; D[1] = t.pa[1] - t.pb[1]; D[2] = t.pa[2] - t.pb[2]
    U = sqrt(_tb_dot(D, D)) * (1.0 + 1e-12) + 1e-15 * r
    for i in range(nrim):
        sgi = he if i == 0 else -he
        ca[0] = sgi * t.a[0]; ca[1] = sgi * t.a[1]; ca[2] = sgi * t.a[2]
        for j in range(nrim):
            if not (live >> (2 * i + j)) & 1:
                continue
            sgj = he if j == 0 else -he
            cb[0] = t.d[0] + sgj * t.b[0]; cb[1] = t.d[1] + sgj * t.b[1]
            cb[2] = t.d[2] + sgj * t.b[2]
            lb = _tt_circle_lb(r, ca, t.a, cb, t.b)
            if lb > U:
                continue
            if _tt_rim_rim(s, t, ca, t.a, ea1, ea2, cb, t.b, eb1, U):
                return 1
    return 0


cdef inline void _tt_fill(const TabletShape* s, double depth, const double* n,
                          const double* PA, const double* PB, int fa, int fb, double* n_hint,
                          Contact* c) noexcept nogil:
    """The Contact of a found (depth, normal, support points, features); the hint
    becomes the normal."""
    n_hint[0] = n[0]; n_hint[1] = n[1]; n_hint[2] = n[2]
    c.depth = depth
    c.normal[0] = n[0]; c.normal[1] = n[1]; c.normal[2] = n[2]
    c.point[0] = 0.5 * (PA[0] + PB[0])
    c.point[1] = 0.5 * (PA[1] + PB[1])
    c.point[2] = 0.5 * (PA[2] + PB[2])
    c.feature_a = fa
    c.feature_b = fb
    c.pair_class = _tb_pair_class(fa, fb)
    c.radius_a = _tb_feat_radius(s, fa)
    c.radius_b = _tb_feat_radius(s, fb)


cdef inline bint tablet_tablet_ex(const TabletShape* s, const double* xa, const double* Ra,
                                  const double* xb, const double* Rb, double* n_hint,
                                  Contact* c, double reject_gap) noexcept nogil:
    """tablet_tablet with a tunable early exit: the search stops (returns 0, depth = that
    f, an upper bound of the signed distance) as soon as a direction with
    f < -reject_gap is found.  reject_gap = 0 is tablet_tablet; with reject_gap > 0 every
    pair whose gap is below reject_gap gets its exact depth = -gap (liquid bridges) and a
    full Contact (normal, points, features) even though it returns 0."""
    cdef _TT t
    cdef double PA[3]
    cdef double PB[3]
    cdef int fa, fb
    t.a[0] = Ra[2]; t.a[1] = Ra[5]; t.a[2] = Ra[8]
    t.b[0] = Rb[2]; t.b[1] = Rb[5]; t.b[2] = Rb[8]
    t.d[0] = xb[0] - xa[0]; t.d[1] = xb[1] - xa[1]; t.d[2] = xb[2] - xa[2]
    t.best = 1e300
    t.nb[0] = 0.0; t.nb[1] = 0.0; t.nb[2] = 1.0
    t.exit_below = -reject_gap
    t.nevals = 0
    t.closed_exit = 0
    t.pts_valid = 0
    if _tt_search(s, &t, xa, Ra, xb, Rb, n_hint):
        n_hint[0] = t.nb[0]; n_hint[1] = t.nb[1]; n_hint[2] = t.nb[2]
        if t.closed_exit:        # report f(nb) itself (<= the closed-form value)
            t.best = 1e300
            _tt_eval_u(s, &t, t.nb[0], t.nb[1], t.nb[2])
        c.depth = t.best
        c.normal[0] = t.nb[0]; c.normal[1] = t.nb[1]; c.normal[2] = t.nb[2]
        return 0
    if t.pts_valid:
        PA[0] = t.pa[0]; PA[1] = t.pa[1]; PA[2] = t.pa[2]
        PB[0] = t.pb[0]; PB[1] = t.pb[1]; PB[2] = t.pb[2]
        fa = t.fa; fb = t.fb
    else:
        _tt_points(s, xa, t.a, xb, t.b, t.nb, PA, PB, &fa, &fb)
    _tt_fill(s, t.best, t.nb, PA, PB, fa, fb, n_hint, c)
    return t.best > 0.0


cdef inline bint tablet_tablet(const TabletShape* s, const double* xa, const double* Ra,
                               const double* xb, const double* Rb, double* n_hint,
                               Contact* c) noexcept nogil:
    """Exact overlap test of two tablets of the same shape.  Returns 1 if depth > 0 and
    fills *c; else 0 with c.depth = f at a separating direction (>= -gap) and c.normal =
    that direction.  n_hint (3 doubles, zero = none) is read as a candidate normal and
    overwritten with the found (or separating) direction."""
    return tablet_tablet_ex(s, xa, Ra, xb, Rb, n_hint, c, 0.0)


# ---------------------------------------------------------------- tablet - tablet, coherent
# A contact lasts thousands of steps with the same feature pair, so the engine keeps, per
# pair, a certificate that lets most steps skip the candidate search (tablet_tablet_cached).
# The sphere of directions is the union of the 25 region pairs (A region x B region, each
# of top cap, band, bottom cap, top rim, bottom rim).  Over each region pair P, f has a
# closed-form lower bound LB_P:
#   patch-patch (i, j):  f = F_ij there, and F_ij >= its minimum over the sphere,
#                        LB = R_i + R_j - |c_Bj - c_Ai|;
#   a rim (side s):      its support there is >= that of the ball of radius r p centred at
#                        s (h_e + r q) a (the chord bound of _tt_search, step 5), so
#                        LB = r p + R_j - |...| (rim-patch) or 2 r p - |...| (rim-rim),
#                        the distance between the two balls' centres; where that is not
#                        enough, the same over the rim's sub-zones (tighter chords), and
#                        the exact rim bounds: the rim's own circle against the other
#                        feature's ball, least over the rim's region in closed form
#                        (_tt_circle_ball_lb; for rim-rim against the other rim's
#                        sub-zone balls), the largest of these kept.
# Every chord-type LB is a distance between points x + u a or x + v b with |u|, |v| <= K,
# so it moves by at most delta = |d - d0| + K (|a - a0| + |b - b0|) since the pose
# (d0, a0, b0) at which it was taken; an exact rim bound by the same with its own, larger
# K for the rim's body (half_edge + the ball's distance from the rim centre).  The winning piece W (found by a full search, identified by the support
# features at the normal) gives an upper bound v_W = F_W(n_W) >= f(n_W) (patch-patch: the
# balls contain the tablet; rim-patch: only when n_W is in the rim's region) that is also
# the least value of F_W over the sphere (rim-patch: when the patch centre lies outside the
# rim cylinder, where the nearest disc point is on the circle).  So whenever
#     v_W(now) <= min_{P != W} LB_P(d0, a0, b0) - delta,
# f* = min f >= min(v_W, that) = v_W >= f(n_W) >= f*: the closed form IS the signed
# distance, and no other candidate needs looking at.  Otherwise: a full search, which
# renews the certificate.  Flat-faced tablets and rim-rim winners always search.
# A separated pair is certified the same way: f(n0) < 0 at the direction n0 that proved
# the separation means gap >= -f(n0), and f(n0) grows by at most |d - d0| + rb (|a - a0| +
# |b - b0|) (a body point moves by at most |a - a0| times its distance from the centre
# when the axis turns from a0 to a), so the pair needs no look until that reaches -f(n0).
# When the drift has used up the margin the bounds are renewed at the current pose.  Each
# piece's own LB, kept in the pair's second array (at 5 ia + ib, with its K_A and K_B at
# TT_PIECE_SLOTS and 2 TT_PIECE_SLOTS further on; read only at renewals, so the per-step
# check's row stays small), moves by at most |d - d0| + K_A |a - a0| + K_B |b - b0| (K = 0
# for the band's ball, which sits at the centre), so a renewal only
# recomputes the pieces whose kept bound, so lowered, has come within _tt_headroom() of v;
# the others keep the lowered value (valid at the new pose by the triangle inequality).
# Most renewals are of a certificate held by one or two "near" pieces (a contact close to
# a region's edge): those pieces are kept by index, and the least of the others ("far")
# with its drift constants, all at the pose of the last full pass; while the far bound,
# lowered by its drift, stays above v + headroom, a renewal recomputes only the near
# pieces (_tt_renew_near) instead of going through all 24.
# Cache layout (TT_CACHE doubles per pair): [0] winner code (0 = none, < 0: steps to wait
# before trying to certify again, TT_APART: separated by a gap of at least [1]), [1] margin
# min_{P != W} LB_P, [2:5] d0, [5:8] a0, [8:11] b0, [11] how the last call went
# (TT_BY_BOUND, TT_BY_RENEWED_BOUND, TT_BY_SEARCH; for tests and profiling), [12:14] the
# margin's drift constants Ka, Kb of A's and B's axis (drift_K, or larger when an exact
# rim bound is among the pieces).

cdef enum:
    TT_CACHE = 14
    TT_PIECE_SLOTS = 25    # the kept piece bounds (a second per-pair array), then their
    TT_PIECE_ROW = 90      # drift constants Ka (at 25 + piece) and Kb (at 50 + piece), then
                           # the last full pass's pose, far bound and near pieces (TT_PR_*)
    TT_BY_SEARCH = 0
    TT_BY_BOUND = 1
    TT_BY_RENEWED_BOUND = 2
    TT_RETRY_AFTER = 16    # steps of plain search after a failed certification
    TT_APART = 100


cdef inline double _tt_headroom() noexcept nogil:
    """TT_HEADROOM, in R1: a renewal recomputes a piece's bound once its kept value is
    within this of v (smaller: cheaper renewals, more of them)."""
    return 0.002


cdef inline double _tt_chord(const TabletShape* s, double* rq) noexcept nogil:
    """r p of the rim chord bound (and r q into rq); < -1e299 when the rim region is too
    narrow for it (no certificate then)."""
    cdef double r = s.rim_radius
    cdef double q = (1.0 if s.flat else s.cos_beta) - s.sin_alpha
    if s.flat or not (q > 1e-6):
        rq[0] = 0.0
        return -1e300
    q = ((r / s.R2) - r / s.R1) / q
    rq[0] = r * q
    return r * (r / s.R1 - q * s.sin_alpha)


cdef inline double _tt_dist3(double x0, double x1, double x2) noexcept nogil:
    return sqrt(x0 * x0 + x1 * x1 + x2 * x2)


cdef inline void _tt_region(const TabletShape* s, int f, double* lo, double* hi) noexcept nogil:
    """Region of feature f as an interval of c = n.axis (non-flat tablets)."""
    if f == FEAT_TOP_CAP:
        lo[0] = s.cos_beta; hi[0] = 1.0
    elif f == FEAT_BAND:
        lo[0] = -s.sin_alpha; hi[0] = s.sin_alpha
    elif f == FEAT_BOTTOM_CAP:
        lo[0] = -1.0; hi[0] = -s.cos_beta
    elif f == FEAT_TOP_RIM:
        lo[0] = s.sin_alpha; hi[0] = s.cos_beta
    else:
        lo[0] = -s.cos_beta; hi[0] = -s.sin_alpha


cdef inline double _tt_zone_max(double e, double ce, double lo, double hi) noexcept nogil:
    """max of n.E over unit n with n.axis in [lo, hi], where e = |E| and ce = E.axis / e:
    E itself if its latitude is in the zone, else the nearest latitude in its meridian."""
    cdef double cs, p, q
    if ce >= lo and ce <= hi:
        return e
    cs = lo if ce < lo else hi
    p = 1.0 - ce * ce
    q = 1.0 - cs * cs
    p = sqrt(p) if p > 0.0 else 0.0
    q = sqrt(q) if q > 0.0 else 0.0
    return e * (ce * cs + p * q)


cdef inline double _tt_piece_lb(const TabletShape* s, int fa, int fb, const double* d,
                                const double* a, const double* b, double rp,
                                double rq, double enough) noexcept nogil:
    """LB of f over the region pair (fa, fb) (see above): with each feature's ball (centre
    u a, v b; radii ra, rb), f >= ra + rb - n.E there, E = d + v b - u a, and n.E is at most
    its largest value over A's zone of directions, and over B's (for -n).  When the
    unrestricted ra + rb - |E| already reaches `enough` it is returned as it is."""
    cdef double u, v, ra, rb, e, lo, hi, ma, mb
    cdef double E[3]
    if fa <= FEAT_BOTTOM_CAP:
        u = <double>(fa - 1) * s.Z
        ra = s.R1 if fa == FEAT_BAND else s.R2
    else:
        u = (1.0 if fa == FEAT_TOP_RIM else -1.0) * (s.half_edge + rq)
        ra = rp
    if fb <= FEAT_BOTTOM_CAP:
        v = <double>(fb - 1) * s.Z
        rb = s.R1 if fb == FEAT_BAND else s.R2
    else:
        v = (1.0 if fb == FEAT_TOP_RIM else -1.0) * (s.half_edge + rq)
        rb = rp
    E[0] = d[0] + v * b[0] - u * a[0]
    E[1] = d[1] + v * b[1] - u * a[1]
    E[2] = d[2] + v * b[2] - u * a[2]
    e = sqrt(_tb_dot(E, E))
    if not (e > 0.0) or ra + rb - e >= enough:
        return ra + rb - e
    _tt_region(s, fa, &lo, &hi)
    ma = _tt_zone_max(e, _tb_dot(E, a) / e, lo, hi)
    _tt_region(s, fb, &lo, &hi)                 # for -n: n.b in [-hi, -lo]
    mb = _tt_zone_max(e, _tb_dot(E, b) / e, -hi, -lo)
    return ra + rb - (ma if ma < mb else mb)


cdef inline void tablet_shape_finish(TabletShape* s) noexcept nogil:
    """Fill the rim sub-zone chord bounds (rim_sub_*) from the other fields.  The rim's
    support h(c) = half_edge c + r sqrt(1 - c^2) is concave in c, so on each band its
    chord u c + rho lies below it; the slopes run from 0 (band side) to -Z (cap side), so
    |u| <= Z and the drift bound of the certificate (K >= Z) covers them."""
    cdef double t0, t1, c0, c1, h0, h1
    cdef double r = s.rim_radius
    cdef int k
    t0 = asin(s.sin_alpha)
    t1 = asin(s.cos_beta if s.cos_beta < 1.0 else 1.0)
    for k in range(RIM_SUBZONES):
        c0 = sin(t0 + (t1 - t0) * k / <double>RIM_SUBZONES)
        c1 = sin(t0 + (t1 - t0) * (k + 1) / <double>RIM_SUBZONES)
        if k == RIM_SUBZONES - 1:
            c1 = s.cos_beta
        if k == 0:
            c0 = s.sin_alpha
        h0 = s.half_edge * c0 + r * sqrt(1.0 - c0 * c0)
        h1 = s.half_edge * c1 + r * sqrt(1.0 - c1 * c1)
        s.rim_sub_lo[k] = c0
        s.rim_sub_hi[k] = c1
        s.rim_sub_u[k] = (h1 - h0) / (c1 - c0) if c1 - c0 > 1e-12 else 0.0
        s.rim_sub_rho[k] = h0 - s.rim_sub_u[k] * c0
    s.chord_rp = _tt_chord(s, &s.chord_rq)
    s.cos_alpha = r / s.R1
    s.sin_beta = 0.0 if s.flat else r / s.R2
    for k in range(5):
        s.feat_radius[k] = 0.0; s.ball_u[k] = 0.0; s.ball_R[k] = 0.0
    s.feat_radius[FEAT_BAND] = s.R1
    s.feat_radius[FEAT_TOP_CAP] = 1e300 if s.flat else s.R2
    s.feat_radius[FEAT_BOTTOM_CAP] = s.feat_radius[FEAT_TOP_CAP]
    s.ball_u[FEAT_TOP_CAP] = -s.Z; s.ball_u[FEAT_BOTTOM_CAP] = s.Z
    s.ball_R[FEAT_BAND] = s.R1; s.ball_R[FEAT_TOP_CAP] = s.R2; s.ball_R[FEAT_BOTTOM_CAP] = s.R2
    s.drift_K = s.Z
    if fabs(s.half_edge + s.chord_rq) > s.drift_K:
        s.drift_K = fabs(s.half_edge + s.chord_rq)


cdef inline void _tt_sub_piece(const TabletShape* s, int f, int k,
                               double* u, double* rho, double* lo, double* hi) noexcept nogil:
    """Feature f's k-th bounding piece: centre offset u along the axis, radius rho, zone
    [lo, hi] of c.  A patch is one piece (its own sphere); a rim has RIM_SUBZONES."""
    if f <= FEAT_BOTTOM_CAP:
        u[0] = <double>(f - 1) * s.Z
        rho[0] = s.R1 if f == FEAT_BAND else s.R2
    elif f == FEAT_TOP_RIM:
        u[0] = s.rim_sub_u[k]; rho[0] = s.rim_sub_rho[k]
        lo[0] = s.rim_sub_lo[k]; hi[0] = s.rim_sub_hi[k]
        return
    else:
        u[0] = -s.rim_sub_u[k]; rho[0] = s.rim_sub_rho[k]
        lo[0] = -s.rim_sub_hi[k]; hi[0] = -s.rim_sub_lo[k]
        return
    _tt_region(s, f, lo, hi)


cdef inline double _tt_refined_lb(const TabletShape* s, int fa, int fb, const double* d,
                                  const double* a, const double* b, double v) noexcept nogil:
    """The LB of region pair (fa, fb) with each rim's region cut into its sub-zones (the
    chord bound of a narrower band is tighter: its gap below the rim's support shrinks
    with the square of the band's width): the least sub-piece LB, f >= rho_a + rho_b -
    n.E over each sub-piece as in _tt_piece_lb.  Stops at the first one below v."""
    cdef double ua, ra, loa, hia, ub, rb, lob, hib, e, ma, mb, lb, m = 1e300
    cdef double E[3]
    cdef int i, j
    cdef int na = RIM_SUBZONES if fa > FEAT_BOTTOM_CAP else 1
    cdef int nb = RIM_SUBZONES if fb > FEAT_BOTTOM_CAP else 1
    for i in range(na):
        _tt_sub_piece(s, fa, i, &ua, &ra, &loa, &hia)
        for j in range(nb):
            _tt_sub_piece(s, fb, j, &ub, &rb, &lob, &hib)
            E[0] = d[0] + ub * b[0] - ua * a[0]
            E[1] = d[1] + ub * b[1] - ua * a[1]
            E[2] = d[2] + ub * b[2] - ua * a[2]
            e = sqrt(_tb_dot(E, E))
            if not (e > 0.0):
                lb = ra + rb - e
            else:
                ma = _tt_zone_max(e, _tb_dot(E, a) / e, loa, hia)
                mb = _tt_zone_max(e, _tb_dot(E, b) / e, -hib, -lob)
                lb = ra + rb - (ma if ma < mb else mb)
            if lb < m:
                m = lb
                if m < v:
                    return m
    return m


cdef inline double _tt_circle_ball_lb(const TabletShape* s, const double* ax, double sg,
                                     const double* E, double R, double* K) noexcept nogil:
    """The least value, over the directions n in a rim's region, of R + r s - n.E: f with
    the rim's own support (its circle, centre C, axis ax, side sg) and a ball of radius R
    centred at C + E for the other body's feature, that ball's region ignored (which only
    lowers it).  Exact for the rim: no chord sag.  At latitude c = sg n.ax (s = sqrt(1 -
    c^2)) in the region [sin_alpha, cos_beta], with rho = |E_perp| and e = sg E.ax,
    n.E <= c e + s rho, with equality at n's best azimuth; so over c it is the sinusoid
    R + s (r - rho) - c e, least at an end of the region or at its one interior minimum
    R - sqrt(e^2 + (rho - r)^2) (R minus the nearest rim point's distance).  It is
    1-Lipschitz in (rho, e), hence in E, and unchanged by turning E and ax together, so
    from the pose where E0 was taken it moves by at most |E - E0| + |E0| |ax - ax0|:
    *K = half_edge + |E0| is the drift constant of the rim's body."""
    cdef double e, rho2, k, g, gh, q
    cdef double r = s.rim_radius
    e = _tb_dot(E, ax)
    rho2 = _tb_dot(E, E)
    K[0] = s.half_edge + sqrt(rho2)
    # |E_perp| from its components (the expanded |E|^2 - e^2 loses digits near the axis)
    g = E[0] - e * ax[0]; gh = E[1] - e * ax[1]; q = E[2] - e * ax[2]
    rho2 = g * g + gh * gh + q * q
    e = sg * e
    k = r - sqrt(rho2)
    g = s.cos_alpha * k - s.sin_alpha * e          # band end: c = sin_alpha
    gh = s.sin_beta * k - s.cos_beta * e           # cap end: c = cos_beta
    g = gh if gh < g else g
    if k < 0.0:
        q = sqrt(e * e + k * k)
        if e >= s.sin_alpha * q and e <= s.cos_beta * q:
            g = -q
    return R + g


cdef inline double _tt_rim_ball_lb(const TabletShape* s, int fa, int fb, const double* d,
                                  const double* a, const double* b, double* K) noexcept nogil:
    """_tt_circle_ball_lb for a rim-patch region pair (one of fa, fb a rim, the other a
    patch, whose ball is exact in its region): the LB of f there, and its drift constants
    K[0] (A's axis) and K[1] (B's): the rim body's, and the ball centre's offset |u|."""
    cdef double E[3]
    cdef double sg, u
    if fa > FEAT_BOTTOM_CAP:
        sg = 1.0 if fa == FEAT_TOP_RIM else -1.0
        u = s.ball_u[fb]
        E[0] = d[0] + u * b[0] - sg * s.half_edge * a[0]
        E[1] = d[1] + u * b[1] - sg * s.half_edge * a[1]
        E[2] = d[2] + u * b[2] - sg * s.half_edge * a[2]
        K[1] = fabs(u)
        return _tt_circle_ball_lb(s, a, sg, E, s.ball_R[fb], K)
    # A's patch against B's rim: the same seen from B (n -> -n)
    sg = 1.0 if fb == FEAT_TOP_RIM else -1.0
    u = s.ball_u[fa]
    E[0] = u * a[0] - d[0] - sg * s.half_edge * b[0]
    E[1] = u * a[1] - d[1] - sg * s.half_edge * b[1]
    E[2] = u * a[2] - d[2] - sg * s.half_edge * b[2]
    K[0] = fabs(u)
    return _tt_circle_ball_lb(s, b, sg, E, s.ball_R[fa], &K[1])


cdef inline double _tt_rim_rim_lb(const TabletShape* s, int fa, int fb, const double* d,
                                 const double* a, const double* b, double v, double enough,
                                 double* K) noexcept nogil:
    """An LB of f over a rim-rim region pair: one rim exact (its circle), the other's
    region cut into its sub-zones, each with its chord ball (centre offset u_k, radius
    rho_k, a lower bound of its support there; the sub-zone restriction is dropped, which
    only lowers it): the least of the _tt_circle_ball_lb values over the sub-zones, with A's
    rim exact and, if that is not enough, with B's; the larger.  Stops below v (failed).
    8 circle-ball bounds per side, against the 64 sub-piece pairs of _tt_refined_lb, and
    the sag of one side only.  K[0], K[1]: drift constants of the one returned (the exact
    rim's, and Z >= |u_k| for the sub-zone balls)."""
    cdef double E[3]
    cdef double sa, sb, u, rho, lo, hi, lb, best = -1e300, m, km, kk
    cdef int k, side
    sa = 1.0 if fa == FEAT_TOP_RIM else -1.0
    sb = 1.0 if fb == FEAT_TOP_RIM else -1.0
    for side in range(2):
        m = 1e300
        km = 0.0
        for k in range(RIM_SUBZONES):
            if side == 0:
                _tt_sub_piece(s, fb, k, &u, &rho, &lo, &hi)
                E[0] = d[0] + u * b[0] - sa * s.half_edge * a[0]
                E[1] = d[1] + u * b[1] - sa * s.half_edge * a[1]
                E[2] = d[2] + u * b[2] - sa * s.half_edge * a[2]
                lb = _tt_circle_ball_lb(s, a, sa, E, rho, &kk)
            else:
                _tt_sub_piece(s, fa, k, &u, &rho, &lo, &hi)
                E[0] = u * a[0] - d[0] - sb * s.half_edge * b[0]
                E[1] = u * a[1] - d[1] - sb * s.half_edge * b[1]
                E[2] = u * a[2] - d[2] - sb * s.half_edge * b[2]
                lb = _tt_circle_ball_lb(s, b, sb, E, rho, &kk)
            if kk > km:
                km = kk
            if lb < m:
                m = lb
                if m < v and side == 1 and best < v:
                    return m
                if m <= best:
                    break
        if m > best:
            best = m
            K[side] = km
            K[1 - side] = s.Z
        if best >= enough:
            break
    return best


cdef inline double _tt_piece_fresh(const TabletShape* s, int ia, int ib, const double* d,
                                  const double* a, const double* b, double v, double enough,
                                  double* kx) noexcept nogil:
    """One region pair's LB at this pose, and its drift constants kx[0], kx[1]: the
    whole-region chord bound, and where that is not enough the exact rim bound and (a rim
    against a patch) the sub-zone one; the largest."""
    cdef double lb, lx, lr
    cdef double kk[2]
    # a ball's centre is offset 0 for the band, Z for a cap, <= drift_K for a rim's chord
    kx[0] = 0.0 if ia == FEAT_BAND else s.drift_K
    kx[1] = 0.0 if ib == FEAT_BAND else s.drift_K
    lb = _tt_piece_lb(s, ia, ib, d, a, b, s.chord_rp, s.chord_rq, enough)
    if lb < enough and (ia > FEAT_BOTTOM_CAP or ib > FEAT_BOTTOM_CAP):
        if ia > FEAT_BOTTOM_CAP and ib > FEAT_BOTTOM_CAP:
            lx = _tt_rim_rim_lb(s, ia, ib, d, a, b, v, enough, kk)
        else:
            lx = _tt_rim_ball_lb(s, ia, ib, d, a, b, kk)
            if lx < enough:
                lr = _tt_refined_lb(s, ia, ib, d, a, b, v)
                if lr > lb:
                    lb = lr
        if lx > lb:
            lb = lx
            kx[0] = kk[0]; kx[1] = kk[1]
    return lb


cdef enum:
    # the kept bounds' row (TT_PIECE_ROW doubles per pair, read only at renewals): per
    # region pair 5 ia + ib its LB, Ka at +TT_PIECE_SLOTS and Kb at +2 TT_PIECE_SLOTS, all
    # at the pose of the last full pass (TT_PR_POSE: d, a, b); TT_PR_FAR: the least of the
    # bounds that were above v + headroom then ("far"), and its Ka, Kb; TT_PR_NEAR: how
    # many were not (0-2, 3 = more), then their pair indices
    TT_PR_POSE = 75
    TT_PR_FAR = 84
    TT_PR_NEAR = 87


cdef inline double _tt_piece_lbs(const TabletShape* s, int fa, int fb, const double* d,
                                 const double* a, const double* b, double v, const double* cache,
                                 double* plb, bint renew, double* kmax) noexcept nogil:
    """min over the region pairs other than (fa, fb) of their LB, each kept in
    plb[5 ia + ib].  Stops early (returning that LB) as soon as one is below
    v: the certificate has then failed, the kept values are incomplete, and the caller
    drops them.  A rim's piece whose whole-region bound is not clearly above v is tried
    again with its exact rim bound (_tt_rim_ball_lb, _tt_rim_rim_lb) and, for a rim
    against a patch whose exact bound is not enough either, with its sub-zones
    (_tt_refined_lb, which also uses the patch's region): the whole-region chord sags up
    to ~r (1 - cos(w/2)) below the rim's support (w the region's width in latitude, 41
    deg for the 3.2/5.1/8 mm tablet: 0.26 mm), far more than a contact's depth, so
    without these a contact whose normal is within ~20 deg of a rim's region would never
    be certified; the sub-zones' chords still sag ~1e-3 R1, so a patch contact within a
    degree of a rim's region needs the exact bound.  renew: the kept values refer to the
    pose of the last full pass (TT_PR_POSE); each is lowered by its piece's drift bound
    and recomputed only when that falls within _tt_headroom() R1 of v (the larger of the
    two is kept).  kmax[0], kmax[1]: raised to the drift constants of every piece (the
    margin's).  A pass that completes records the far bounds and the near pieces for
    _tt_renew_near."""
    cdef double m = 1e300, lb, keep = -1e300, mfar = 1e300, kfa = 0.0, kfb = 0.0
    cdef double kx[2]
    cdef double enough = v + _tt_headroom() * s.R1
    cdef double dd = 0.0, da = 0.0, db = 0.0
    cdef int ia, ib, k, nnear = 0
    if renew:
        dd = _tt_dist3(d[0] - plb[TT_PR_POSE], d[1] - plb[TT_PR_POSE + 1], d[2] - plb[TT_PR_POSE + 2])
        da = _tt_dist3(a[0] - plb[TT_PR_POSE + 3], a[1] - plb[TT_PR_POSE + 4], a[2] - plb[TT_PR_POSE + 5])
        db = _tt_dist3(b[0] - plb[TT_PR_POSE + 6], b[1] - plb[TT_PR_POSE + 7], b[2] - plb[TT_PR_POSE + 8])
    for ia in range(5):
        for ib in range(5):
            if ia == fa and ib == fb:
                continue
            k = 5 * ia + ib
            if renew:
                # each kept bound moves by at most its own drift (|d - d0| + Ka |a - a0| +
                # Kb |b - b0|, with its Ka, Kb kept beside it)
                kx[0] = plb[TT_PIECE_SLOTS + k]
                kx[1] = plb[2 * TT_PIECE_SLOTS + k]
                keep = plb[k] - (dd + kx[0] * da + kx[1] * db)
            if keep >= enough:
                lb = keep                      # its Ka, Kb kept
            else:
                lb = _tt_piece_fresh(s, ia, ib, d, a, b, v, enough, kx)
                if keep > lb:
                    lb = keep
                    kx[0] = plb[TT_PIECE_SLOTS + k]; kx[1] = plb[2 * TT_PIECE_SLOTS + k]
                plb[TT_PIECE_SLOTS + k] = kx[0]
                plb[2 * TT_PIECE_SLOTS + k] = kx[1]
            plb[k] = lb                        # now at this pose
            if kx[0] > kmax[0]:
                kmax[0] = kx[0]
            if kx[1] > kmax[1]:
                kmax[1] = kx[1]
            if lb < enough:
                if nnear < 2:
                    plb[TT_PR_NEAR + 1 + nnear] = k
                nnear += 1
            else:
                if lb < mfar:
                    mfar = lb
                if kx[0] > kfa:
                    kfa = kx[0]
                if kx[1] > kfb:
                    kfb = kx[1]
            if lb < m:
                m = lb
                if m < v:
                    return m
    for k in range(3):
        plb[TT_PR_POSE + k] = d[k]; plb[TT_PR_POSE + 3 + k] = a[k]; plb[TT_PR_POSE + 6 + k] = b[k]
    plb[TT_PR_FAR] = mfar; plb[TT_PR_FAR + 1] = kfa; plb[TT_PR_FAR + 2] = kfb
    plb[TT_PR_NEAR] = nnear if nnear < 3 else 3
    return m


cdef inline bint _tt_renew_near(const TabletShape* s, const double* d, const double* a,
                                const double* b, double v, const double* plb, double* m,
                                double* kmax) noexcept nogil:
    """A cheap renewal: when the far bounds of the last full pass, lowered together by
    their largest drift constants, are still above v + headroom, only the near pieces
    (at most two) are recomputed.  Returns 0 when the far bounds do not allow it (the
    caller then makes a full pass); else 1 with *m the new margin (< v: failed) and
    kmax[0], kmax[1] its drift constants."""
    cdef double kx[2]
    cdef double lb, mf, enough = v + _tt_headroom() * s.R1
    cdef int j, k, nnear = <int>plb[TT_PR_NEAR]
    if nnear > 2:
        return 0
    mf = plb[TT_PR_FAR] - (_tt_dist3(d[0] - plb[TT_PR_POSE], d[1] - plb[TT_PR_POSE + 1], d[2] - plb[TT_PR_POSE + 2])
                           + plb[TT_PR_FAR + 1] * _tt_dist3(a[0] - plb[TT_PR_POSE + 3], a[1] - plb[TT_PR_POSE + 4], a[2] - plb[TT_PR_POSE + 5])
                           + plb[TT_PR_FAR + 2] * _tt_dist3(b[0] - plb[TT_PR_POSE + 6], b[1] - plb[TT_PR_POSE + 7], b[2] - plb[TT_PR_POSE + 8]))
    if not (mf >= enough):
        return 0
    m[0] = mf
    kmax[0] = plb[TT_PR_FAR + 1]; kmax[1] = plb[TT_PR_FAR + 2]
    for j in range(nnear):
        k = <int>plb[TT_PR_NEAR + 1 + j]
        lb = _tt_piece_fresh(s, k // 5, k % 5, d, a, b, v, enough, kx)
        if kx[0] > kmax[0]:
            kmax[0] = kx[0]
        if kx[1] > kmax[1]:
            kmax[1] = kx[1]
        if lb < m[0]:
            m[0] = lb
            if lb < v:
                return 1
    return 1


cdef inline bint _tt_ball_pair(const TabletShape* s, int fa, int fb, const double* d,
                               const double* a, const double* b, double* v,
                               double* n, double* pa, double* pb) noexcept nogil:
    """_tt_piece_value of a patch-patch piece: both features are spheres (the caps' and the
    band's, ball_u / ball_R), so v, n and the points lie on the line of centres."""
    cdef double w[3]
    cdef double cr[3]
    cdef double cp[3]
    cdef double L, k, Ra, Rb, ua, ub
    # the two balls' centres, A's relative to its centre (offsets from the tables: a
    # branch on the feature would mispredict from one pair to the next)
    ua = s.ball_u[fa]; ub = s.ball_u[fb]
    cp[0] = ua * a[0]; cp[1] = ua * a[1]; cp[2] = ua * a[2]
    cr[0] = d[0] + ub * b[0]; cr[1] = d[1] + ub * b[1]; cr[2] = d[2] + ub * b[2]
    w[0] = cr[0] - cp[0]; w[1] = cr[1] - cp[1]; w[2] = cr[2] - cp[2]
    L = sqrt(_tb_dot(w, w))
    if not (L > 0.0):
        return 0
    Ra = s.ball_R[fa]
    Rb = s.ball_R[fb]
    v[0] = Ra + Rb - L
    k = 1.0 / L                  # one division, not three
    n[0] = w[0] * k; n[1] = w[1] * k; n[2] = w[2] * k
    # each ball's point along the line of centres
    pa[0] = cp[0] + Ra * n[0]; pa[1] = cp[1] + Ra * n[1]; pa[2] = cp[2] + Ra * n[2]
    pb[0] = cr[0] - Rb * n[0]; pb[1] = cr[1] - Rb * n[1]; pb[2] = cr[2] - Rb * n[2]
    return 1


cdef inline bint _tt_piece_value(const TabletShape* s, int fa, int fb, const double* d,
                                 const double* a, const double* b, double* v,
                                 double* n, double* pa, double* pb) noexcept nogil:
    """v_W and n_W of a patch-patch or rim-patch piece, and the piece's two touching points
    pa (on A, in n) and pb (on B, in -n) relative to A's centre; 0 when this piece's
    closed form is not a certified bound here (rim region test or patch centre inside
    the rim cylinder).  Where it is certified these are the support points."""
    cdef double w[3]
    cdef double cr[3]
    cdef double cp[3]
    cdef const double* ax
    cdef double L, wa, rho2, rho, k, sg, sn, Rp, Ra, Rb, chi, ua, ub
    cdef double r = s.rim_radius
    cdef int fp
    if fa <= FEAT_BOTTOM_CAP and fb <= FEAT_BOTTOM_CAP:
        return _tt_ball_pair(s, fa, fb, d, a, b, v, n, pa, pb)
    if fa > FEAT_BOTTOM_CAP and fb > FEAT_BOTTOM_CAP:
        return 0
    # rim of one body (centre cr, axis ax, side sg) against patch fp of the other (cp)
    if fa > FEAT_BOTTOM_CAP:
        sg = 1.0 if fa == FEAT_TOP_RIM else -1.0
        ax = a
        fp = fb
        sn = 1.0
        cr[0] = sg * s.half_edge * a[0]; cr[1] = sg * s.half_edge * a[1]; cr[2] = sg * s.half_edge * a[2]
        cp[0] = d[0] + <double>(fp - 1) * s.Z * b[0]; cp[1] = d[1] + <double>(fp - 1) * s.Z * b[1]
        cp[2] = d[2] + <double>(fp - 1) * s.Z * b[2]
    else:
        sg = 1.0 if fb == FEAT_TOP_RIM else -1.0
        ax = b
        fp = fa
        sn = -1.0
        cr[0] = d[0] + sg * s.half_edge * b[0]; cr[1] = d[1] + sg * s.half_edge * b[1]
        cr[2] = d[2] + sg * s.half_edge * b[2]
        cp[0] = <double>(fp - 1) * s.Z * a[0]; cp[1] = <double>(fp - 1) * s.Z * a[1]
        cp[2] = <double>(fp - 1) * s.Z * a[2]
    Rp = s.ball_R[fp]
    w[0] = cp[0] - cr[0]; w[1] = cp[1] - cr[1]; w[2] = cp[2] - cr[2]
    wa = _tb_dot(w, ax)
    w[0] -= wa * ax[0]; w[1] -= wa * ax[1]; w[2] -= wa * ax[2]
    rho2 = _tb_dot(w, w)
    if not (rho2 > r * r):
        return 0
    rho = sqrt(rho2)
    k = rho - r
    L = sqrt(wa * wa + k * k)
    chi = s.cos_beta
    if not (sg * wa >= s.sin_alpha * L and sg * wa <= chi * L and L > 0.0):
        return 0
    v[0] = Rp - L
    rho = 1.0 / rho
    k = k * rho
    sg = sn / L
    n[0] = sg * (wa * ax[0] + k * w[0])
    n[1] = sg * (wa * ax[1] + k * w[1])
    n[2] = sg * (wa * ax[2] + k * w[2])
    # the rim's point nearest the patch centre (towards it in the rim plane), and the
    # patch's point along n from its centre
    k = r * rho
    if sn > 0.0:
        pa[0] = cr[0] + k * w[0]; pa[1] = cr[1] + k * w[1]; pa[2] = cr[2] + k * w[2]
        pb[0] = cp[0] - Rp * n[0]; pb[1] = cp[1] - Rp * n[1]; pb[2] = cp[2] - Rp * n[2]
    else:
        pb[0] = cr[0] + k * w[0]; pb[1] = cr[1] + k * w[1]; pb[2] = cr[2] + k * w[2]
        pa[0] = cp[0] + Rp * n[0]; pa[1] = cp[1] + Rp * n[1]; pa[2] = cp[2] + Rp * n[2]
    return 1


cdef inline void _tt_certify(const TabletShape* s, const double* d, const double* a,
                             const double* b, int fa, int fb, double* cache,
                             double* plb) noexcept nogil:
    """After a full search that found a contact with features (fa, fb): store the
    certificate, or mark the cache empty when none holds."""
    cdef double m, v
    cdef double K[2]
    cdef double n[3]
    cdef double pa[3]
    cdef double pb[3]
    cdef int k
    cache[0] = 0.0
    if s.chord_rp < -1e299 or not _tt_piece_value(s, fa, fb, d, a, b, &v, n, pa, pb):
        return
    K[0] = s.drift_K; K[1] = s.drift_K
    m = _tt_piece_lbs(s, fa, fb, d, a, b, v, cache, plb, 0, K)
    if not (v <= m):
        # near a region boundary the neighbouring piece's bound is below v; such contacts
        # usually stay there, so do not try again for a while (searching is cheaper than
        # searching and failing to certify)
        cache[0] = -TT_RETRY_AFTER
        return
    cache[0] = <double>(1 + 5 * fa + fb)
    cache[1] = m
    cache[12] = K[0]; cache[13] = K[1]
    for k in range(3):
        cache[2 + k] = d[k]; cache[5 + k] = a[k]; cache[8 + k] = b[k]


cdef inline double _tt_drift2(const double* d, const double* a, const double* b,
                             const double* cache, double Ka, double Kb) noexcept nogil:
    """3 (|d - d0|^2 + Ka^2 |a - a0|^2 + Kb^2 |b - b0|^2): by Cauchy-Schwarz its square
    root bounds the drift delta = |d - d0| + Ka |a - a0| + Kb |b - b0| without three
    square roots, so most steps of a certificate are checked from squares alone."""
    cdef double x0 = d[0] - cache[2], x1 = d[1] - cache[3], x2 = d[2] - cache[4]
    cdef double y0 = a[0] - cache[5], y1 = a[1] - cache[6], y2 = a[2] - cache[7]
    cdef double z0 = b[0] - cache[8], z1 = b[1] - cache[9], z2 = b[2] - cache[10]
    return 3.0 * ((x0 * x0 + x1 * x1 + x2 * x2) + Ka * Ka * (y0 * y0 + y1 * y1 + y2 * y2)
                  + Kb * Kb * (z0 * z0 + z1 * z1 + z2 * z2))


cdef inline double _tt_drift(const double* d, const double* a, const double* b,
                             const double* cache, double Ka, double Kb) noexcept nogil:
    """The drift delta = |d - d0| + Ka |a - a0| + Kb |b - b0| since the certificate's pose."""
    return (_tt_dist3(d[0] - cache[2], d[1] - cache[3], d[2] - cache[4])
            + Ka * _tt_dist3(a[0] - cache[5], a[1] - cache[6], a[2] - cache[7])
            + Kb * _tt_dist3(b[0] - cache[8], b[1] - cache[9], b[2] - cache[10]))


cdef inline void _tt_pose(const double* xa, const double* Ra, const double* xb,
                          const double* Rb, double* d, double* a, double* b) noexcept nogil:
    """The relative pose the certificate is kept in: d = x_B - x_A and the two axes."""
    a[0] = Ra[2]; a[1] = Ra[5]; a[2] = Ra[8]
    b[0] = Rb[2]; b[1] = Rb[5]; b[2] = Rb[8]
    d[0] = xb[0] - xa[0]; d[1] = xb[1] - xa[1]; d[2] = xb[2] - xa[2]


cdef inline bint tablet_tablet_cached(const TabletShape* s, const double* xa, const double* Ra,
                                      const double* xb, const double* Rb, double* n_hint,
                                      double* cache, double* plb, Contact* c) noexcept nogil:
    """tablet_tablet with the per-pair certificate `cache` (TT_CACHE doubles, zeroed =
    empty) and its kept piece bounds `plb` (TT_PIECE_SLOTS; see above): same result (to rounding), most steps of a lasting contact at the
    cost of one closed form.  A pair kept apart by its certificate reports depth < 0, an
    upper bound of -gap (not the gap itself).

    This is the hot path: a certificate that holds from the squares alone.  Everything
    else (the root check, renewals, searches) is in _tt_cached_rest, so that only a few
    values are live across the piece's closed form and the common case keeps them in
    registers (spilling them cost about a fifth of the pair's instructions)."""
    cdef double a[3]
    cdef double b[3]
    cdef double d[3]
    cdef double n[3]
    cdef double PA[3]
    cdef double PB[3]
    cdef double v = 0.0, delta, m, x, slack
    cdef int code, fa = 0, fb = 0, k
    cdef bint valued = 0
    _tt_pose(xa, Ra, xb, Rb, d, a, b)
    code = <int>cache[0]
    if code == TT_APART:
        m = cache[1]
        x = _tt_drift2(d, a, b, cache, s.bounding_radius, s.bounding_radius)
        # the squares first (the 1e-12 covers rounding): delta <= sqrt(x) < m, and
        # sqrt(x) <= (x + m^2) / 2m gives the reported bound without a root
        if x < m * m * (1.0 - 1e-12):
            delta = (x + m * m) / (2.0 * m)
        else:
            delta = _tt_drift(d, a, b, cache, s.bounding_radius, s.bounding_radius)
        if delta < m:
            cache[11] = TT_BY_BOUND
            c.depth = delta - m             # an upper bound of -gap
            c.normal[0] = n_hint[0]; c.normal[1] = n_hint[1]; c.normal[2] = n_hint[2]
            return 0
        # (a second call site, so the compiler keeps the rest out of line)
        return _tt_cached_rest(s, xa, Ra, xb, Rb, n_hint, cache, plb, c, 0, 0)
    elif code > 0:
        fa = (code - 1) // 5
        fb = (code - 1) % 5
        # the drift from the squares before the closed form, which then needs only x
        x = _tt_drift2(d, a, b, cache, cache[12], cache[13])
        if fa <= FEAT_BOTTOM_CAP and fb <= FEAT_BOTTOM_CAP:
            valued = _tt_ball_pair(s, fa, fb, d, a, b, &v, n, PA, PB)
        else:
            valued = _tt_piece_value(s, fa, fb, d, a, b, &v, n, PA, PB)
        if valued:
            cache[11] = TT_BY_BOUND
            slack = cache[1] - 1e-15 * s.R1 - v
            if slack > 0.0 and x < slack * slack * (1.0 - 1e-12):
                # the certified piece's own points are the support points (its features
                # carry them; only on a region's boundary could _tt_points name the
                # neighbouring feature, for the same point)
                for k in range(3):
                    PA[k] += xa[k]; PB[k] += xa[k]
                _tt_fill(s, v, n, PA, PB, fa, fb, n_hint, c)
                return v > 0.0
    return _tt_cached_rest(s, xa, Ra, xb, Rb, n_hint, cache, plb, c, code, valued)


cdef inline bint _tt_cached_rest(const TabletShape* s, const double* xa, const double* Ra,
                          const double* xb, const double* Rb, double* n_hint,
                          double* cache, double* plb, Contact* c,
                          int code, bint valued) noexcept nogil:
    """tablet_tablet_cached past its hot path: a certificate whose squares did not settle
    it (the drift with roots, then a renewal), or no certificate (a search, and a new
    certificate or apart mark after it).  valued: the certified piece's closed form holds
    here.  The pose and that closed form are computed again here, from the same inputs
    (so to the same bits): handed over by address, they would have to be kept in memory
    on every call of the hot path, this rare one's sake."""
    cdef double a[3]                # the pose (_tt_pose)
    cdef double b[3]
    cdef double d[3]
    cdef int k, fa = 0, fb = 0
    cdef double m, v = 0.0          # the certified piece's value, normal and points
    cdef double n[3]
    cdef double PA[3]
    cdef double PB[3]
    cdef double K[2]
    cdef bint touching, certified = 0
    # _tt_piece_value fills n, PA and PB whenever `valued` holds, the only case that reads
    # them; GCC cannot see that through the flag, so they start at zero (this is the rare
    # path: the stores cost nothing measurable)
    for k in range(3):
        n[k] = 0.0; PA[k] = 0.0; PB[k] = 0.0
    _tt_pose(xa, Ra, xb, Rb, d, a, b)
    if code > 0 and valued:
        fa = (code - 1) // 5
        fb = (code - 1) % 5
        _tt_piece_value(s, fa, fb, d, a, b, &v, n, PA, PB)
        certified = v <= cache[1] - _tt_drift(d, a, b, cache, cache[12], cache[13]) - 1e-15 * s.R1
        if not certified:
            cache[11] = TT_BY_RENEWED_BOUND
            # the pose has drifted: renew the bounds here before searching
            if not _tt_renew_near(s, d, a, b, v, plb, &m, K):
                K[0] = s.drift_K; K[1] = s.drift_K
                m = _tt_piece_lbs(s, fa, fb, d, a, b, v, cache, plb, 1, K)
            certified = v <= m
            if certified:
                cache[1] = m
                cache[12] = K[0]; cache[13] = K[1]
                for k in range(3):
                    cache[2 + k] = d[k]; cache[5 + k] = a[k]; cache[8 + k] = b[k]
        if certified:
            for k in range(3):
                PA[k] += xa[k]; PB[k] += xa[k]
            _tt_fill(s, v, n, PA, PB, fa, fb, n_hint, c)
            return v > 0.0
    touching = tablet_tablet_ex(s, xa, Ra, xb, Rb, n_hint, c, 0.0)
    cache[11] = TT_BY_SEARCH
    if code < 0:
        cache[0] = code + 1          # count down to the next attempt
    elif touching and not s.flat:
        _tt_certify(s, d, a, b, c.feature_a, c.feature_b, cache, plb)
    elif not touching and c.depth < 0.0:
        # proven apart by at least -depth: skip the pair until it may have closed that
        # (only worth a slot when the gap is more than a little motion)
        cache[0] = TT_APART
        cache[1] = -c.depth
        for k in range(3):
            cache[2 + k] = d[k]; cache[5 + k] = a[k]; cache[8 + k] = b[k]
    else:
        cache[0] = 0.0
    return touching


# ---------------------------------------------------------------- tablet - plane
cdef inline bint tablet_plane(const TabletShape* s, const double* x, const double* R,
                              const double* p0, const double* nw, Contact* c,
                              bint apart=0) noexcept nogil:
    """Plane through p0, unit normal nw pointing into the free side.  normal = -nw.
    The depth is exact for the convex body (the support point along -nw); apart = 1
    fills the contact also when apart (depth = -gap), for the liquid bridges."""
    cdef double a[3]
    cdef double n[3]
    cdef double p[3]
    cdef double ca, depth
    cdef int f
    a[0] = R[2]; a[1] = R[5]; a[2] = R[8]
    n[0] = -nw[0]; n[1] = -nw[1]; n[2] = -nw[2]
    ca = _tb_dot(n, a)
    depth = (_tb_h(s, ca) - (nw[0] * (x[0] - p0[0]) + nw[1] * (x[1] - p0[1])
                             + nw[2] * (x[2] - p0[2])))
    c.depth = depth
    if depth <= 0.0 and not apart:
        return 0
    f = _tb_feat(s, ca)
    _tb_offset(s, a, n, ca, f, p)     # flat face parallel to the plane: its centre
    c.normal[0] = n[0]; c.normal[1] = n[1]; c.normal[2] = n[2]
    c.point[0] = x[0] + p[0] + 0.5 * depth * nw[0]
    c.point[1] = x[1] + p[1] + 0.5 * depth * nw[1]
    c.point[2] = x[2] + p[2] + 0.5 * depth * nw[2]
    c.feature_a = f
    c.feature_b = FEAT_PLANE
    c.pair_class = _tb_pair_class(f, FEAT_PLANE)
    c.radius_a = _tb_feat_radius(s, f)
    c.radius_b = 1e300
    return depth > 0.0


# ---------------------------------------------------------------- tablet - drum
cdef inline void _td_radial(const double* p, double* u) noexcept nogil:
    """Unit vector of p perpendicular to the y axis (x axis if p is on it)."""
    cdef double q = sqrt(p[0] * p[0] + p[2] * p[2])
    if q > 1e-300:
        u[0] = p[0] / q
        u[1] = 0.0
        u[2] = p[2] / q
    else:
        u[0] = 1.0; u[1] = 0.0; u[2] = 0.0


cdef inline double _td_eval(const TabletShape* s, const double* x, const double* a,
                            const double* u, double* best, double* pbest,
                            int* fbest) noexcept nogil:
    """Support point of the tablet in u; keep it if it is farther from the axis."""
    cdef double p[3]
    cdef double v[3]
    cdef double ca = _tb_dot(u, a)
    cdef double q, l
    cdef int f = _tb_feat(s, ca)
    _tb_offset(s, a, u, ca, f, p)
    if s.flat and (f == FEAT_TOP_CAP or f == FEAT_BOTTOM_CAP):
        # face exactly facing u: its farthest point from the axis is on its edge, along
        # the in-face direction most perpendicular to y
        v[0] = u[2]; v[1] = 0.0; v[2] = -u[0]
        q = _tb_dot(v, a)
        v[0] -= q * a[0]; v[1] -= q * a[1]; v[2] -= q * a[2]
        l = _tb_unit(v)
        if l > 0.0:
            q = (x[0] + p[0]) * v[0] + (x[2] + p[2]) * v[2]
            if q < 0.0:
                l = -s.rim_radius
            else:
                l = s.rim_radius
            p[0] += l * v[0]; p[1] += l * v[1]; p[2] += l * v[2]
            f = FEAT_TOP_RIM if f == FEAT_TOP_CAP else FEAT_BOTTOM_RIM
    p[0] += x[0]; p[1] += x[1]; p[2] += x[2]
    q = sqrt(p[0] * p[0] + p[2] * p[2])
    if q > best[0]:
        best[0] = q
        pbest[0] = p[0]; pbest[1] = p[1]; pbest[2] = p[2]
        fbest[0] = f
    return q


cdef inline bint tablet_drum_ex(const TabletShape* s, const double* x, const double* R,
                                double drum_radius, Contact* c,
                                double reject_gap) noexcept nogil:
    """tablet_drum whose early rejection (returns 0, depth = |P(x)| + bound - R_drum, an
    upper bound) only happens when the bound proves a gap > reject_gap."""
    cdef double a[3]
    cdef double u[3]
    cdef double cc[3]
    cdef double m[3]
    cdef double p[3]
    cdef double pbest[3]
    cdef double rx, best, sg, q, du
    cdef int i, it, fbest
    rx = sqrt(x[0] * x[0] + x[2] * x[2])
    if rx + s.bounding_radius + reject_gap < drum_radius:
        c.depth = rx + s.bounding_radius - drum_radius
        return 0
    a[0] = R[2]; a[1] = R[5]; a[2] = R[8]
    best = -1.0
    fbest = FEAT_BAND
    pbest[0] = x[0]; pbest[1] = x[1]; pbest[2] = x[2]
    # sphere patches: the farthest point of a sphere from the axis lies along the radial
    # direction of its centre
    for i in range(3):
        if s.flat and i != 1:
            continue
        sg = <double>(i - 1) * s.Z
        cc[0] = x[0] - sg * a[0]; cc[1] = x[1] - sg * a[1]; cc[2] = x[2] - sg * a[2]
        _td_radial(cc, u)
        _td_eval(s, x, a, u, &best, pbest, &fbest)
    # rims: fixed point u <- radial(farthest rim point in u) (contraction ~ r / R_drum)
    for i in range(1 if s.half_edge == 0.0 else 2):
        sg = s.half_edge if i == 0 else -s.half_edge
        cc[0] = x[0] + sg * a[0]; cc[1] = x[1] + sg * a[1]; cc[2] = x[2] + sg * a[2]
        # upper bound over the circle: |P(cc + r m)|^2 <= |P(cc)|^2 + 2 r |P(cc)_perp a| + r^2
        q = cc[0] * a[0] + cc[2] * a[2]
        du = cc[0] * cc[0] + cc[2] * cc[2]
        m[0] = du - q * q
        m[0] = sqrt(m[0]) if m[0] > 0.0 else 0.0
        if du + 2.0 * s.rim_radius * m[0] + s.rim_radius * s.rim_radius <= best * best:
            continue
        _td_radial(cc, u)
        for it in range(12):
            q = _tb_dot(u, a)
            m[0] = u[0] - q * a[0]; m[1] = u[1] - q * a[1]; m[2] = u[2] - q * a[2]
            if _tb_unit(m) < 1e-9:
                # rim plane perpendicular to u: take the in-plane direction most
                # perpendicular to y
                m[0] = u[2]; m[1] = 0.0; m[2] = -u[0]
                q = _tb_dot(m, a)
                m[0] -= q * a[0]; m[1] -= q * a[1]; m[2] -= q * a[2]
                _tb_unit(m)
            p[0] = cc[0] + s.rim_radius * m[0]
            p[1] = cc[1] + s.rim_radius * m[1]
            p[2] = cc[2] + s.rim_radius * m[2]
            du = u[0]
            q = u[2]
            _td_radial(p, u)
            du = fabs(u[0] - du) + fabs(u[2] - q)
            if du < 1e-12:
                break
        _td_eval(s, x, a, u, &best, pbest, &fbest)
    _td_radial(pbest, u)
    c.depth = best - drum_radius
    c.normal[0] = u[0]; c.normal[1] = 0.0; c.normal[2] = u[2]
    c.point[0] = pbest[0] - 0.5 * c.depth * u[0]
    c.point[1] = pbest[1]
    c.point[2] = pbest[2] - 0.5 * c.depth * u[2]
    c.feature_a = fbest
    c.feature_b = FEAT_DRUM
    c.pair_class = _tb_pair_class(fbest, FEAT_DRUM)
    c.radius_a = _tb_feat_radius(s, fbest)
    c.radius_b = -drum_radius
    return c.depth > 0.0


cdef inline bint tablet_drum(const TabletShape* s, const double* x, const double* R,
                             double drum_radius, Contact* c) noexcept nogil:
    """Inside of the cylinder of radius drum_radius about the world y axis.  Exact: the
    contact point is the body point farthest from the axis; normal = outward radial."""
    return tablet_drum_ex(s, x, R, drum_radius, c, 0.0)
