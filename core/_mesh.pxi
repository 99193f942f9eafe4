# Mesh walls (``[[mesh]]``, ``[drum.baffles]``): triangles in the broad phase and the
# contact stages.  Included by _engine.pyx; each function takes the Engine first.  An
# engine without triangles (ntri = 0) never calls anything here.
#
# Frames.  A wall that turns with the drum keeps its triangles in the drum's frame at
# angle 0; a body is taken into that frame (x_d = Ry(-theta) x, R_d = Ry(-theta) R), the
# kernel runs there, and the contact comes back by Ry(theta).  Lab walls are used as
# they are.  Ry(theta) p = (c x + s z, y, -s x + c z) turns about +y by theta, the
# sense of the drum's angular velocity.
#
# Broad phase.  Each frame's triangles are binned once, at construction, into a uniform
# grid of that frame (core/mesh.py engine_arrays).  At each list build every body lists
# the triangles within its bounding radius plus the skin (mt_start/mt_list); until the
# next build it moves at most skin/2 in the lab, and the list is rebuilt when the drum has
# turned its farthest triangle by skin/2, so a triangle left out cannot be touched.
#
# One contact per touching feature.  Every listed triangle gives its contact (face,
# edge or corner: core/contact/_triangle.pxd).  Of these, a body keeps:
#   - face contacts, except a second one on a coplanar neighbour (a tie on their
#     shared edge: the same contact);
#   - edge and corner contacts only on features that are active (bent by more than
#     core/mesh.py's FLAT_EDGE_DEG) and owned by that triangle, and only when no face
#     contact of a triangle holding the feature is kept: the face then carries it.
# This is the active-edge treatment of LIGGGHTS's mesh walls (Kloss et al. 2012,
# Prog. Comput. Fluid Dyn. 12, 140) with the face-over-edge-over-corner precedence of
# Su, Gu & Xu 2011 (Chem. Eng. Sci. 66, 6069).  A face contact and the edge contact
# that follows it where the body passes the edge have the same depth and normal there,
# so the force is continuous across a fold.
#
# History.  Each body has MESH_SLOTS contact slots (Walton-Braun delta_max, Walton's T,
# T*, slip sense) keyed by the triangle that last carried the contact.  A contact takes
# the slot of its own triangle, else that of a neighbour (a triangle sharing a corner),
# else a free one: a body sliding across shared edges keeps one contact and its history.

cdef enum:
    MESH_SLOTS = 8        # mesh contacts one body can hold at once
    MESH_MAXC = 32        # triangle contacts examined per body and step

cdef inline void _ry(double c, double s, const double* p, double* out) noexcept nogil:
    """out = Ry(angle) p with c, s its cosine and sine."""
    cdef double x = p[0], z = p[2]
    out[0] = c * x + s * z
    out[1] = p[1]
    out[2] = -s * x + c * z

cdef inline void _ry_matrix(double c, double s, const double* R, double* out) noexcept nogil:
    """out = Ry(angle) R for a row-major 3x3 R."""
    cdef int j
    for j in range(3):
        out[j] = c * R[j] + s * R[6 + j]
        out[3 + j] = R[3 + j]
        out[6 + j] = -s * R[j] + c * R[6 + j]

cdef inline bint _tri_has_vertex(Engine self, int t, int v) noexcept nogil:
    return self.tri_f[t, 0] == v or self.tri_f[t, 1] == v or self.tri_f[t, 2] == v

cdef inline int _tri_shared(Engine self, int a, int b) noexcept nogil:
    """How many corners triangles a and b share."""
    return (_tri_has_vertex(self, b, self.tri_f[a, 0]) + _tri_has_vertex(self, b, self.tri_f[a, 1])
            + _tri_has_vertex(self, b, self.tri_f[a, 2]))

cdef inline bint _tri_kernel(Engine self, int t, const double* x, const double* R, Contact* c,
                             int* where, int edges, bint apart=0) noexcept nogil:
    """The contact table's particle-triangle kernel for triangle t (in its own frame);
    a tablet searches only the boundary edges in ``edges`` (tablet_triangle).  apart = 1
    fills the contact also when apart, depth = -gap exactly (the mesh bridges)."""
    cdef const double* v = &self.tri_v[t, 0]
    if self.mesh_kernel == KERNEL_TABLET_TRIANGLE:
        return tablet_triangle(&self.tshape, x, R, v, v + 3, v + 6, &self.tri_n[t, 0], c, where, apart, edges)
    return sphere_triangle(self.sphere_radius, x, v, v + 3, v + 6, &self.tri_n[t, 0], c, where, apart)

cdef inline int _tri_edges_wanted(Engine self, int t, const int* ct, const int* cw, int m) noexcept nogil:
    """The boundary edges of triangle t a kept contact can lie on: its active edges and
    the edges at its active corners, less those that a face contact of this step's
    (ct[:m], cw[:m]) holds (the face carries them, see the head of this file)."""
    cdef int e, b, v0, v1, mask = 0
    cdef bint held
    for e in range(3):
        if (self.tri_feat[t] >> e) & 1:
            mask |= 1 << e
        if (self.tri_feat[t] >> (3 + e)) & 1:
            mask |= (1 << e) | (1 << ((e + 2) % 3))      # the two edges at corner e
    for e in range(3):
        if not (mask >> e) & 1:
            continue
        v0 = self.tri_f[t, e]
        v1 = self.tri_f[t, (e + 1) % 3]
        held = 0
        for b in range(m):
            if cw[b] == TRI_FACE and _tri_has_vertex(self, ct[b], v0) and _tri_has_vertex(self, ct[b], v1):
                held = 1
                break
        if held:
            mask &= ~(1 << e)
    return mask

cdef inline bint _tri_reach(Engine self, int t, const double* x, double reach) noexcept nogil:
    """Whether a ball of radius reach at x (the triangle's frame) may touch triangle t:
    within reach of its plane and of its bounding box."""
    cdef const double* v = &self.tri_v[t, 0]
    cdef const double* n = &self.tri_n[t, 0]
    cdef int k
    cdef double lo, hi
    if fabs(n[0] * (x[0] - v[0]) + n[1] * (x[1] - v[1]) + n[2] * (x[2] - v[2])) > reach:
        return 0
    for k in range(3):
        lo = v[k]; hi = v[k]
        if v[3 + k] < lo: lo = v[3 + k]
        if v[3 + k] > hi: hi = v[3 + k]
        if v[6 + k] < lo: lo = v[6 + k]
        if v[6 + k] > hi: hi = v[6 + k]
        if x[k] < lo - reach or x[k] > hi + reach:
            return 0
    return 1

cdef int _near_triangles(Engine self) noexcept nogil:
    """Each body's triangles in reach until the next build (see the head of this file).
    Returns STATUS_GROW when the candidate store must grow first (nothing changed)."""
    cdef int i, g, k, a, b, cc, e, t, total = 0
    cdef int lo[3]
    cdef int hi[3]
    cdef double xl[3]
    # (a wetted mesh lists the triangles a bridge can reach too: its rupture gap more)
    cdef double reach = self.bound_radius + self.skin + (self.liquid_reach if self.liquid_walls else 0.0)
    cdef double c = cos(self.drum_angle), s = sin(self.drum_angle)
    for i in range(self.n):
        self.mt_start[i] = total
        if self.fixed[i]:
            continue
        for g in range(2):
            if self.g_ncell[g] == 0:
                continue
            if g == 0:
                _ry(c, -s, &self.pos[i, 0], xl)
            else:
                xl[0] = self.pos[i, 0]; xl[1] = self.pos[i, 1]; xl[2] = self.pos[i, 2]
            for k in range(3):
                lo[k] = <int>floor((xl[k] - reach - self.g_lo[g][k]) / self.g_cs[g])
                hi[k] = <int>floor((xl[k] + reach - self.g_lo[g][k]) / self.g_cs[g])
                if lo[k] < 0: lo[k] = 0
                if hi[k] > self.g_dim[g][k] - 1: hi[k] = self.g_dim[g][k] - 1
            if lo[0] > hi[0] or lo[1] > hi[1] or lo[2] > hi[2]:
                continue
            self.mark_stamp += 1
            for cc in range(lo[2], hi[2] + 1):
                for b in range(lo[1], hi[1] + 1):
                    for a in range(lo[0], hi[0] + 1):
                        e = self.g_base[g] + (cc * self.g_dim[g][1] + b) * self.g_dim[g][0] + a
                        for k in range(self.g_start[e], self.g_start[e + 1]):
                            t = self.g_tri[k]
                            if self.tri_mark[t] == self.mark_stamp:
                                continue
                            self.tri_mark[t] = self.mark_stamp
                            if not _tri_reach(self, t, xl, reach):
                                continue
                            if total >= self.mt_capacity:
                                self.mt_start[self.n] = -1
                                return STATUS_GROW
                            self.mt_list[total] = t
                            total += 1
    self.mt_start[self.n] = total
    self.mt_count = total
    self.mesh_angle_built = self.drum_angle
    return STATUS_OK

cdef inline void _clear_mesh_slot(Engine self, int i, int s) noexcept nogil:
    self.ms_tri[i, s] = -1
    self.ms_dmax[i, s] = 0.0; self.ms_tstar[i, s] = 0.0; self.ms_dir[i, s] = 0
    self.ms_T[i, s, 0] = 0.0; self.ms_T[i, s, 1] = 0.0; self.ms_T[i, s, 2] = 0.0

cdef inline void _mesh_force(Engine self, int i, int s, int m, int tid, const Contact* c) noexcept nogil:
    """The force of mesh m on body i at c (lab frame; history in slot s); the wall's
    surface velocity omega e_y x p when it turns with the drum."""
    cdef double r[3]
    cdef double vp[3]
    cdef double vw[3]
    cdef double vrel[3]
    cdef double f[3]
    cdef double fn, kn, vn
    cdef NormalLaw* law = &self.mesh_normal[m]
    _lever(self, i, c.point, r)
    _velocity_at(self, i, r, vp)
    if self.mesh_turns[m]:
        vw[0] = self.omega * c.point[2]; vw[1] = 0.0; vw[2] = -self.omega * c.point[0]
    else:
        vw[0] = 0.0; vw[1] = 0.0; vw[2] = 0.0
    vrel[0] = vw[0] - vp[0]; vrel[1] = vw[1] - vp[1]; vrel[2] = vw[2] - vp[2]
    vn = -(vrel[0] * c.normal[0] + vrel[1] * c.normal[1] + vrel[2] * c.normal[2])
    if self.ms_dmax[i, s] == 0.0:
        _impact(self, tid, 2 + m, self.mass[i], vn)
    if law.model == NORMAL_WALTON_BRAUN:
        kn = law.k1
        fn = walton_braun_force(c.depth, &self.ms_dmax[i, s], law)
    else:
        if c.depth > self.ms_dmax[i, s]:
            self.ms_dmax[i, s] = c.depth     # the live mark (_normal_force)
        fn = hertz_force(c.depth, vn, self.sphere_radius, self.mass[i], law, &kn)
    walton_tangential(c.normal, vrel, self.dt, fn, kn, &self.mesh_tangent[m],
                      &self.ms_T[i, s, 0], &self.ms_tstar[i, s], &self.ms_dir[i, s])
    f[0] = -fn * c.normal[0] + self.ms_T[i, s, 0]
    f[1] = -fn * c.normal[1] + self.ms_T[i, s, 1]
    f[2] = -fn * c.normal[2] + self.ms_T[i, s, 2]
    _accumulate_at(self, tid, i, f, r)

cdef void _mesh_walls(Engine self, int i, int tid) noexcept nogil:
    """Body i against its listed triangles: the kept contacts (see the head of this
    file), each with its history slot, and their forces."""
    cdef int k, a, b, t, w, m = 0, s, used = 0, v0, v1
    cdef int k0 = self.mt_start[i], k1 = self.mt_start[i + 1]
    cdef Contact cs[MESH_MAXC]
    cdef int ct[MESH_MAXC]
    cdef int cw[MESH_MAXC]
    cdef int slot[MESH_MAXC]
    cdef bint keep[MESH_MAXC]
    cdef double xd[3]
    cdef double Rd[9]
    cdef double q[3]
    cdef double c = self.mesh_cos, sn = self.mesh_sin
    cdef bint turned = 0, touching
    cdef Contact* cp
    cdef int pend[MESH_MAXC]
    cdef int npend = 0, edges, wh
    # pass 1: the faces (a tablet's boundary search waits for pass 2, which knows the
    # faces that hold the edges)
    for k in range(k0, k1):
        t = self.mt_list[k]
        if self.mesh_turns[self.tri_mesh[t]]:
            if not turned:
                _ry(c, -sn, &self.pos[i, 0], xd)
                _ry_matrix(c, -sn, &self.rot[i, 0], Rd)
                turned = 1
            touching = _tri_kernel(self, t, xd, Rd, &cs[m], &cw[m], 0)
        else:
            touching = _tri_kernel(self, t, &self.pos[i, 0], &self.rot[i, 0], &cs[m], &cw[m], 0)
        if touching:
            ct[m] = t
            keep[m] = 1
            m += 1
            if m == MESH_MAXC:
                break
        elif cw[m] == TRI_BOUNDARY and npend < MESH_MAXC:
            pend[npend] = t
            npend += 1
    # pass 2: a tablet's boundary, only on the edges a kept contact can lie on
    for k in range(npend):
        if m == MESH_MAXC:
            break
        t = pend[k]
        edges = _tri_edges_wanted(self, t, ct, cw, m)
        if edges == 0:
            continue
        if self.mesh_turns[self.tri_mesh[t]]:
            touching = _tri_kernel(self, t, xd, Rd, &cs[m], &wh, edges | TRI_SKIP_FACE)
        else:
            touching = _tri_kernel(self, t, &self.pos[i, 0], &self.rot[i, 0], &cs[m], &wh, edges | TRI_SKIP_FACE)
        if touching:
            cw[m] = wh
            ct[m] = t
            keep[m] = 1
            m += 1
    # the feature rule: inactive edges and corners, then face over edge over corner
    for a in range(m):
        w = cw[a]; t = ct[a]
        if w >= TRI_EDGE0 and w <= TRI_EDGE2:
            keep[a] = (self.tri_feat[t] >> (w - TRI_EDGE0)) & 1
        elif w >= TRI_VERT0:
            keep[a] = (self.tri_feat[t] >> (3 + w - TRI_VERT0)) & 1
    for a in range(m):
        if not keep[a]:
            continue
        w = cw[a]; t = ct[a]
        if w == TRI_FACE:
            for b in range(a):
                if (keep[b] and cw[b] == TRI_FACE and _tri_shared(self, t, ct[b]) >= 2
                        and self.tri_n[t, 0] * self.tri_n[ct[b], 0] + self.tri_n[t, 1] * self.tri_n[ct[b], 1]
                        + self.tri_n[t, 2] * self.tri_n[ct[b], 2] > self.flat_cos):
                    keep[a] = 0
                    break
        elif w <= TRI_EDGE2:
            v0 = self.tri_f[t, w - TRI_EDGE0]
            v1 = self.tri_f[t, (w - TRI_EDGE0 + 1) % 3]
            for b in range(m):
                if b != a and keep[b] and cw[b] == TRI_FACE and _tri_has_vertex(self, ct[b], v0) \
                        and _tri_has_vertex(self, ct[b], v1):
                    keep[a] = 0
                    break
    for a in range(m):
        if keep[a] and cw[a] >= TRI_VERT0:
            v0 = self.tri_f[ct[a], cw[a] - TRI_VERT0]
            for b in range(m):
                if b != a and keep[b] and cw[b] < TRI_VERT0 and _tri_has_vertex(self, ct[b], v0):
                    keep[a] = 0
                    break
    # history slots: the contact's own triangle, then a neighbour's, then a free one
    for a in range(m):
        slot[a] = -1
        if not keep[a]:
            continue
        for s in range(MESH_SLOTS):
            if not (used >> s) & 1 and self.ms_tri[i, s] == ct[a]:
                slot[a] = s
                used |= 1 << s
                break
    for a in range(m):
        if not keep[a] or slot[a] >= 0:
            continue
        for s in range(MESH_SLOTS):
            if not (used >> s) & 1 and self.ms_tri[i, s] >= 0 and _tri_shared(self, ct[a], self.ms_tri[i, s]) > 0:
                slot[a] = s
                used |= 1 << s
                break
    for a in range(m):
        if not keep[a] or slot[a] >= 0:
            continue
        for s in range(MESH_SLOTS):
            if not (used >> s) & 1 and self.ms_tri[i, s] < 0:
                slot[a] = s
                used |= 1 << s
                break
    for s in range(MESH_SLOTS):
        if not (used >> s) & 1 and self.ms_tri[i, s] >= 0:
            _clear_mesh_slot(self, i, s)
    for a in range(m):
        if slot[a] < 0:
            continue
        cp = &cs[a]
        t = ct[a]
        self.ms_tri[i, slot[a]] = t
        if self.mesh_turns[self.tri_mesh[t]]:
            _ry(c, sn, cp.normal, q)
            cp.normal[0] = q[0]; cp.normal[1] = q[1]; cp.normal[2] = q[2]
            _ry(c, sn, cp.point, q)
            cp.point[0] = q[0]; cp.point[1] = q[1]; cp.point[2] = q[2]
        if PANCOAT_GUARD_OVERLAP and cp.depth > self.maxdepth_t[tid, 0]:
            self.maxdepth_t[tid, 0] = cp.depth
        self.counts_t[tid, 3 + (1 if cp.pair_class != PAIR_PATCH_PATCH else 0)] += 1
        _mesh_force(self, i, slot[a], self.tri_mesh[t], tid, cp)
    if PANCOAT_LIQUID and self.liquid_walls:
        _mesh_liquid(self, i, tid, cs, ct, cw, slot, m)

cdef void _mesh_liquid(Engine self, int i, int tid, const Contact* cs, const int* ct, const int* cw,
                       const int* slot, int m) noexcept nogil:
    """Body i's bridge with each mesh wall (liquid.wet_walls = true): one per body and
    mesh wall, as one per analytic wall.  It forms where the body touches that mesh, at
    its deepest kept face contact (else its deepest kept contact: an edge or corner is
    a rim, R* = 0, core/_liquid.pxd); apart, its gap is the least over the mesh's
    listed triangles (each kernel with apart = 1: depth = -gap exactly), and it breaks
    beyond the rupture gap.  cs[:m] are this step's contacts in the lab frame, those
    with slot >= 0 kept (_mesh_walls)."""
    cdef int mm, a, best, k, t, wh, tb
    cdef double gap, g_best
    cdef Contact g
    cdef Contact gb
    cdef double xd[3]
    cdef double Rd[9]
    cdef double q[3]
    cdef bint turned = 0
    for mm in range(self.nmesh):
        best = -1
        for a in range(m):
            if slot[a] < 0 or self.tri_mesh[ct[a]] != mm:
                continue
            if (best < 0 or (cw[a] == TRI_FACE and cw[best] != TRI_FACE)
                    or ((cw[a] == TRI_FACE) == (cw[best] == TRI_FACE) and cs[a].depth > cs[best].depth)):
                best = a
        if best >= 0:
            self.lm_on[i, mm] = 1
            _bridge_setup(self, tid, i, -1, self.nwalls + mm, &cs[best], 0.0, &self.lm_geo[i, mm, 0])
            continue
        if not self.lm_on[i, mm]:
            continue
        g_best = 1e300
        tb = -1
        for k in range(self.mt_start[i], self.mt_start[i + 1]):
            t = self.mt_list[k]
            if self.tri_mesh[t] != mm:
                continue
            if self.mesh_turns[mm]:
                if not turned:
                    _ry(self.mesh_cos, -self.mesh_sin, &self.pos[i, 0], xd)
                    _ry_matrix(self.mesh_cos, -self.mesh_sin, &self.rot[i, 0], Rd)
                    turned = 1
                _tri_kernel(self, t, xd, Rd, &g, &wh, TRI_ALL_EDGES, 1)
            else:
                _tri_kernel(self, t, &self.pos[i, 0], &self.rot[i, 0], &g, &wh, TRI_ALL_EDGES, 1)
            if -g.depth < g_best:
                g_best = -g.depth
                gb = g
                tb = t
        gap = g_best
        if tb < 0 or not bridge_alive(1, 0, gap, &self.liquid):
            self.lm_on[i, mm] = 0
            continue
        if self.mesh_turns[mm]:
            _ry(self.mesh_cos, self.mesh_sin, gb.normal, q)
            gb.normal[0] = q[0]; gb.normal[1] = q[1]; gb.normal[2] = q[2]
            _ry(self.mesh_cos, self.mesh_sin, gb.point, q)
            gb.point[0] = q[0]; gb.point[1] = q[1]; gb.point[2] = q[2]
        _bridge_setup(self, tid, i, -1, self.nwalls + mm, &gb, gap, &self.lm_geo[i, mm, 0])

cdef inline void _mesh_walls_if(Engine self, int i, int tid) noexcept nogil:
    """_mesh_walls for a body with triangles listed; a body with none clears its slots
    (and its mesh bridges: no triangle lies within the rupture gap)."""
    cdef int s
    if self.mt_start[i] == self.mt_start[i + 1]:
        for s in range(MESH_SLOTS):
            if self.ms_tri[i, s] >= 0:
                _clear_mesh_slot(self, i, s)
        if self.liquid_walls:
            for s in range(self.nmesh):
                self.lm_on[i, s] = 0
        return
    _mesh_walls(self, i, tid)
