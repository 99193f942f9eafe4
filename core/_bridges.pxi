# The liquid bridges (only when the scene has [liquid]): each contact's bridge in the
# wet contact stage, and the stage "liquid_dashpots" (the model itself: core/_liquid.pxd).
# Included by _engine.pyx: each function takes the Engine first.

cdef inline void _bridge_setup(Engine self, int tid, int ia, int ib, int wall, const Contact* g, double gap,
                               double* geo) noexcept nogil:
    """Coefficients of a live bridge into geo (normal, point, c_n, c_t); its capillary
    force (attractive: +F n on A, -F n on B) straight into the step's forces.  ib < 0
    is a wall."""
    cdef double s_eff = limited_separation(gap, &self.liquid)
    cdef double r_star = bridge_r_star(g.radius_a, g.radius_b, s_eff, &self.liquid)
    cdef double fc
    cdef double f[3]
    viscous_coefficients(r_star, s_eff, &self.liquid, &geo[6], &geo[7])
    geo[0] = g.normal[0]; geo[1] = g.normal[1]; geo[2] = g.normal[2]
    geo[3] = g.point[0]; geo[4] = g.point[1]; geo[5] = g.point[2]
    fc = capillary_force(r_star, gap, &self.liquid)
    if fc > 0.0:
        f[0] = fc * g.normal[0]; f[1] = fc * g.normal[1]; f[2] = fc * g.normal[2]
        _accumulate(self, tid, ia, f, g.point)
        if ib >= 0:
            f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
            _accumulate(self, tid, ib, f, g.point)
        # the attraction takes energy while the surfaces part (separation speed > 0)
        self.lq_diss_t[tid, 0] += fc * _separation_speed(self, ia, ib, g.normal, g.point, wall) * self.dt

cdef inline void _wall_velocity(Engine self, int wall, const double* p, double* v) noexcept nogil:
    """Velocity at p of bridge wall `wall`: analytic wall w < nwalls, or mesh wall
    wall - nwalls; one that turns with the drum moves at omega e_y x p."""
    cdef bint turns = (self.wall_moves[wall] if wall < self.nwalls
                       else self.mesh_turns[wall - self.nwalls])
    if turns:
        v[0] = self.omega * p[2]; v[1] = 0.0; v[2] = -self.omega * p[0]
    else:
        v[0] = 0.0; v[1] = 0.0; v[2] = 0.0

cdef inline double _separation_speed(Engine self, int ia, int ib, const double* n, const double* p,
                                     int wall) noexcept nogil:
    """(v_B - v_A) . n at p; a wall B (ib < 0) moves with the drum when it turns."""
    cdef double va[3]
    cdef double vb[3]
    _surface_velocity(self, ia, p, va)
    if ib >= 0:
        _surface_velocity(self, ib, p, vb)
    else:
        _wall_velocity(self, wall, p, vb)
    return (vb[0] - va[0]) * n[0] + (vb[1] - va[1]) * n[1] + (vb[2] - va[2]) * n[2]

cdef void _pair_liquid(Engine self, int k, int tid, int touching, Contact* c) noexcept nogil:
    """Bridge of pair k: forms on touch (c is then the dry contact), else, while alive,
    its gap and geometry come from the pair's own kernel searched up to the rupture
    gap (_pair_gap)."""
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    cdef Contact g
    cdef double gap
    if touching:
        self.l_on[k] = 1
        self.l_hint[k, 0] = c.normal[0]; self.l_hint[k, 1] = c.normal[1]; self.l_hint[k, 2] = c.normal[2]
        _bridge_setup(self, tid, i, j, 0, c, 0.0, &self.l_geo[k, 0])
        return
    if not self.l_on[k]:
        return
    gap = -g.depth if _pair_gap(self, k, &g) else 1e300
    if not bridge_alive(1, 0, gap, &self.liquid):
        self.l_on[k] = 0
        return
    _bridge_setup(self, tid, i, j, 0, &g, gap, &self.l_geo[k, 0])

cdef void _wall_liquid(Engine self, int i, int w, int tid, int touching, Contact* c) noexcept nogil:
    """Bridge between particle i and wall w (scene liquid.wet_walls = true); while it
    lives apart, the wall's own kernel gives its gap (apart = 1)."""
    cdef Contact g
    cdef double gap
    if touching:
        self.lw_on[i, w] = 1
        _bridge_setup(self, tid, i, -1, w, c, 0.0, &self.lw_geo[i, w, 0])
        return
    if not self.lw_on[i, w]:
        return
    _wall_kernel(self, w, &self.pos[i, 0], &self.rot[i, 0], &g, 1)
    gap = -g.depth
    if not bridge_alive(1, 0, gap, &self.liquid):
        self.lw_on[i, w] = 0
        return
    _bridge_setup(self, tid, i, -1, w, &g, gap, &self.lw_geo[i, w, 0])

cdef inline void _point_kinematics(Engine self, int i, const double* p, double* v, double* acc,
                                   double* r) noexcept nogil:
    """Velocity and acceleration (by this step's forces, before the dashpots) of body
    i's material point at p; r = p - x_i.  Fixed bodies do not move."""
    cdef double o[6]
    cdef double al[3]
    cdef double im = self.inv_mass[i]
    cdef int t, m
    r[0] = p[0] - self.pos[i, 0]; r[1] = p[1] - self.pos[i, 1]; r[2] = p[2] - self.pos[i, 2]
    _surface_velocity(self, i, p, v)
    if self.fixed[i]:
        acc[0] = 0.0; acc[1] = 0.0; acc[2] = 0.0
        return
    # the step's force and torque so far: thread 0's buffer plus the others' (read only
    # here; the integrator folds them as usual)
    for m in range(6):
        o[m] = self.ft[i, m]
    for t in range(self.nthreads - 1):
        for m in range(6):
            o[m] += self.ft_extra[t, i, m]
    _inv_inertia_world(self, i, &o[3], al)
    acc[0] = o[0] * im + self.gravity[0] + al[1] * r[2] - al[2] * r[1]
    acc[1] = o[1] * im + self.gravity[1] + al[2] * r[0] - al[0] * r[2]
    acc[2] = o[2] * im + self.gravity[2] + al[0] * r[1] - al[1] * r[0]

cdef inline void _inv_inertia_world(Engine self, int i, const double* x, double* out) noexcept nogil:
    """out = I^-1 x in the world frame: R diag(1/I) R^T x (tablets), x / I (spheres)."""
    cdef double* R
    cdef double bx, by, bz
    if self.isotropic:
        out[0] = x[0] * self.inv_inertia[i, 0]; out[1] = x[1] * self.inv_inertia[i, 0]
        out[2] = x[2] * self.inv_inertia[i, 0]
        return
    R = &self.rot[i, 0]
    bx = (R[0] * x[0] + R[3] * x[1] + R[6] * x[2]) * self.inv_inertia[i, 0]
    by = (R[1] * x[0] + R[4] * x[1] + R[7] * x[2]) * self.inv_inertia[i, 1]
    bz = (R[2] * x[0] + R[5] * x[1] + R[8] * x[2]) * self.inv_inertia[i, 2]
    out[0] = R[0] * bx + R[1] * by + R[2] * bz
    out[1] = R[3] * bx + R[4] * by + R[5] * bz
    out[2] = R[6] * bx + R[7] * by + R[8] * bz

cdef inline void _response(Engine self, int i, const double* r, const double* d, double share,
                           double* out) noexcept nogil:
    """out += share * (change of body i's point velocity at r per unit impulse along d):
    d/m + (I^-1 (r x d)) x r.  share = the bridges on i (the mass split)."""
    cdef double rd[3]
    cdef double al[3]
    if self.fixed[i]:
        return
    rd[0] = r[1] * d[2] - r[2] * d[1]; rd[1] = r[2] * d[0] - r[0] * d[2]; rd[2] = r[0] * d[1] - r[1] * d[0]
    _inv_inertia_world(self, i, rd, al)
    out[0] += share * (d[0] * self.inv_mass[i] + al[1] * r[2] - al[2] * r[1])
    out[1] += share * (d[1] * self.inv_mass[i] + al[2] * r[0] - al[0] * r[2])
    out[2] += share * (d[2] * self.inv_mass[i] + al[0] * r[1] - al[1] * r[0])

cdef void _dashpot(Engine self, int tid, int ia, int ib, int wall, const double* geo) noexcept nogil:
    """Viscous normal (Eq. 2.55) and tangential (Eq. 2.57) dashpots of one bridge, each
    integrated exactly over the step (dashpot_impulse) for the relative motion of the
    two surface points.  The inverse effective mass w includes both bodies' rotation
    at the contact point.  Bridges are solved side by side (each sees the forces of
    steps 2-3, not the other bridges' dashpots); a body with k bridges lends each of
    them 1/k of its mass and inertia, so that the new velocity of each body is the mean
    of k dissipative two-body updates: with any number of stiff bridges a step can
    only take kinetic energy (convexity), never overshoot.  The normal dashpot is
    applied first and the tangential one sees its result."""
    cdef double va[3]
    cdef double vb[3]
    cdef double aa[3]
    cdef double ab[3]
    cdef double ra[3]
    cdef double rb[3]
    cdef double vrel[3]
    cdef double arel[3]
    cdef double resp[3]
    cdef double t[3]
    cdef double f[3]
    cdef double n0 = geo[0], n1 = geo[1], n2 = geo[2], c_n = geo[6], c_t = geo[7]
    cdef double ka = <double>self.lq_k[ia], kb = 0.0, u, an, wn, jn, jt, u_end, s, at, wt
    cdef double dt = self.dt, nrm
    cdef const double* p = &geo[3]
    cdef int m
    _point_kinematics(self, ia, p, va, aa, ra)
    if ib >= 0:
        kb = <double>self.lq_k[ib]
        _point_kinematics(self, ib, p, vb, ab, rb)
    else:
        _wall_velocity(self, wall, p, vb)
        ab[0] = 0.0; ab[1] = 0.0; ab[2] = 0.0     # a wall turning steadily: no tangential acceleration
        # (rb is read only for a second body; set for GCC, which after inlining
        # _response cannot see that its reads and this branch exclude each other)
        rb[0] = 0.0; rb[1] = 0.0; rb[2] = 0.0
    for m in range(3):
        vrel[m] = vb[m] - va[m]; arel[m] = ab[m] - aa[m]
    # normal
    u = vrel[0] * n0 + vrel[1] * n1 + vrel[2] * n2
    an = arel[0] * n0 + arel[1] * n1 + arel[2] * n2
    resp[0] = 0.0; resp[1] = 0.0; resp[2] = 0.0
    _response(self, ia, ra, geo, ka, resp)
    if ib >= 0:
        _response(self, ib, rb, geo, kb, resp)
    wn = resp[0] * n0 + resp[1] * n1 + resp[2] * n2
    jn = 0.0
    if c_n > 0.0 and wn > 0.0:
        jn = dashpot_impulse(u, an, c_n, wn, dt, &u_end)
        self.lq_diss_t[tid, 0] += jn * 0.5 * (u + u_end)
        for m in range(3):
            vrel[m] -= jn * resp[m]
    # tangential, along the relative slip (or, at rest, the way the forces push it)
    jt = 0.0
    if c_t > 0.0:
        u = vrel[0] * n0 + vrel[1] * n1 + vrel[2] * n2
        t[0] = vrel[0] - u * n0; t[1] = vrel[1] - u * n1; t[2] = vrel[2] - u * n2
        s = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
        if s == 0.0:
            an = arel[0] * n0 + arel[1] * n1 + arel[2] * n2
            t[0] = arel[0] - an * n0; t[1] = arel[1] - an * n1; t[2] = arel[2] - an * n2
            s = sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2])
            nrm = 0.0
        else:
            nrm = s
        if s > 0.0:
            t[0] /= s; t[1] /= s; t[2] /= s
            at = arel[0] * t[0] + arel[1] * t[1] + arel[2] * t[2]
            resp[0] = 0.0; resp[1] = 0.0; resp[2] = 0.0
            _response(self, ia, ra, t, ka, resp)
            if ib >= 0:
                _response(self, ib, rb, t, kb, resp)
            wt = resp[0] * t[0] + resp[1] * t[1] + resp[2] * t[2]
            if wt > 0.0:
                jt = dashpot_impulse(nrm, at, c_t, wt, dt, &u_end)
                self.lq_diss_t[tid, 0] += jt * 0.5 * (nrm + u_end)
    else:
        # no tangential dashpot: jt = 0, but f below takes jt * t, and 0 times an
        # unset t could be NaN
        t[0] = 0.0; t[1] = 0.0; t[2] = 0.0
    if jn == 0.0 and jt == 0.0:
        return
    # impulse J along n and t on A (toward B's motion), -J on B, as forces over dt
    f[0] = (jn * n0 + jt * t[0]) / dt
    f[1] = (jn * n1 + jt * t[1]) / dt
    f[2] = (jn * n2 + jt * t[2]) / dt
    _accumulate_liquid(self, tid, ia, f, ra)
    if ib >= 0:
        f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
        _accumulate_liquid(self, tid, ib, f, rb)

cdef inline void _accumulate_liquid(Engine self, int tid, int i, const double* f, const double* r) noexcept nogil:
    cdef double* o = &self.lq_ft[tid, i, 0]
    o[0] += f[0]; o[1] += f[1]; o[2] += f[2]
    o[3] += r[1] * f[2] - r[2] * f[1]
    o[4] += r[2] * f[0] - r[0] * f[2]
    o[5] += r[0] * f[1] - r[1] * f[0]

cdef void _liquid_dashpots(Engine self) noexcept nogil:
    """Stage 3b: every live bridge's dashpots against the step's other forces."""
    cdef int n = self.n, nth = self.nthreads, i, k, t, w, m, live = 0, kp, ip
    cdef int npairs = self.npairs, nitems = self.npairs + (self.n if self.liquid_walls else 0)
    for i in range(n):
        self.lq_k[i] = 0
    for k in range(self.npairs):
        if self.l_on[k] and (self.l_geo[k, 6] > 0.0 or self.l_geo[k, 7] > 0.0):
            self.lq_k[self.pair_i[k]] += 1
            self.lq_k[self.pair_j[k]] += 1
            live += 1
    if self.liquid_walls:
        for i in range(n):
            for w in range(self.nwalls):
                if self.lw_on[i, w] and (self.lw_geo[i, w, 6] > 0.0 or self.lw_geo[i, w, 7] > 0.0):
                    self.lq_k[i] += 1
                    live += 1
            for w in range(self.nmesh):
                if self.lm_on[i, w] and (self.lm_geo[i, w, 6] > 0.0 or self.lm_geo[i, w, 7] > 0.0):
                    self.lq_k[i] += 1
                    live += 1
    self.liquid_stage_runs += 1
    if live == 0:
        return
    # one parallel region for pair and wall bridges (items >= npairs are particles)
    for kp in prange(nitems, num_threads=nth, schedule="static"):
        if kp < npairs:
            if self.l_on[kp] and (self.l_geo[kp, 6] > 0.0 or self.l_geo[kp, 7] > 0.0):
                _dashpot(self, threadid(), self.pair_i[kp], self.pair_j[kp], 0, &self.l_geo[kp, 0])
        else:
            for w in range(self.nwalls):
                if self.lw_on[kp - npairs, w] and (self.lw_geo[kp - npairs, w, 6] > 0.0
                                                  or self.lw_geo[kp - npairs, w, 7] > 0.0):
                    _dashpot(self, threadid(), kp - npairs, -1, w, &self.lw_geo[kp - npairs, w, 0])
            for w in range(self.nmesh):
                if self.lm_on[kp - npairs, w] and (self.lm_geo[kp - npairs, w, 6] > 0.0
                                                  or self.lm_geo[kp - npairs, w, 7] > 0.0):
                    _dashpot(self, threadid(), kp - npairs, -1, self.nwalls + w, &self.lm_geo[kp - npairs, w, 0])
    for ip in prange(n, num_threads=nth, schedule="static"):
        for t in range(nth):
            for m in range(6):
                self.ft[ip, m] += self.lq_ft[t, ip, m]
                self.lq_ft[t, ip, m] = 0.0
