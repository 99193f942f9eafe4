# Contact force laws, one place for each model (docs/physics.md §3).  Pure functions of the
# contact geometry and the per-contact history passed by pointer; the engine composes
# them per contact (normal first: the tangential law needs its force).
from libc.math cimport sqrt, fabs, cbrt
from libc.string cimport memcpy

cdef enum:
    NORMAL_WALTON_BRAUN = 0
    NORMAL_HERTZ = 1

cdef enum:
    TANGENT_NONE = 0
    TANGENT_WALTON = 1


cdef struct NormalLaw:
    int model
    double k1            # loading stiffness [N/m] (Walton-Braun)
    double k2            # unloading stiffness k1/e^2 (Eq. 2.33)
    double e_star        # Hertz effective modulus E/(2(1-nu^2)) for like materials [Pa]
    double beta          # Hertz damping ratio ln(e)/sqrt(ln^2 e + pi^2)


cdef struct TangentLaw:
    int model
    double mu            # friction coefficient for this interaction kind (pair or wall)
    double K0            # fixed initial tangential stiffness [N/m], when k0_factor == 0
    double k0_factor     # K0 = k0_factor * (normal tangent stiffness): Mindlin's (1-nu)/(1-nu/2)


cdef inline double cube_root_unit(double x) noexcept nogil:
    """x^(1/3) for x in [0, 1] (Eq. 2.34's Mindlin exponent), to ~1 ulp: a bit-level first
    guess (3% off) and two Halley steps (cubic: 3e-2 -> 2e-5 -> 6e-15), then one Newton
    step; about half the cost of libm's cbrt, which handles every double.  Tiny x (below
    1e-30, where the stiffness is nil anyway) go to cbrt."""
    cdef unsigned long long bits
    cdef double y, y3
    if x < 1e-30:
        return cbrt(x)
    memcpy(&bits, &x, 8)
    bits = bits // 3 + 0x2a9f7893782da1ceULL
    memcpy(&y, &bits, 8)
    y3 = y * y * y
    y = y * ((y3 + 2.0 * x) / (2.0 * y3 + x))
    y3 = y * y * y
    y = y * ((y3 + 2.0 * x) / (2.0 * y3 + x))
    return y - (y * y * y - x) / (3.0 * y * y)


cdef inline double walton_braun_force(double delta, double* delta_max,
                                      const NormalLaw* law) noexcept nogil:
    """Partially latching spring, Eq. 2.32 / 4.11.

    Loading along k1*delta while delta exceeds the largest overlap so far; otherwise on
    the unloading line k2*(delta - delta0), delta0 = delta_max (1 - k1/k2), which a
    reload climbs until it meets k1*delta again.  Never negative.
    """
    cdef double f
    if delta >= delta_max[0]:
        delta_max[0] = delta
        return law.k1 * delta
    f = law.k2 * (delta - delta_max[0] * (1.0 - law.k1 / law.k2))
    return f if f > 0.0 else 0.0


cdef inline double hertz_force(double delta, double v_approach, double r_star, double m_star,
                               const NormalLaw* law, double* k_tangent) noexcept nogil:
    """Hertz F = K delta^1.5 (Eq. 2.31), K = 4/3 E* sqrt(R*), with the viscoelastic damping
    that gives a velocity-independent restitution e (Tsuji-type, as in LIGGGHTS'
    hertz model): F_d = -2 sqrt(5/6) beta sqrt(S_n m*) v_n, S_n = 2 E* sqrt(R* delta).
    v_approach > 0 when the bodies close.  k_tangent receives dF/d(delta) = S_n.
    """
    cdef double a = sqrt(r_star * delta)
    cdef double s_n = 2.0 * law.e_star * a
    cdef double f = (4.0 / 3.0) * law.e_star * a * delta \
        - 2.0 * 0.9128709291752769 * law.beta * sqrt(s_n * m_star) * v_approach
    k_tangent[0] = s_n
    return f if f > 0.0 else 0.0


cdef inline void walton_tangential(const double* n, const double* v_rel, double dt, double f_n,
                                   double k_normal, const TangentLaw* law,
                                   double* T, double* T_star, signed char* slip_dir) noexcept nogil:
    """Walton's incremental slip, Eq. 2.34-2.41, updating T (world vector) in place.

    v_rel is the velocity of B's surface relative to A's at the contact point, so T is
    the tangential force on A (and -T on B).  T* and slip_dir are kept relative to the
    current force direction t = T/|T|; when T changes sign through zero they flip with
    it, which keeps Eq. 2.34 continuous.
    """
    cdef double t0x, t0y, t0z, tn, tmag, t0mag, s, tx, ty, tz, Tx, Ty, Tz
    cdef double dsx, dsy, dsz, vn, dpar, kt, base, k0, limit
    cdef double mu_fn = law.mu * f_n
    if f_n <= 0.0 or law.model == TANGENT_NONE:
        T[0] = 0.0; T[1] = 0.0; T[2] = 0.0
        T_star[0] = 0.0; slip_dir[0] = 0
        return
    k0 = law.K0 if law.k0_factor == 0.0 else law.k0_factor * k_normal
    # Eq. 2.37-2.38: turn the old force into the new tangent plane, keep its magnitude
    # (|T|^2 = |t0|^2 + tn^2: T's normal part tn is what the turn removes)
    Tx = T[0]; Ty = T[1]; Tz = T[2]
    tn = Tx * n[0] + Ty * n[1] + Tz * n[2]
    t0x = Tx - n[0] * tn; t0y = Ty - n[1] * tn; t0z = Tz - n[2] * tn
    t0mag = t0x * t0x + t0y * t0y + t0z * t0z
    tmag = sqrt(t0mag + tn * tn)
    t0mag = sqrt(t0mag)
    # Eq. 2.39: slip increment, tangential part of the relative surface velocity.
    vn = v_rel[0] * n[0] + v_rel[1] * n[1] + v_rel[2] * n[2]
    dsx = (v_rel[0] - n[0] * vn) * dt
    dsy = (v_rel[1] - n[1] * vn) * dt
    dsz = (v_rel[2] - n[2] * vn) * dt
    if t0mag > 1e-300 and tmag > 0.0:
        s = 1.0 / t0mag
        tx = t0x * s; ty = t0y * s; tz = t0z * s
    else:
        tmag = 0.0
        s = sqrt(dsx * dsx + dsy * dsy + dsz * dsz)
        if s == 0.0:
            T[0] = 0.0; T[1] = 0.0; T[2] = 0.0
            return
        tx = dsx / s; ty = dsy / s; tz = dsz / s
        T_star[0] = 0.0; slip_dir[0] = 0
    # Eq. 2.40: the slip along the force (the rest of ds is across it)
    dpar = dsx * tx + dsy * ty + dsz * tz
    if tmag > mu_fn:
        tmag = mu_fn     # the normal force dropped under the sliding limit
    # T* is the force at the last reversal of the slip (Eq. 2.34 text).
    if dpar > 0.0:
        if slip_dir[0] < 0:
            T_star[0] = tmag
        slip_dir[0] = 1
        base = 1.0 - (tmag - T_star[0]) / (mu_fn - T_star[0]) if mu_fn > T_star[0] else 0.0
    elif dpar < 0.0:
        if slip_dir[0] > 0:
            T_star[0] = tmag
        slip_dir[0] = -1
        base = 1.0 - (T_star[0] - tmag) / (mu_fn + T_star[0]) if mu_fn + T_star[0] > 0.0 else 0.0
    else:
        base = 1.0
    if base < 0.0:
        base = 0.0
    elif base > 1.0:
        base = 1.0
    # lambda = 1/3 (Mindlin); a sliding contact (base 0) needs no root
    kt = k0 * cube_root_unit(base) if base > 0.0 else 0.0
    # Eq. 2.41: parallel part through K_T, perpendicular part through K0:
    # (tmag + kt dpar) t + k0 (ds - dpar t) = (tmag + (kt - k0) dpar) t + k0 ds
    s = tmag + kt * dpar
    if s < 0.0:
        # the force passed through zero: the frame of T flips, T* and the slip sense with it
        T_star[0] = -T_star[0]
        slip_dir[0] = -slip_dir[0]
    s = s - k0 * dpar
    Tx = s * tx + k0 * dsx
    Ty = s * ty + k0 * dsy
    Tz = s * tz + k0 * dsz
    # Eq. 2.36: Amontons' cap (the root only near or over it: a sticking contact, the
    # common case, is told from the squares; the 1e-12 covers their rounding)
    tmag = Tx * Tx + Ty * Ty + Tz * Tz
    if tmag > mu_fn * mu_fn * (1.0 - 1e-12):
        tmag = sqrt(tmag)
        if tmag > mu_fn:
            limit = mu_fn / tmag
            Tx *= limit; Ty *= limit; Tz *= limit
            # Sliding: Eq. 2.41's part across the force, k0 (ds - dpar t), turns it toward
            # the slip ds by atan(k0 |ds| sin(phi) / |T|), phi the angle between them; once
            # k0 |ds| > mu F_n that passes the slip, and from step to step the force swings
            # across it, taking up to 1 - cos 45 deg of the friction against the slip
            # (physics.md §3, §9).  Turned past the slip, the force is set along it.
            s = dsx * dsx + dsy * dsy + dsz * dsz
            dpar = Tx * dsx + Ty * dsy + Tz * dsz          # the new force along the slip
            if s > 0.0 and dpar > 0.0:
                base = (tx * dsx + ty * dsy + tz * dsz) / s
                vn = dpar / s
                # the old and the new force's parts across the slip point opposite ways
                if ((tx - base * dsx) * (Tx - vn * dsx) + (ty - base * dsy) * (Ty - vn * dsy)
                        + (tz - base * dsz) * (Tz - vn * dsz)) < 0.0:
                    limit = mu_fn / sqrt(s)
                    Tx = limit * dsx; Ty = limit * dsy; Tz = limit * dsz
    T[0] = Tx; T[1] = Ty; T[2] = Tz
