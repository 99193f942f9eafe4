# The stages "integrate" and "end_of_step": leapfrog, the rotation, the guard's speed
# bound folded in; the motion budget, the drum's turn and the guard's verdict.
# Included by _engine.pyx: each function takes the Engine first.

cdef void _integrate(Engine self, int i, int tid) noexcept nogil:
    cdef double dt = self.dt, ax, ay, az, tbx, tby, tbz, wx, wy, wz, dwx, dwy, dwz
    cdef double Ix, Iy, Iz, gx, gy, gz, v2
    cdef double* wb
    cdef double* dw
    cdef double* ow
    cdef const double* Ib
    cdef const double* iI
    cdef double* R = &self.rot[i, 0]
    cdef double* o = &self.ft[i, 0]
    cdef int t
    for t in range(self.nthreads - 1):
        o[0] += self.ft_extra[t, i, 0]; o[1] += self.ft_extra[t, i, 1]; o[2] += self.ft_extra[t, i, 2]
        o[3] += self.ft_extra[t, i, 3]; o[4] += self.ft_extra[t, i, 4]; o[5] += self.ft_extra[t, i, 5]
        self.ft_extra[t, i, 0] = 0.0; self.ft_extra[t, i, 1] = 0.0; self.ft_extra[t, i, 2] = 0.0
        self.ft_extra[t, i, 3] = 0.0; self.ft_extra[t, i, 4] = 0.0; self.ft_extra[t, i, 5] = 0.0
    if self.fixed[i]:
        return
    if self.damping != 0.0:
        _cundall_damping(self, i, o)
    if self.isotropic:
        _integrate_sphere(self, i, tid, o)
        return
    v2 = _leapfrog(self, i, o)
    # torque into the body frame: tau_b = R^T tau
    tbx = R[0] * o[3] + R[3] * o[4] + R[6] * o[5]
    tby = R[1] * o[3] + R[4] * o[4] + R[7] * o[5]
    tbz = R[2] * o[3] + R[5] * o[4] + R[8] * o[5]
    # (row pointers, as in _accumulate: indexed memoryview access reloads base and
    # stride after every store)
    wb = &self.omb[i, 0]
    dw = &self.domega[i, 0]
    Ib = &self.inertia[i, 0]
    iI = &self.inv_inertia[i, 0]
    Ix = Ib[0]; Iy = Ib[1]; Iz = Ib[2]
    # per-step constants of Eq. 2.9-2.11: tau/I and (I_j - I_k)/I_i, times dt
    ax = iI[0] * dt; ay = iI[1] * dt; az = iI[2] * dt
    tbx *= ax; tby *= ay; tbz *= az
    gx = (Iy - Iz) * ax; gy = (Iz - Ix) * ay; gz = (Ix - Iy) * az
    # Eq. 2.8: extrapolate with the last increment; Eq. 2.9-2.11: predict
    wx = wb[0] + 0.5 * dw[0]
    wy = wb[1] + 0.5 * dw[1]
    wz = wb[2] + 0.5 * dw[2]
    dwx = tbx + gx * wy * wz
    dwy = tby + gy * wz * wx
    dwz = tbz + gz * wx * wy
    # Eq. 2.12: correct the mid-step estimate; Eq. 2.13-2.15: corrected increments
    wx = wb[0] + 0.5 * dwx
    wy = wb[1] + 0.5 * dwy
    wz = wb[2] + 0.5 * dwz
    dwx = tbx + gx * wy * wz
    dwy = tby + gy * wz * wx
    dwz = tbz + gz * wx * wy
    # Eq. 2.16
    wx = wb[0] + dwx; wy = wb[1] + dwy; wz = wb[2] + dwz
    wb[0] = wx; wb[1] = wy; wb[2] = wz
    dw[0] = dwx; dw[1] = dwy; dw[2] = dwz
    # Eq. 2.50-2.52, the body-frame increment on the right
    if wx != 0.0 or wy != 0.0 or wz != 0.0:
        turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, True, (self.step & (RENORM_EVERY - 1)) == 0)
        quat_to_rot(&self.quat[i, 0], R)
    ow = &self.omw[i, 0]
    ow[0] = R[0] * wx + R[1] * wy + R[2] * wz
    ow[1] = R[3] * wx + R[4] * wy + R[5] * wz
    ow[2] = R[6] * wx + R[7] * wy + R[8] * wz
    _after_move(self, i, tid, v2, wx * wx + wy * wy + wz * wz)

cdef void _integrate_sphere(Engine self, int i, int tid, double* o) noexcept nogil:
    """Spheres: isotropic inertia makes Euler's equations (2.5-2.7) free of gyroscopic
    terms in any frame, so omega is stepped in the world frame (leapfrog, like Eq.
    2.3) and the orientation, kept only for output, turns by the world-frame
    increment on the left.  No rotation matrix is needed."""
    cdef double dt = self.dt, ii = self.inv_inertia[i, 0] * dt
    cdef double wx, wy, wz
    cdef double* w = &self.omw[i, 0]
    cdef double* wb = &self.omb[i, 0]
    cdef double v2 = _leapfrog(self, i, o)
    wx = w[0] + o[3] * ii
    wy = w[1] + o[4] * ii
    wz = w[2] + o[5] * ii
    w[0] = wx; w[1] = wy; w[2] = wz
    wb[0] = wx; wb[1] = wy; wb[2] = wz   # any frame will do
    # the orientation only feeds the output: the world-frame increment on the left
    turn_quaternion(&self.quat[i, 0], wx, wy, wz, dt, False, (self.step & (RENORM_EVERY - 1)) == 0)
    _after_move(self, i, tid, v2, wx * wx + wy * wy + wz * wz)

cdef inline void _cundall_damping(Engine self, int i, double* o) noexcept nogil:
    """Cundall's local non-viscous damping (Cundall 1987; Yade's NewtonIntegrator): each
    component of the net force F = m g + F_c and of the torque is scaled by
    1 - alpha sign(F_k v_k), alpha = self.damping, against the velocity v(n-1/2) and the
    world spin of the last step.  It takes energy out of every motion, rocking on a convex
    face included, so a bed comes to rest; only the settle phase turns it on
    (drum.settle_damping)."""
    cdef double a = self.damping, m = self.mass[i], f
    cdef const double* v = &self.vel[i, 0]
    cdef const double* w = &self.omw[i, 0]
    cdef int k
    for k in range(3):
        f = o[k] + m * self.gravity[k]
        if f * v[k] > 0.0:
            o[k] -= a * f
        elif f * v[k] < 0.0:
            o[k] += a * f
        if o[3 + k] * w[k] > 0.0:
            o[3 + k] -= a * o[3 + k]
        elif o[3 + k] * w[k] < 0.0:
            o[3 + k] += a * o[3 + k]

cdef inline double _leapfrog(Engine self, int i, const double* o) noexcept nogil:
    """Eq. 2.3-2.4: v(n+1/2) = v(n-1/2) + (g + F/m) dt, x(n+1) = x(n) + v(n+1/2) dt.
    Returns |v(n+1/2)|^2 for the guard's speed bound from registers (reloading vel[i]
    afterwards costs: any double* store may alias it)."""
    cdef double dt = self.dt, im = self.inv_mass[i], vx, vy, vz
    cdef double* v = &self.vel[i, 0]
    cdef double* x = &self.pos[i, 0]
    vx = v[0] + (self.gravity[0] + o[0] * im) * dt
    vy = v[1] + (self.gravity[1] + o[1] * im) * dt
    vz = v[2] + (self.gravity[2] + o[2] * im) * dt
    v[0] = vx; v[1] = vy; v[2] = vz
    x[0] += vx * dt
    x[1] += vy * dt
    x[2] += vz * dt
    return vx * vx + vy * vy + vz * vz

cdef inline void _after_move(Engine self, int i, int tid, double v2, double w2) noexcept nogil:
    """The guard's speed check and the neighbour list's displacement check, folded into
    the integration so they cost a few compares.  NaN fails every comparison, so
    "not (v2 <= limit)" catches a non-finite velocity too.  v2 = |v|^2 from _leapfrog.
    A spin alone is not bounded here (it cost 0.6 % of a sphere step): a runaway spin
    drives the contact forces and so the speeds, and a non-finite one is caught by
    Simulation's energy check after every chunk, before any frame is written.
    The largest |v|^2 and |omega|^2 feed the motion budget of the pairs kept apart."""
    cdef double dx, dy, dz, dd
    if PANCOAT_GUARD_SPEED and not (v2 <= self.speed_limit2):
        if self.bad_t[tid, 0] < 0:
            self.bad_t[tid, 0] = i
    dx = self.pos[i, 0] - self.pos_built[i, 0]
    dy = self.pos[i, 1] - self.pos_built[i, 1]
    dz = self.pos[i, 2] - self.pos_built[i, 2]
    dd = dx * dx + dy * dy + dz * dz
    if dd > self.maxdisp_t[tid, 0]:
        self.maxdisp_t[tid, 0] = dd
    if v2 > self.vmax2_t[tid, 0]:
        self.vmax2_t[tid, 0] = v2
    if w2 > self.wmax2_t[tid, 0]:
        self.wmax2_t[tid, 0] = w2

cdef void _integrate_all(Engine self) noexcept nogil:
    cdef int ip
    for ip in prange(self.n, num_threads=self.nthreads, schedule="static"):
        _integrate(self, ip, threadid())

cdef int _end_of_step(Engine self) noexcept nogil:
    """The motion budget, the step count and the drum's turn; then the guard's verdict
    on this step's speeds and the neighbour list's displacement check."""
    cdef int t, k, bad = -1, nth = self.nthreads
    cdef double vm = 0.0, wm = 0.0, mx = 0.0
    # the budget: in this step's move no pair closed by more than the two bodies'
    # largest displacement and, for a turn, turn times its lever (chord <= arc); the
    # 1e-6 and 1e-14 m cover rounding
    for t in range(nth):
        if self.vmax2_t[t, 0] > vm:
            vm = self.vmax2_t[t, 0]
        if self.wmax2_t[t, 0] > wm:
            wm = self.wmax2_t[t, 0]
    self.motion += (2.0 * (1.0 + 1e-6) * self.dt) * (sqrt(vm) + self.rot_reach * sqrt(wm)) + 1e-14
    self.step += 1
    self.drum_angle += self.omega * self.dt
    for t in range(nth):
        if self.bad_t[t, 0] >= 0 and bad < 0:
            bad = self.bad_t[t, 0]
        if self.maxdisp_t[t, 0] > mx:
            mx = self.maxdisp_t[t, 0]
    if bad >= 0:
        self.fail_particle = bad
        self.fail_status = STATUS_NONFINITE
        for k in range(3):
            if not (self.pos[bad, k] == self.pos[bad, k]) or not (self.vel[bad, k] == self.vel[bad, k]):
                return STATUS_NONFINITE
        self.fail_status = STATUS_SPEED
        return STATUS_SPEED
    # (clumps test their members' displacement in place_members)
    if mx > 0.25 * self.skin * self.skin and not self.clump:
        self.need_rebuild = 1
    # mesh walls: the list also goes stale once the drum has turned its farthest
    # triangle by half the skin (_mesh.pxi)
    if self.ntri and fabs(self.drum_angle - self.mesh_angle_built) * self.mesh_rmax > 0.5 * self.skin:
        self.need_rebuild = 1
    return STATUS_OK
