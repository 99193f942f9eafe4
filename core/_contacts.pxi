# The contact stages ("contacts_dry", "contacts_wet", "contacts_members") and the
# overlap guard: the narrow phase through the contact table's kernels (core/contact/),
# the normal and tangential laws (core/_laws.pxd), and the forces on both bodies.
# Included by _engine.pyx: each function takes the Engine first.

cdef inline void _lever(Engine self, int i, const double* p, double* r) noexcept nogil:
    """r = p - x_i, the lever of world point p about particle i's centre."""
    cdef const double* x = &self.pos[i, 0]
    r[0] = p[0] - x[0]; r[1] = p[1] - x[1]; r[2] = p[2] - x[2]

cdef inline void _accumulate(Engine self, int tid, int i, const double* f, const double* p) noexcept nogil:
    """Force f acting at world point p on particle i, into thread tid's buffer."""
    cdef double r[3]
    _lever(self, i, p, r)
    _accumulate_at(self, tid, i, f, r)

cdef inline void _accumulate_at(Engine self, int tid, int i, const double* f, const double* r) noexcept nogil:
    """Force f acting at lever r (from _lever) on particle i, into thread tid's buffer."""
    # (row pointers: the compiler cannot hoist a memoryview's base and stride past the
    # stores, so each indexed access would reload them)
    cdef double rx = r[0], ry = r[1], rz = r[2]
    cdef double* o
    if tid == 0:
        o = &self.ft[i, 0]
    else:
        o = &self.ft_extra[tid - 1, i, 0]
    o[0] += f[0]; o[1] += f[1]; o[2] += f[2]
    o[3] += ry * f[2] - rz * f[1]
    o[4] += rz * f[0] - rx * f[2]
    o[5] += rx * f[1] - ry * f[0]

cdef inline void _surface_velocity(Engine self, int i, const double* p, double* v) noexcept nogil:
    cdef double r[3]
    _lever(self, i, p, r)
    _velocity_at(self, i, r, v)

cdef inline void _velocity_at(Engine self, int i, const double* r, double* v) noexcept nogil:
    """Velocity of particle i's material point at lever r: u + omega x r."""
    cdef const double* u = &self.vel[i, 0]
    cdef const double* w = &self.omw[i, 0]
    cdef double rx = r[0], ry = r[1], rz = r[2]
    cdef double wx = w[0], wy = w[1], wz = w[2]
    v[0] = u[0] + wy * rz - wz * ry
    v[1] = u[1] + wz * rx - wx * rz
    v[2] = u[2] + wx * ry - wy * rx

cdef inline double _normal_force(Engine self, const Contact* c, double v_approach, double r_star,
                                 double m_star, double* dmax, double* k_normal) noexcept nogil:
    if self.normal_law.model == NORMAL_WALTON_BRAUN:
        k_normal[0] = self.normal_law.k1
        return walton_braun_force(c.depth, dmax, &self.normal_law)
    # Hertz keeps no normal history; delta_max still marks the contact live, so that its
    # tangential history is cleared once it parts and its start counts as an impact
    if c.depth > dmax[0]:
        dmax[0] = c.depth
    return hertz_force(c.depth, v_approach, r_star, m_star, &self.normal_law, k_normal)

cdef inline void _impact(Engine self, int tid, int kind, double m_star, double v_approach) noexcept nogil:
    """Count a contact's start in the impact-energy spectrum of its kind (0 particle-
    particle, 1 the analytic walls, 2 + m mesh wall m): E = m* v_n^2 / 2 at the first
    touch, in IMPACT_BINS_PER_DECADE bins per decade from 10^IMPACT_LOG10_LO J."""
    cdef double e = 0.5 * m_star * v_approach * v_approach
    cdef int b = 0
    if e > 0.0:
        b = <int>floor((log10(e) - IMPACT_LOG10_LO) * IMPACT_BINS_PER_DECADE)
        if b < 0:
            b = 0
        elif b >= IMPACT_BINS:
            b = IMPACT_BINS - 1
    self.impacts_t[tid, kind * IMPACT_BINS + b] += 1

cdef inline bint _apart_by_bounds(Engine self, int i, int j, Contact* c) noexcept nogil:
    """The bounding-sphere test of pair (i, j): 1 with c.depth = minus the bounding
    spheres' gap when they do not overlap."""
    cdef double dx, dy, dz, dd, rr
    dx = self.pos[j, 0] - self.pos[i, 0]
    dy = self.pos[j, 1] - self.pos[i, 1]
    dz = self.pos[j, 2] - self.pos[i, 2]
    rr = 2.0 * self.bound_radius
    dd = dx * dx + dy * dy + dz * dz
    if dd < rr * rr:
        return 0
    c.depth = rr - sqrt(dd)
    return 1

cdef inline bint _tablet_pair_contact(Engine self, int k, Contact* c) noexcept nogil:
    """Narrow phase of listed tablet pair k, with its certificate."""
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    if _apart_by_bounds(self, i, j, c):
        return 0
    return tablet_tablet_cached(&self.tshape, &self.pos[i, 0], &self.rot[i, 0],
                                &self.pos[j, 0], &self.rot[j, 0], &self.h_hint[k, 0],
                                &self.h_cert[k, 0], &self.h_plb[k, 0], c)

cdef inline bint _sphere_pair_contact(Engine self, int k, Contact* c) noexcept nogil:
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    if _apart_by_bounds(self, i, j, c):
        return 0
    return sphere_sphere(self.sphere_radius, &self.pos[i, 0],
                         self.sphere_radius, &self.pos[j, 0], c)

cdef inline bint _capsule_pair_contact(Engine self, int k, Contact* c) noexcept nogil:
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    if _apart_by_bounds(self, i, j, c):
        return 0
    return capsule_capsule(&self.cshape, &self.pos[i, 0], &self.rot[i, 0],
                           &self.pos[j, 0], &self.rot[j, 0], c)

cdef inline bint _pair_contact(Engine self, int k, Contact* c) noexcept nogil:
    """Narrow phase of listed pair k: the contact table's particle-particle kernel."""
    if self.pair_kernel == KERNEL_TABLET_TABLET:
        return _tablet_pair_contact(self, k, c)
    if self.pair_kernel == KERNEL_CAPSULE_CAPSULE:
        return _capsule_pair_contact(self, k, c)
    return _sphere_pair_contact(self, k, c)

cdef inline bint _pair_gap(Engine self, int k, Contact* g) noexcept nogil:
    """Listed pair k's geometry also when apart, for its live bridge: 1 with g filled
    (depth = -gap) when the gap is within the rupture distance's search, else 0.
    The same kernels as the dry contact; the tablets' gap search is warm-started from
    the bridge's own hint, so the dry history is untouched."""
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    cdef double dx, dy, dz, rr
    if self.pair_kernel == KERNEL_TABLET_TABLET:
        dx = self.pos[j, 0] - self.pos[i, 0]
        dy = self.pos[j, 1] - self.pos[i, 1]
        dz = self.pos[j, 2] - self.pos[i, 2]
        rr = 2.0 * self.bound_radius + self.liquid.rupture
        if dx * dx + dy * dy + dz * dz >= rr * rr:
            return 0
        tablet_tablet_ex(&self.tshape, &self.pos[i, 0], &self.rot[i, 0],
                         &self.pos[j, 0], &self.rot[j, 0], &self.l_hint[k, 0], g,
                         self.liquid.rupture)
        return g.depth >= -self.liquid.rupture
    if self.pair_kernel == KERNEL_CAPSULE_CAPSULE:
        capsule_capsule(&self.cshape, &self.pos[i, 0], &self.rot[i, 0], &self.pos[j, 0], &self.rot[j, 0], g)
        return 1
    sphere_sphere(self.sphere_radius, &self.pos[i, 0], self.sphere_radius, &self.pos[j, 0], g, 1)
    return 1

cdef inline void _pair_force(Engine self, int k, int tid, int i, int j, const Contact* c,
                             double r_star, double m_star) noexcept nogil:
    """The contact force between bodies i and j at c (normal law, Walton tangential
    history in pair slot k), on both: -fn n + T on i, the opposite on j.  The two
    levers are taken once, for the velocities and the torques."""
    cdef double ra[3]
    cdef double rb[3]
    cdef double va[3]
    cdef double vb[3]
    cdef double vrel[3]
    cdef double f[3]
    cdef double fn, kn, vn
    _lever(self, i, c.point, ra)
    _lever(self, j, c.point, rb)
    _velocity_at(self, i, ra, va)
    _velocity_at(self, j, rb, vb)
    vrel[0] = vb[0] - va[0]; vrel[1] = vb[1] - va[1]; vrel[2] = vb[2] - va[2]
    vn = -(vrel[0] * c.normal[0] + vrel[1] * c.normal[1] + vrel[2] * c.normal[2])
    if self.h_dmax[k] == 0.0 and not self.clump:
        _impact(self, tid, 0, 1.0 / (self.inv_mass[i] + self.inv_mass[j]), vn)
    fn = _normal_force(self, c, vn, r_star, m_star, &self.h_dmax[k], &kn)
    walton_tangential(c.normal, vrel, self.dt, fn, kn, &self.pair_tangent,
                      &self.h_T[k, 0], &self.h_tstar[k], &self.h_dir[k])
    f[0] = -fn * c.normal[0] + self.h_T[k, 0]
    f[1] = -fn * c.normal[1] + self.h_T[k, 1]
    f[2] = -fn * c.normal[2] + self.h_T[k, 2]
    _accumulate_at(self, tid, i, f, ra)
    f[0] = -f[0]; f[1] = -f[1]; f[2] = -f[2]
    _accumulate_at(self, tid, j, f, rb)

cdef inline void _clear_pair_history(Engine self, int k) noexcept nogil:
    if self.h_dmax[k] != 0.0:
        self.h_dmax[k] = 0.0; self.h_tstar[k] = 0.0; self.h_dir[k] = 0
        self.h_T[k, 0] = 0.0; self.h_T[k, 1] = 0.0; self.h_T[k, 2] = 0.0

cdef inline void _pair_response(Engine self, int k, int tid, bint touching, const Contact* c) noexcept nogil:
    """Pair k's contact force on both bodies, or its history cleared when apart."""
    cdef int i = self.pair_i[k], j = self.pair_j[k]
    cdef double r_star, m_star
    if not touching:
        _clear_pair_history(self, k)
        return
    if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
        self.maxdepth_t[tid, 0] = c.depth
    self.counts_t[tid, c.pair_class] += 1
    # (one call site, so the compiler can take the force law in line)
    r_star = 0.0; m_star = 0.0
    if self.normal_law.model == NORMAL_HERTZ:
        r_star = 0.5 * self.sphere_radius
        m_star = 1.0 / (self.inv_mass[i] + self.inv_mass[j])
    _pair_force(self, k, tid, i, j, c, r_star, m_star)

# The step runs _pair_sphere or the tablet pairs and _walls (dry) or _pair_wet/_walls_wet
# (the scene has [liquid]), chosen once per step: a call into the liquid code, even one
# never taken, keeps each Contact in memory and cost a dry sphere step 2.5 % (against
# the liquid-free build, PANCOAT_VARIANT=noliquid).
# The dry pairs of each shape have a function of their own: sharing one, the spheres
# paid for the tablet kernel's registers and stack (3 % of a sphere step).
cdef void _pair_sphere(Engine self, int k, int tid) noexcept nogil:
    """Dry sphere pair k (see _pair_settle)."""
    cdef Contact c
    _pair_settle(self, k, tid, _sphere_pair_contact(self, k, &c), &c)

cdef void _pair_dry(Engine self, int k, int tid) noexcept nogil:
    """Dry pair k of any other kernel (the table's, through _pair_contact)."""
    cdef Contact c
    _pair_settle(self, k, tid, _pair_contact(self, k, &c), &c)

# (dry tablet pairs: _dry_contacts runs _tablet_pair_contact, then _pair_apart or,
# in a loop of their own, _pair_response)

cdef inline void _pair_apart(Engine self, int k, const Contact* c) noexcept nogil:
    """A dry pair found apart: its history cleared, and its wait.  The kernels' depth
    is then <= -gap (exact, or a bound), and the pair cannot close before the budget
    has grown by that gap."""
    _clear_pair_history(self, k)
    if c.depth < 0.0 and self.wait_apart:
        # (the 1e-12 bounding radii cover the rounding of the gap and of the budget)
        self.h_skip[k] = self.motion - c.depth - 1e-12 * self.bound_radius

cdef inline void _pair_settle(Engine self, int k, int tid, bint touching, const Contact* c) noexcept nogil:
    """A dry pair's force, or its wait (_pair_apart)."""
    if touching:
        _pair_response(self, k, tid, 1, c)
    else:
        _pair_apart(self, k, c)

cdef void _pair_wet(Engine self, int k, int tid) noexcept nogil:
    cdef Contact c
    cdef bint touching = _pair_contact(self, k, &c)
    _pair_liquid(self, k, tid, touching, &c)
    _pair_response(self, k, tid, touching, &c)

cdef inline bint _wall_kernel(Engine self, int w, const double* x, const double* R, Contact* c,
                              bint apart) noexcept nogil:
    """A body (or clump member) at x, turned by R, against wall w: the contact table's
    kernel for that wall.  apart = 1 fills the contact also when apart, for the
    liquid bridges (depth = -gap)."""
    cdef int kern = self.wall_kernel[w]
    if kern == KERNEL_TABLET_PLANE:
        return tablet_plane(&self.tshape, x, R, self.wall_point[w], self.wall_normal[w], c, apart)
    if kern == KERNEL_TABLET_DRUM:
        if apart:
            return tablet_drum_ex(&self.tshape, x, R, self.drum_radius, c, self.liquid.rupture)
        return tablet_drum(&self.tshape, x, R, self.drum_radius, c)
    if kern == KERNEL_CAPSULE_PLANE:
        return capsule_plane(&self.cshape, x, R, self.wall_point[w], self.wall_normal[w], c)
    if kern == KERNEL_CAPSULE_DRUM:
        return capsule_drum(&self.cshape, x, R, self.drum_radius, c)
    if kern == KERNEL_SPHERE_PLANE:
        return sphere_plane(self.sphere_radius, x, self.wall_point[w], self.wall_normal[w], c, apart)
    return sphere_drum(self.sphere_radius, x, self.drum_radius, c, apart)

cdef inline bint _wall_reach(Engine self, int w, const double* x, double reach) noexcept nogil:
    """Whether a body of bounding radius `reach` at x may touch wall w (the cheap
    reject before its kernel)."""
    cdef double radial2
    if self.wall_kind[w] == WALL_PLANE:
        return ((x[0] - self.wall_point[w][0]) * self.wall_normal[w][0]
                + (x[1] - self.wall_point[w][1]) * self.wall_normal[w][1]
                + (x[2] - self.wall_point[w][2]) * self.wall_normal[w][2]) < reach
    radial2 = x[0] * x[0] + x[2] * x[2]
    return radial2 > (self.drum_radius - reach) * (self.drum_radius - reach)

cdef inline bint _wall_contact(Engine self, int i, int w, Contact* c, double* r_star) noexcept nogil:
    """Particle i against wall w (the table's kernel, after a bounding-sphere reject);
    r_star is the radius the Hertz law uses there (spheres: r on a plane, and
    1/R* = 1/r - 1/R_drum on the concave drum, docs/physics.md §4)."""
    r_star[0] = self.sphere_radius if self.wall_kind[w] == WALL_PLANE else self.drum_r_star
    if _wall_reach(self, w, &self.pos[i, 0], self.bound_radius):
        return _wall_kernel(self, w, &self.pos[i, 0], &self.rot[i, 0], c, 0)
    return 0

cdef inline void _wall_force(Engine self, int h, int w, int tid, int i, const Contact* c,
                             double r_star) noexcept nogil:
    """The force of wall w on body i at c (the wall's surface velocity included;
    history in wall slot h: the particle, or the clump member, that touches)."""
    cdef double r[3]
    cdef double vp[3]
    cdef double vw[3]
    cdef double vrel[3]
    cdef double f[3]
    cdef double fn, kn, vn
    _lever(self, i, c.point, r)
    _velocity_at(self, i, r, vp)
    if self.wall_moves[w]:
        # drum and end walls turn about +y: v = omega e_y x p
        vw[0] = self.omega * c.point[2]; vw[1] = 0.0; vw[2] = -self.omega * c.point[0]
    else:
        vw[0] = 0.0; vw[1] = 0.0; vw[2] = 0.0
    vrel[0] = vw[0] - vp[0]; vrel[1] = vw[1] - vp[1]; vrel[2] = vw[2] - vp[2]
    vn = -(vrel[0] * c.normal[0] + vrel[1] * c.normal[1] + vrel[2] * c.normal[2])
    if self.w_dmax[h, w] == 0.0 and not self.clump:
        _impact(self, tid, 1, self.mass[i], vn)
    fn = _normal_force(self, c, vn, r_star, self.mass[i], &self.w_dmax[h, w], &kn)
    walton_tangential(c.normal, vrel, self.dt, fn, kn, &self.wall_tangent,
                      &self.w_T[h, w, 0], &self.w_tstar[h, w], &self.w_dir[h, w])
    f[0] = -fn * c.normal[0] + self.w_T[h, w, 0]
    f[1] = -fn * c.normal[1] + self.w_T[h, w, 1]
    f[2] = -fn * c.normal[2] + self.w_T[h, w, 2]
    _accumulate_at(self, tid, i, f, r)

cdef inline void _clear_wall_history(Engine self, int h, int w) noexcept nogil:
    if self.w_dmax[h, w] != 0.0:
        self.w_dmax[h, w] = 0.0; self.w_tstar[h, w] = 0.0; self.w_dir[h, w] = 0
        self.w_T[h, w, 0] = 0.0; self.w_T[h, w, 1] = 0.0; self.w_T[h, w, 2] = 0.0

cdef inline void _wall_response(Engine self, int i, int w, int tid, bint touching, const Contact* c,
                                double r_star) noexcept nogil:
    """The wall contact's force on particle i, or its history cleared when apart."""
    if not touching:
        _clear_wall_history(self, i, w)
        return
    if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
        self.maxdepth_t[tid, 0] = c.depth
    self.counts_t[tid, 3 + (1 if c.pair_class != PAIR_PATCH_PATCH else 0)] += 1
    _wall_force(self, i, w, tid, i, c, r_star)

cdef void _walls(Engine self, int i, int tid) noexcept nogil:
    cdef Contact c
    cdef double r_star
    cdef int w
    cdef bint touching
    cdef unsigned char near = self.wall_near[i]     # 0 for fixed bodies (_near_walls)
    if near == 0:
        return
    for w in range(self.nwalls):
        if near & (1 << w):
            # (the kernel first: C leaves the order of a call's arguments open, and
            # r_star passed beside the call that sets it could be read before)
            touching = _wall_contact(self, i, w, &c, &r_star)
            _wall_response(self, i, w, tid, touching, &c, r_star)

cdef void _walls_wet(Engine self, int i, int tid) noexcept nogil:
    cdef Contact c
    cdef double r_star
    cdef int w
    cdef bint touching
    if self.fixed[i]:
        return
    for w in range(self.nwalls):
        touching = _wall_contact(self, i, w, &c, &r_star)
        if self.liquid_walls:
            _wall_liquid(self, i, w, tid, touching, &c)
        _wall_response(self, i, w, tid, touching, &c, r_star)
    if self.ntri:
        _mesh_walls_if(self, i, tid)      # (with their bridges when liquid_walls: _mesh_liquid)

# ------------------------------------------------------------------ clumps
# Multi-sphere tablets (clump): every member is a sphere of radius sphere_radius
# fixed in its body's frame.  Contacts are sphere kernels on members, with history
# per member pair (the neighbour list) and per member and wall; the force acts on the
# parent body at the contact point, so the lever arm is (point - body centre) and the
# contact velocity is the parent's v + w x r.  Members touching count as patch-patch.
cdef double _place_members(Engine self) noexcept nogil:
    """World positions of all members from their bodies' poses (x + R off); returns
    the largest squared displacement of a member since the last list build."""
    cdef int a, i
    cdef double dx, dy, dz, dd, mx = 0.0
    cdef const double* R
    cdef const double* o
    cdef double* x
    for a in range(self.nmembers):
        i = self.mbody[a]
        R = &self.rot[i, 0]
        o = &self.moff[a, 0]
        x = &self.mpos[a, 0]
        x[0] = self.pos[i, 0] + R[0] * o[0] + R[1] * o[1] + R[2] * o[2]
        x[1] = self.pos[i, 1] + R[3] * o[0] + R[4] * o[1] + R[5] * o[2]
        x[2] = self.pos[i, 2] + R[6] * o[0] + R[7] * o[1] + R[8] * o[2]
        dx = x[0] - self.mpos_built[a, 0]
        dy = x[1] - self.mpos_built[a, 1]
        dz = x[2] - self.mpos_built[a, 2]
        dd = dx * dx + dy * dy + dz * dz
        if dd > mx:
            mx = dd
    return mx

cdef void _member_pair(Engine self, int k, int tid) noexcept nogil:
    """Listed member pair k (members of two different bodies); walton-braun only
    (scene.py refuses hertz for clumps)."""
    cdef int a = self.pair_i[k], b = self.pair_j[k]
    cdef Contact c
    if not sphere_sphere(self.sphere_radius, &self.mpos[a, 0], self.sphere_radius, &self.mpos[b, 0], &c):
        _clear_pair_history(self, k)
        return
    if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
        self.maxdepth_t[tid, 0] = c.depth
    self.counts_t[tid, PAIR_PATCH_PATCH] += 1
    _pair_force(self, k, tid, self.mbody[a], self.mbody[b], &c, 0.0, 0.0)

cdef void _member_walls(Engine self, int a, int tid) noexcept nogil:
    """Member a against every wall (history per member and wall)."""
    cdef int w, touching, i = self.mbody[a]
    cdef Contact c
    cdef double radial2, rm = self.sphere_radius
    cdef const double* x = &self.mpos[a, 0]
    if self.fixed[i]:
        return
    for w in range(self.nwalls):
        touching = 0
        if _wall_reach(self, w, x, rm):
            touching = _wall_kernel(self, w, x, &self.rot[i, 0], &c, 0)
        if not touching:
            _clear_wall_history(self, a, w)
            continue
        if PANCOAT_GUARD_OVERLAP and c.depth > self.maxdepth_t[tid, 0]:
            self.maxdepth_t[tid, 0] = c.depth
        self.counts_t[tid, 3] += 1
        _wall_force(self, a, w, tid, i, &c, 0.0)

# ------------------------------------------------------------------ the contact stages
cdef inline void _zero_ft(Engine self) noexcept nogil:
    cdef int i
    for i in range(self.n):
        self.ft[i, 0] = 0.0; self.ft[i, 1] = 0.0; self.ft[i, 2] = 0.0
        self.ft[i, 3] = 0.0; self.ft[i, 4] = 0.0; self.ft[i, 5] = 0.0

cdef void _dry_contacts(Engine self) noexcept nogil:
    """The contacts of a dry step in one parallel region, with no barrier inside: each
    thread takes a contiguous share of the listed pairs, lists those whose wait is
    over (branch-free: a walk that skipped would mispredict on every other pair),
    evaluates them, then takes its share of the bodies' walls.  Only thread 0 writes
    ft (the others have ft_extra), so it zeroes ft first itself."""
    cdef int nth = self.nthreads, n = self.n, npairs = self.npairs
    # (set here although each thread sets its own: Cython passes the variables of a
    # parallel block in as firstprivate, and GCC warns of copying uninitialised ones)
    cdef int tid = 0, team = 1, lo = 0, hi = 0, mm = 0, kp = 0, ip = 0, k = 0, nt = 0
    cdef double budget = self.motion
    with parallel(num_threads=nth):
        tid = threadid()
        team = pancoat_team_size()      # OpenMP may grant fewer threads than asked
        if tid == 0:
            _zero_ft(self)
        if team == nth:
            lo = self.pair_split[tid]
            hi = self.pair_split[tid + 1]
        else:
            lo = <int>((<long long>npairs * tid) // team)
            hi = <int>((<long long>npairs * (tid + 1)) // team)
        mm = lo
        for kp in range(lo, hi):
            self.active[mm] = kp
            mm = mm + (self.h_skip[kp] <= budget)
        self.evals_t[tid, 0] = mm - lo
        if self.pair_cached:
            # the narrow phase of all, then the forces of those touching: two loops
            # of like work, each its own branches, not one that alternates
            nt = lo
            for kp in range(lo, mm):
                k = self.active[kp]
                self.touched[nt] = k
                if _tablet_pair_contact(self, k, &self.cbuf[nt]):
                    nt = nt + 1
                else:
                    _pair_apart(self, k, &self.cbuf[nt])
            for kp in range(lo, nt):
                _pair_response(self, self.touched[kp], tid, 1, &self.cbuf[kp])
        elif self.pair_kernel == KERNEL_SPHERE_SPHERE:
            for kp in range(lo, mm):
                _pair_sphere(self, self.active[kp], tid)
        else:
            for kp in range(lo, mm):
                _pair_dry(self, self.active[kp], tid)
        lo = <int>((<long long>n * tid) // team)
        hi = <int>((<long long>n * (tid + 1)) // team)
        for ip in range(lo, hi):
            _walls(self, ip, tid)
            if self.ntri:
                _mesh_walls_if(self, ip, tid)
    for tid in range(nth):
        self.pair_evals += self.evals_t[tid, 0]
        self.evals_t[tid, 0] = 0

cdef inline void _reset_tallies(Engine self) noexcept nogil:
    """The step's per-thread tallies, before its contacts."""
    cdef int t, k
    for t in range(self.nthreads):
        for k in range(NCOUNT):
            self.counts_t[t, k] = 0
        self.maxdepth_t[t, 0] = 0.0
        self.maxdisp_t[t, 0] = 0.0
        self.vmax2_t[t, 0] = 0.0
        self.wmax2_t[t, 0] = 0.0
    if self.ntri:
        self.mesh_cos = cos(self.drum_angle)
        self.mesh_sin = sin(self.drum_angle)

cdef void _wet_contacts(Engine self) noexcept nogil:
    """Contacts with liquid bridges: every listed pair and every wall, each contact's
    bridge beside its dry force (the bridges outlive the touch, so nothing waits)."""
    cdef int kp, ip, nth = self.nthreads
    _zero_ft(self)
    for kp in prange(self.npairs, num_threads=nth, schedule="static"):
        _pair_wet(self, kp, threadid())
    for ip in prange(self.n, num_threads=nth, schedule="static"):
        _walls_wet(self, ip, threadid())

cdef void _member_contacts(Engine self) noexcept nogil:
    """Clumps: member pairs of different bodies, then every member against the walls."""
    cdef int kp, ip, nth = self.nthreads
    _zero_ft(self)
    for kp in prange(self.npairs, num_threads=nth, schedule="static"):
        _member_pair(self, kp, threadid())
    for ip in prange(self.nmembers, num_threads=nth, schedule="static"):
        _member_walls(self, ip, threadid())

cdef int _overlap_guard(Engine self) noexcept nogil:
    cdef int t
    cdef double md = 0.0
    for t in range(self.nthreads):
        if self.maxdepth_t[t, 0] > md:
            md = self.maxdepth_t[t, 0]
    if not (md <= self.depth_limit):
        self.fail_status = STATUS_OVERLAP
        self.fail_value = md
        return STATUS_OVERLAP
    return STATUS_OK
